# @package _global_
# experiment=quick on the simulated corpus: its size (conf/run.yaml loads
# experiment_corpus/<experiment>_<corpus> when it exists; a recorded corpus is read whole).
corpus:
  sessions: 5
  dialogs_per_session: 1
  minutes: 3.0

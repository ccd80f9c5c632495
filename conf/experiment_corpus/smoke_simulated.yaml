# @package _global_
# experiment=smoke on the simulated corpus: its size (chosen by conf/experiment/smoke.yaml's
# defaults as smoke_${corpus}; on a recorded corpus no file matches and the corpus is read whole).
corpus:
  sessions: 5
  dialogs_per_session: 1
  minutes: 0.75

# The IEMOCAP reader (dyad.corpus.config.IemocapConfig). Point it at your copy:
#   dyad run corpus=iemocap corpus.root=/data/IEMOCAP_full_release
defaults:
  - /schema/corpus/iemocap@_here_   # the typed schema (dyad.corpus.config), stored in Hydra's ConfigStore
  - _self_

reader: iemocap
root: ???                      # the IEMOCAP_full_release folder (Session1..Session5 inside)
sessions: []                   # e.g. [Session1, Session2]; empty = all
dialogs: []                    # e.g. [Ses01F_impro01]; empty = all
strict: false                  # true: fail on malformed lines (non-utterance lines are always skipped)
channel_map: auto              # auto (energy in each actor's solo speech) | FM (ch0 = F) | MF
channel_overrides: {}          # {dialog id: FM|MF}, over channel_map: corpus.channel_overrides.Ses01M_script01_1=FM
channel_probe_s: 60.0          # seconds of solo speech read per actor to decide the map
channel_ambiguous_db: 1.0      # margins below this are flagged ambiguous (and warned)
laugh_token: ++LAUGHTER++      # forced-alignment token
laugh_tag: "[LAUGHTER]"        # transcription tag (coarse fallback)
alignment_frame_s: 0.01        # Sphinx frames are 10 ms
laugh_merge_gap_s: 0.0         # merge laugh rows closer than this (0 = only touching rows)
coarse_source: transcription
fine_source: forced_alignment
mocap_aliases:                 # motion capture stored under another dialog's name
  Ses05M_script01_1b: Ses05M_script01_1
mocap_rate_hz: 120.0
mocap_angle_names: [pitch, roll, yaw]   # header names of the head rotation columns
mocap_angle_columns: [2, 3, 4]          # positions used when the header lacks the names
mocap_time_column: 1
include_xx_turns: true         # keep out-of-turn XX utterances as turns
emotions: true                 # EmoEvaluation labels into dialog.metadata["emotions"]
annotations:
  dir: null                    # your smiles / gaze / nods: <dialog>.eaf, <dialog>.TextGrid, events tables
  tiers: {}
  auto_map: true
  separators: "_:/ -"
  event_types: [laugh, smile, nod, shake, gaze_at_partner]
  precision_s: 0.001
  skip_empty_values: false
cache_dir: null                # parsed-corpus cache folder (keyed by options + file sizes/mtimes); null = none

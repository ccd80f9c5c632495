# The generic reader (dyad.corpus.config.GenericConfig): a folder with speakers.tsv, turns.tsv,
# events.tsv, optional head/ and annotations/ (layout: docs/data.md).
defaults:
  - /schema/corpus/generic@_here_   # the typed schema (dyad.corpus.config), stored in Hydra's ConfigStore
  - _self_

reader: generic
root: ???                      # the corpus folder (set corpus.root=/path/to/corpus)
strict: false                  # true: fail on the first malformed line; false: skip and report it
annotations:
  dir: null                    # extra folder of <dialog>.eaf / <dialog>.TextGrid / events tables
  tiers: {}                    # {tier name: "SPEAKER:TYPE"}; SPEAKER = id, role or 0/1; TYPE "*" = annotation value
  auto_map: true               # map tiers named <speaker><sep><type>, e.g. "A_smile"
  separators: "_:/ -"
  event_types: [laugh, smile, nod, shake, gaze_at_partner]
  precision_s: 0.001           # ELAN stores milliseconds
  skip_empty_values: false
default_precision_s: 0.0       # precision of events rows without a precision value
duration_mismatch_tol_s: 0.05  # warn when the two speakers' audio lengths differ by more
cache_dir: null                # parsed-corpus cache folder (keyed by options + file sizes/mtimes); null = none

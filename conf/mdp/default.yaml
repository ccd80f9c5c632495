# MDP config (dyad.mdp.config.MdpConfig); keys are exactly its fields.
# See docs/schema.md for the tuple schema and what each choice means.
own_action_state: false          # paper-faithful; true appends own-action columns to the observation
own_action_max_run_s: 10.0       # run-length feature saturates here (own_action_state only)
allow_agents_without_events: false
cache_dir: .cache/dyad/mdp
n_folds: 5
normalize: true
normalize_eps: 1.0e-06
view: pooled                     # pooled | role | speaker (role/speaker: policy=asymmetric, group_key=<view>)
view_key: null                   # train/evaluate one group of the view only, e.g. F (with view: role)
env_mode: replay                 # replay | simulated
env_max_steps: null
collector_frames_per_batch: 65536
build_chunk_frames: 262144
orphan_max_age_h: 6.0              # remove .tmp-*/.stale-* leftovers of killed builds older than this

# The simulated corpus (dyad.simulate.config.SimulatedCorpusConfig): the platform's default
# data. Generated once per config (by the `simulated` reader, under a file lock) and cached in
# cache_dir/simulated-<layout>-<config hash>; later jobs read the cache. Keys are exactly the
# dataclass fields: the reader options plus every simulator field (docs/simulator.md), e.g.
#   dyad run corpus.seed=3 corpus.minutes=10
# Default: 5 sessions x 2 dialogs x 6 min = 1 h (144 k frames per speaker role).
# Paper scale (~10 h, ~1.44 M frames per role): corpus=simulated_paper.
seed: 0
sessions: 5
dialogs_per_session: 2
minutes: 6.0
hop_s: 0.025
checkpoint_every: 40
action_names:
- none
- laugh
turns:
  median_s: 1.4
  sigma: 0.6
  min_s: 0.6
  max_s: 10.0
  p_switch: 0.7
  p_laughable: 0.34
  p_question: 0.3
  plan_lead_s: 0.5
  quick_gap_min_s: -0.25
  quick_gap_max_s: 0.55
  slow_gap_min_s: 0.6
  slow_gap_median_s: 0.55
  slow_gap_sigma: 0.5
  p_quick: 0.97
  p_quick_slope: 1.5
  p_quick_holder_weight: 0.5
  p_quick_min: 0.05
  p_quick_max: 0.97
  hold_pause_median_s: 0.7
  first_turn_s: 0.5
  syllable_rate_hz: 4.5
  p_unvoiced_onset: 0.55
  p_accent: 0.25
  p_pause: 0.05
  pause_max_s: 0.3
voice:
  f0_female_min_hz: 175.0
  f0_female_max_hz: 235.0
  f0_male_min_hz: 95.0
  f0_male_max_hz: 135.0
  formant_scale_female: 1.17
  declination: 0.15
  accent_rise: 0.18
  accent_db: 3.0
  jitter: 0.02
  cue_s: 0.5
  cue_pitch_rise: 0.5
  cue_intensity_db: 8.0
  question_pitch_rise: 0.25
  speech_level: 0.08
  level_spread_db: 4.0
  aspiration: 0.04
  frication: 0.35
laugh:
  duration_mean_s: 0.95
  duration_std_s: 0.89
  duration_min_s: 0.1
  duration_max_s: 9.17
  burst_rate_hz: 4.5
  burst_duty: 0.55
  pitch_factor: 1.6
  pitch_decline: 0.2
  level: 0.1
  breathiness: 0.5
  duration_sampling: frame
backchannels:
  p_laugh_at_cue: 0.1
  laugh_delay_max_s: 0.8
  random_laugh_rate_hz: 0.005
  speaking_laugh_rate_hz: 0.3
  nod_rate_hz: 0.18
  nod_min_s: 0.5
  nod_max_s: 1.1
  smile_rate_hz: 0.11
  smile_median_s: 1.5
  shake_rate_hz: 0.01
  shake_min_s: 0.5
  shake_max_s: 1.1
  listen_window_s: 1.0
gaze:
  on_rate_hz: 0.04
  listener_factor: 1.5
  p_turn_end: 0.3
  median_s: 1.2
  sigma: 0.5
  away_min_deg: 15.0
  away_max_deg: 35.0
  turn_time_s: 0.15
  laugh_glance_s: 0.6
engagement:
  reference: 0.5
  baseline_min: 0.2
  baseline_max: 0.34
  stratified_baselines: true
  tau_s: 12.0
  noise_std: 0.03
  cue_pre_s: 0.25
  cue_post_s: 1.5
  min_timed_laugh_s: 0.1
  good_laugh_gain: 0.85
  mistimed_laugh_loss: 0.35
  mistimed_after_turn_s: 1.0
  missed_cue_loss: 0.15
  long_laugh_s: 1.5
  long_laugh_loss_per_s: 0.1
  long_laugh_yields_floor: true
  put_off_s: 5.0
  put_off_factor: 0.05
  put_off_stalls_exchange: true
  stall_extra_s: 1.5
  backchannel_gain: 0.03
  shared_laugh_gain: 0.0
  p_shared_laugh: 0.8
  shared_laugh_delay_max_s: 0.5
  p_return_gaze: 1.0
  return_gaze_delay_max_s: 0.5
  rate_exponent: 4.0
  max_rate_factor: 4.0
head:
  rate_hz: 120.0
  nod_hz: 2.5
  nod_amp_min_deg: 5.0
  nod_amp_max_deg: 9.0
  shake_hz: 2.2
  shake_amp_deg: 9.0
  attack_s: 0.08
  drift_tau_s: 3.0
  drift_std_deg: 2.0
  jitter_deg: 0.15
  wearer: alternate
audio:
  sample_rate: 16000
  crosstalk: 0.05
  noise_floor: 0.0003
  chunk_frames: 2400
reader: simulated
root: null
cache_dir: .dyad_cache/corpora
layout: generic
generate: true
progress: true

# Engagement reward (dyad.rewards.RewardConfig): pace of the partner's connection events.
# Every key is a field of RewardConfig; the reasoning for each default is in docs/rewards.md.
window_s: 15.0
alignment: past
edge: full_window
weights:
  adjacency_pair: 1.0
  mutual_gaze: 1.0
  backchannel: 1.0
  directed_gaze: 1.0
backchannel_types:
  laugh: 1.0
  smile: 1.0
  nod: 1.0
  shake: 1.0
backchannel_parties: partner
joint_parties: both
adjacency_max_gap_s: 1.0
adjacency_max_overlap_s: 0.5
nonverbal_turn_pattern: ^\s*(\[[^\]]+\]\s*)+$
backchannel_after_turn_s: 1.0
backchannel_requires_partner_turn: true
gaze_response_s: 2.0
gaze_source: auto
gaze_sides: auto
gaze_event_type: gaze_at_partner
directed_gaze_event_type: directed_gaze
head_gestures: auto
detector:
  lowpass_hz: 8.0
  filter_order: 2
  causal: false
  median_window_s: 2.0
  causal_median_window_s: 4.0
  median_rate_hz: 20.0
  min_swing_deg: 4.0
  min_prominence_deg: 1.5
  min_relative_prominence: 0.3
  min_interval_s: 0.1
  max_interval_s: 0.75
  max_interval_ratio: 2.0
  weak_swing_ratio: 0.5
  weak_rhythm_tolerance: 0.5
  min_extrema: 2
  max_duration_s: 1.5
  dominance_ratio: 2.0
  max_gap_interp_s: 0.25
  nod_axis: pitch
  shake_axis: yaw
  source: head_motion
gaze_proxy:
  enter_deg: 10.0
  exit_deg: 15.0
  hold_s: 0.3
  min_reference_s: 5.0
  axes:
  - pitch
  - yaw
  source: head_pose_proxy

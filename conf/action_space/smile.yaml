# Action space "smile" (dyad.actions.ActionSpaceConfig): binary smile / no smile.
# Index 0 is always "none". Every later stage reads names and count from the space.
name: smile
actions: [smile]
# overlap precedence, highest first (docs/rewards.md, "Action spaces")
precedence: [smile]
event_types: {smile: [smile]}
# nods/shakes: the same source and detector as the reward, so labels and CEs agree
head_gestures: ${reward.head_gestures}
detector:
  lowpass_hz: ${reward.detector.lowpass_hz}
  filter_order: ${reward.detector.filter_order}
  causal: ${reward.detector.causal}
  median_window_s: ${reward.detector.median_window_s}
  causal_median_window_s: ${reward.detector.causal_median_window_s}
  median_rate_hz: ${reward.detector.median_rate_hz}
  min_swing_deg: ${reward.detector.min_swing_deg}
  min_prominence_deg: ${reward.detector.min_prominence_deg}
  min_relative_prominence: ${reward.detector.min_relative_prominence}
  min_interval_s: ${reward.detector.min_interval_s}
  max_interval_s: ${reward.detector.max_interval_s}
  max_interval_ratio: ${reward.detector.max_interval_ratio}
  weak_swing_ratio: ${reward.detector.weak_swing_ratio}
  weak_rhythm_tolerance: ${reward.detector.weak_rhythm_tolerance}
  min_extrema: ${reward.detector.min_extrema}
  max_duration_s: ${reward.detector.max_duration_s}
  dominance_ratio: ${reward.detector.dominance_ratio}
  max_gap_interp_s: ${reward.detector.max_gap_interp_s}
  nod_axis: ${reward.detector.nod_axis}
  shake_axis: ${reward.detector.shake_axis}
  source: ${reward.detector.source}
# an event starting inside the speaker's own turn (a speech-laugh, a nod while talking):
# keep = label it (the paper: every laugh); drop = no label, only backchannels made while listening
while_speaking: keep

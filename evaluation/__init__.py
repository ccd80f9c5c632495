"""Evaluation of backchannel policies: Bellman residual (paper eq. 2), nearest-neighbour
behaviour policy, importance-sampling OPE (paper eq. 3), bootstrap CIs, naturalness, and the
ground truth on the simulated partner. See ``docs/evaluation.md``."""

"""The 40 Hz decision clock shared by features, rewards, actions and the MDP.

Frame ``t`` (0-based) covers ``[t * hop, (t + 1) * hop)`` on the dialog clock and is *stamped
at its end*, ``(t + 1) * hop``: everything computed for frame ``t`` (the state, the action
label, the reward) may use information up to that instant and no later. A dialog of
``duration`` seconds has ``floor(duration / hop)`` whole frames; a trailing partial frame is
dropped.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

#: Default hop in seconds (the paper's 25 ms step, 40 Hz). Configurable through
#: ``features.hop_s``; this is the value the config defaults to.
DEFAULT_HOP_S = 0.025


def n_frames(duration: float, hop_s: float = DEFAULT_HOP_S) -> int:
    """Number of whole frames in ``duration`` seconds (robust to float round-off)."""
    return int(math.floor(duration / hop_s + 1e-9))


def frame_end_times(n: int, hop_s: float = DEFAULT_HOP_S) -> np.ndarray:
    """Time stamps (frame ends) of frames ``0..n-1`` in seconds, float64."""
    return (np.arange(n, dtype=np.float64) + 1.0) * hop_s


def interval_mask(
    intervals: Iterable[tuple[float, float]], n: int, hop_s: float = DEFAULT_HOP_S
) -> np.ndarray:
    """Boolean (n,) mask of the frames an interval is active in.

    A frame counts as active when its midpoint ``(t + 0.5) * hop`` lies in ``[start, end)``;
    a point or sub-frame interval still marks the frame that contains its start, so no
    annotated event ever vanishes from the labels.
    """
    mask = np.zeros(n, dtype=bool)
    iv = np.asarray(list(intervals), dtype=np.float64).reshape(-1, 2)
    if iv.size == 0 or n == 0:
        return mask
    first = np.ceil(iv[:, 0] / hop_s - 0.5 - 1e-9).astype(np.int64)
    stop = np.ceil(iv[:, 1] / hop_s - 0.5 - 1e-9).astype(np.int64)  # exclusive
    home = np.floor(iv[:, 0] / hop_s + 1e-9).astype(np.int64)
    empty = stop <= first
    first = np.where(empty, home, first)
    stop = np.where(empty, home + 1, stop)
    first = np.clip(first, 0, n)
    stop = np.clip(stop, 0, n)
    diff = np.zeros(n + 1, dtype=np.int64)
    np.add.at(diff, first, 1)
    np.add.at(diff, stop, -1)
    return np.cumsum(diff[:-1]) > 0

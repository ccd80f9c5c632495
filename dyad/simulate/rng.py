"""Counter-based exogenous noise: one Philox stream per (seed, dialog, speaker, purpose), indexed by frame.

Every random number the simulator uses is a pure function of ``(seed, dialog, speaker,
stream, frame, slot)``. Frame ``t`` of a stream is the Philox-4x64 block range starting at
counter ``t * words_per_frame / 4``, so the draws of a frame do not depend on how many draws
earlier frames made, nor on what an agent did before ("common random numbers"): two rollouts
that differ only in the agent's actions see the same noise at the same frame.

Raw 64-bit words are turned into doubles in ``[0, 1)`` with exact integer arithmetic
(``(w >> 11) * 2**-53``), so the same frame gives bit-identical numbers whether it is drawn
alone (interactive stepping) or inside a block of many frames (corpus writing).

Examples:
    >>> s = FrameStream(seed=0, dialog=3, speaker=1, stream=Stream.CONTROL, width=8)
    >>> a = s.block(10, 5)            # frames 10..14, shape (5, 8)
    >>> bool((s.frame(12) == a[2]).all())
    True
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = ["Stream", "FrameStream", "stream_key", "uniform_from_raw"]

_TO_UNIT = 2.0**-53


class Stream(IntEnum):
    """Independent purposes; adding draws to one never shifts another."""

    CONTROL = 1   # turn taking, prosody, behaviour and engagement decisions (dynamics)
    AUDIO = 2     # per-sample excitation noise (400 words per frame)
    TRAIT = 3     # per-speaker traits (voice, engagement baseline), keyed by session
    ORACLE = 4    # randomness of reference policies (calibration)
    LAUGH_ORDER = 5  # per-seed offsets of stratified sequences (slot 0: laugh durations, 1: engagement baselines)


def stream_key(seed: int, dialog: int, speaker: int, stream: int) -> np.ndarray:
    """The 128-bit Philox key of one stream.

    Args:
        seed: corpus seed (0 <= seed < 2**64).
        dialog: dialog index (or session index for :attr:`Stream.TRAIT`), < 2**40.
        speaker: 0 or 1 (any value < 16 for other purposes).
        stream: a :class:`Stream`.
    """
    if not (0 <= int(seed) < 2**64):
        raise ValueError(f"seed must be in [0, 2**64), got {seed}")
    if not (0 <= int(dialog) < 2**40):
        raise ValueError(f"dialog index must be in [0, 2**40), got {dialog}")
    if not (0 <= int(speaker) < 16 and 0 <= int(stream) < 256):
        raise ValueError(f"speaker must be < 16 and stream < 256, got {speaker}, {stream}")
    word = (int(dialog) << 12) | (int(stream) << 4) | int(speaker)
    return np.array([int(seed), word], dtype=np.uint64)


def uniform_from_raw(raw: np.ndarray) -> np.ndarray:
    """Map raw uint64 words to float64 uniforms in ``[0, 1)`` (exact, elementwise)."""
    return (raw >> np.uint64(11)).astype(np.float64) * _TO_UNIT


class FrameStream:
    """Fixed-width rows of random words, one row per frame, from a keyed Philox generator.

    Args:
        seed, dialog, speaker, stream: the key (see :func:`stream_key`).
        width: words per frame; must be a multiple of 4 (one Philox block holds 4 words).
        cache_frames: rows generated at a time by :meth:`frame` (a cache for stepping).
    """

    def __init__(self, seed: int, dialog: int, speaker: int, stream: int, width: int, cache_frames: int = 256) -> None:
        if width <= 0 or width % 4:
            raise ValueError(f"width must be a positive multiple of 4, got {width}")
        self.key = stream_key(seed, dialog, speaker, stream)
        self.width = int(width)
        self.cache_frames = int(cache_frames)
        self._cache_start = -1
        self._cache: np.ndarray | None = None
        self._ucache_start = -1
        self._ucache: np.ndarray | None = None

    def raw_block(self, start: int, n: int) -> np.ndarray:
        """Raw uint64 words of frames ``start .. start+n-1``, shape ``(n, width)``.

        Small requests (stepping) are served from a cache of ``cache_frames`` rows.
        """
        if start < 0 or n < 0:
            raise ValueError(f"frames must be non-negative, got start={start}, n={n}")
        c = self._cache_start
        if n <= self.cache_frames // 4:
            if self._cache is None or not (c <= start and start + n <= c + self.cache_frames):
                c = start
                self._cache = self._generate(c, self.cache_frames)
                self._cache_start = c
            return self._cache[start - c : start - c + n]
        return self._generate(start, n)

    def _generate(self, start: int, n: int) -> np.ndarray:
        gen = np.random.Philox(key=self.key, counter=start * (self.width // 4))
        return gen.random_raw(n * self.width).reshape(n, self.width)

    def block(self, start: int, n: int) -> np.ndarray:
        """Uniforms in ``[0, 1)`` of frames ``start .. start+n-1``, shape ``(n, width)``."""
        return uniform_from_raw(self._generate(start, n))

    def frame(self, t: int) -> np.ndarray:
        """Uniforms of one frame (served from a block cache)."""
        c = self._ucache_start
        if self._ucache is None or not (c <= t < c + self.cache_frames):
            c = t
            self._ucache = self.block(c, self.cache_frames)
            self._ucache_start = c
        return self._ucache[t - c]

"""The behaviour policy of the recorded corpus: when each simulated human laughs, nods, smiles, shakes.

Human-like and imperfect, as the issue asks: a speaker laughs at some of the partner's
laughable cues (probability ``p_laugh_at_cue`` times its engagement factor, after a delay
uniform in ``[0, laugh_delay_max_s]``; such a laugh may run into the speaker's own next turn),
sometimes at arbitrary moments (``random_laugh_rate_hz`` while listening, ``speaking_laugh_rate_hz``
during one's own turn: speech-laughs), with durations from
:class:`LaughDurations` at the onset frame's own quantile (``laugh.duration_sampling="frame"``,
the default: common random numbers hold for durations) or at stratified quantiles
(``"stratified"``, :meth:`BehaviourPolicy.laugh_quantile`). Nods, smiles and shakes are hazards while the partner speaks (or
just stopped). The policy only *proposes*; an agent's actions can override any controlled
backchannel frame by frame (``DyadModel.step``), and the proposal state keeps evolving on
the same random numbers either way, so replaying the recorded actions reproduces the
recording exactly.

Examples:
    >>> from dyad.simulate.config import LaughConfig
    >>> d = LaughDurations(LaughConfig())
    >>> round(d.seconds(0.5), 3) > 0
    True
"""

from __future__ import annotations

import math
from statistics import NormalDist
from typing import TYPE_CHECKING

import numpy as np

from dyad.simulate.config import LaughConfig, SimConfig

if TYPE_CHECKING:  # pragma: no cover
    from dyad.simulate.model import DyadModel, SpeakerState

__all__ = ["BehaviourPolicy", "LaughDurations", "lognormal_from_mean_std"]

_NORMAL = NormalDist()
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0


def lognormal_from_mean_std(mean: float, std: float) -> tuple[float, float]:
    """``(mu, sigma)`` of the log-normal with the given mean and standard deviation.

    Examples:
        >>> mu, sigma = lognormal_from_mean_std(0.95, 0.89)
        >>> round(math.exp(mu + sigma**2 / 2), 2)
        0.95
    """
    if mean <= 0 or std <= 0:
        raise ValueError(f"log-normal needs mean > 0 and std > 0, got {mean}, {std}")
    s2 = math.log(1.0 + (std / mean) ** 2)
    return math.log(mean) - s2 / 2.0, math.sqrt(s2)


class LaughDurations:
    """Laugh durations: a log-normal with the configured mean and std, clipped to [min, max].

    The clipping changes the moments slightly; the log-normal's own mean and std are solved
    (a few fixed-point steps on a quantile grid) so that the *clipped* distribution has the
    configured ``duration_mean_s`` and ``duration_std_s``.

    Args:
        cfg: the laugh config.
    """

    _GRID = (np.arange(20000) + 0.5) / 20000

    def __init__(self, cfg: LaughConfig) -> None:
        self.cfg = cfg
        z = np.array([_NORMAL.inv_cdf(float(q)) for q in self._GRID[::10]])
        m, s = cfg.duration_mean_s, cfg.duration_std_s
        for _ in range(30):
            mu, sigma = lognormal_from_mean_std(m, s)
            x = np.clip(np.exp(mu + sigma * z), cfg.duration_min_s, cfg.duration_max_s)
            m *= cfg.duration_mean_s / float(x.mean())
            s *= cfg.duration_std_s / float(x.std())
        self.mu, self.sigma = lognormal_from_mean_std(m, s)

    def seconds(self, u: float) -> float:
        """The duration at quantile ``u`` in (0, 1)."""
        u = min(max(u, 1e-12), 1.0 - 1e-12)
        x = math.exp(self.mu + self.sigma * _NORMAL.inv_cdf(u))
        return min(max(x, self.cfg.duration_min_s), self.cfg.duration_max_s)

    def mean_std(self) -> tuple[float, float]:
        """Moments of the clipped distribution (numerical, on a quantile grid)."""
        z = np.array([_NORMAL.inv_cdf(float(q)) for q in self._GRID[::5]])
        x = np.clip(np.exp(self.mu + self.sigma * z), self.cfg.duration_min_s, self.cfg.duration_max_s)
        return float(x.mean()), float(x.std())


class BehaviourPolicy:
    """Proposes each speaker's backchannels frame by frame (see the module docstring).

    Args:
        cfg: the simulator config.
    """

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        hop = cfg.hop_s
        self.hop = hop
        self.durations = LaughDurations(cfg.laugh)
        b = cfg.backchannels
        self._delay = b.laugh_delay_max_s / hop
        self._frame_keyed = cfg.laugh.duration_sampling == "frame"

    @staticmethod
    def laugh_quantile(offset: float, stride: int, slot: int, k: int) -> float:
        """Quantile of a speaker's ``k``-th laugh in a dialog: ``frac(offset + (k * stride + slot) / phi)``.

        Stratified sampling over the whole corpus: ``slot = 2 * dialog_index + speaker`` and
        ``stride = 2 * sessions * dialogs_per_session`` interleave all speakers' laughs into
        one golden-ratio (Weyl) sequence, whose every prefix is spread evenly over (0, 1). The
        durations of a corpus of a few hundred laughs then match the target mean and std far
        more closely than independent draws (the sample std of a log-normal this skewed has a
        ~13 % error at 350 independent laughs). Each laugh's marginal distribution is still
        :class:`LaughDurations`; ``offset`` is uniform per seed.

        Examples:
            >>> qs = [BehaviourPolicy.laugh_quantile(0.3, 4, slot, k) for k in range(5) for slot in range(4)]
            >>> len(qs), all(0.0 <= q < 1.0 for q in qs)
            (20, True)
        """
        return (offset + (k * stride + slot) * _INV_PHI) % 1.0

    def laugh_frames(self, u: float) -> int:
        """A laugh duration in whole frames (at least one)."""
        return max(1, int(round(self.durations.seconds(u) / self.hop)))

    def propose(
        self,
        m: "DyadModel",
        s: "SpeakerState",
        p: "SpeakerState",
        t: int,
        u: list[float],
        rate: float,
        listening: bool,
        partner_turn_ended: bool,
    ) -> list[bool]:
        """Update speaker ``s``'s proposal state for frame ``t``; return laugh/nod/smile/shake on-flags."""
        from dyad.simulate.model import U

        b, hop = self.cfg.backchannels, self.hop
        # laugh: at the partner's laughable cue (after a delay) or at random, never while speaking
        if partner_turn_ended and p.laughable:
            if u[U["cue_laugh"]] < min(1.0, b.p_laugh_at_cue * rate):
                s.pending_laugh = t + int(u[U["laugh_delay"]] * self._delay)
        # a new laugh (or nod, ...) needs one silent frame after the last, so events never merge
        if s.b_end0 >= t:
            s.pending_laugh = -1
        else:
            start = False
            if s.pending_laugh >= 0 and t >= s.pending_laugh:
                s.pending_laugh = -1
                start = True  # a laugh at a cue may run into one's own next turn (speech-laugh)
            else:
                # at random: a listener's laugh, or a speaker's laugh in its own turn (rarer)
                hazard = b.speaking_laugh_rate_hz if s.in_turn else b.random_laugh_rate_hz
                start = u[U["rand_laugh"]] < hazard * rate * hop
            if start:
                if self._frame_keyed:
                    # the onset frame's own draw: same frame, same duration in every rollout
                    q = u[U["laugh_dur"]]
                else:
                    q = self.laugh_quantile(*m.laugh_order[0 if s is m.sp[0] else 1], s.n_laughs)
                s.b_start0, s.b_end0 = t, t + self.laugh_frames(q)
                s.n_laughs += 1
        # nod / smile / shake while listening
        if listening:
            if s.b_end1 < t:
                pr = b.nod_rate_hz * rate * hop
                x = u[U["nod"]]
                if x < pr:
                    d = b.nod_min_s + (b.nod_max_s - b.nod_min_s) * (x / pr)
                    s.b_start1, s.b_end1 = t, t + max(1, int(round(d / hop)))
            if s.b_end2 < t:
                pr = b.smile_rate_hz * rate * hop
                x = u[U["smile"]]
                if x < pr:
                    d = m._lognormal_frames(b.smile_median_s, 0.5, x / pr)
                    s.b_start2, s.b_end2 = t, t + max(1, d)
            if s.b_end3 < t:
                pr = b.shake_rate_hz * hop
                x = u[U["shake"]]
                if x < pr:
                    d = b.shake_min_s + (b.shake_max_s - b.shake_min_s) * (x / pr)
                    s.b_start3, s.b_end3 = t, t + max(1, int(round(d / hop)))
        return [
            s.b_start0 <= t < s.b_end0,
            s.b_start1 <= t < s.b_end1,
            s.b_start2 <= t < s.b_end2,
            s.b_start3 <= t < s.b_end3,
        ]

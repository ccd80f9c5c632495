"""Source-filter audio and head-rotation rendering from the model's per-frame controls.

Voice: a glottal flow-derivative pulse train (Rosenberg pulse, table lookup on a running
phase) plus aspiration/frication noise, through an all-pole filter of three formants per
vowel (``N_VOWELS`` vowels and one fricative filter per speaker, formants scaled for female
voices). Amplitude and f0 are linear ramps inside each frame from the previous frame's value,
so syllable envelopes are smooth. Laughs: the same source at raised pitch, gated by a
4-5 Hz burst envelope (voiced "ha" plus breath noise).

Head: the model's slow posture and gaze-driven yaw, interpolated to 120 Hz, plus nods (pitch)
and shakes (yaw) as sinusoids with an onset ramp, plus white marker jitter.

Rendering is *chunk invariant*: any split of a dialog into consecutive chunks (a single frame
while stepping interactively, thousands of frames while writing a corpus) gives bit-identical
samples. Everything per sample is elementwise IEEE arithmetic or integer table lookup (no
vectorised transcendental whose rounding could depend on the array layout); the running
phase is a sequential ``cumsum`` continued from the carried value; the formant filter is
``scipy.signal.lfilter`` over runs of frames with the same vowel, continued from the carried
filter state.

Examples:
    >>> from dyad.simulate.config import SimConfig
    >>> from dyad.simulate.model import DyadModel
    >>> cfg = SimConfig()
    >>> m = DyadModel(cfg, 0, 0, 0)
    >>> syn = Synthesizer(cfg, m.traits, seed=0, dialog_index=0)
    >>> ctrl = np.stack([m.step((-1, -1)).controls for _ in range(40)])
    >>> audio, head, carry = syn.render(0, ctrl, syn.initial_carry())
    >>> audio.shape, head.shape
    ((2, 16000), (2, 120, 3))
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from dyad.simulate.config import SimConfig
from dyad.simulate.model import C, FRICATIVE, N_VOWELS, SpeakerTraits
from dyad.simulate.rng import FrameStream, Stream, uniform_from_raw

__all__ = ["Synthesizer", "CARRY_FIELDS", "quantize", "to_pcm16"]

#: Per-speaker state carried from one rendered chunk to the next.
CARRY_FIELDS: tuple[str, ...] = (
    "voicing", "noise", "f0", "phase", "z0", "z1", "z2", "z3", "z4", "z5", "pitch", "roll", "yaw",
)
_Z = slice(4, 10)

#: Male formant table (Hz) of the vowels a, e, i, o, u (after Peterson and Barney).
VOWEL_FORMANTS = np.array(
    [[730, 1090, 2440], [530, 1840, 2480], [270, 2290, 3010], [570, 840, 2410], [300, 870, 2240]], dtype=np.float64
)
VOWEL_BANDWIDTHS = np.array([80.0, 100.0, 140.0])
FRICATIVE_FORMANTS = np.array([2600.0, 4200.0, 5800.0])
FRICATIVE_BANDWIDTHS = np.array([600.0, 800.0, 1000.0])

_GLOTTAL_N = 2048
_BURST_N = 1024
_SIN_N = 4096
_TO_PCM = 32768.0
_DITHER = 1e-7


def quantize(x: np.ndarray) -> np.ndarray:
    """Round to the int16 grid ``k / 32768``, ``k`` in [-32768, 32767], as float32.

    This is exactly what reading the written int16 wav back gives (soundfile and
    ``dyad.corpus.audio.load_wav`` divide by 32768), so interactive audio and corpus audio
    are bit-identical.
    """
    return (np.clip(np.round(x * _TO_PCM), -_TO_PCM, _TO_PCM - 1.0) / _TO_PCM).astype(np.float32)


def to_pcm16(x: np.ndarray) -> np.ndarray:
    """int16 samples of audio on the :func:`quantize` grid (exact)."""
    return np.clip(np.round(np.asarray(x, dtype=np.float64) * _TO_PCM), -_TO_PCM, _TO_PCM - 1.0).astype(np.int16)


def _glottal_table(n: int) -> np.ndarray:
    """One period of the Rosenberg glottal flow derivative (lip radiation included), unit peak."""
    ph = (np.arange(n) + 0.5) / n
    rise, fall = 0.4, 0.16
    flow = np.where(
        ph < rise,
        0.5 * (1.0 - np.cos(np.pi * ph / rise)),
        np.where(ph < rise + fall, np.cos(0.5 * np.pi * (ph - rise) / fall), 0.0),
    )
    d = np.diff(np.concatenate([flow, flow[:1]]))
    d -= d.mean()
    return d / np.abs(d).max()


def _allpole(freqs: np.ndarray, bws: np.ndarray, sr: float) -> np.ndarray:
    r = np.exp(-np.pi * bws / sr)
    theta = 2.0 * np.pi * freqs / sr
    a = np.array([1.0])
    for rk, tk in zip(r, theta):
        a = np.convolve(a, [1.0, -2.0 * rk * np.cos(tk), rk * rk])
    return a


class Synthesizer:
    """Renders audio (2, n*400) and head rotation (2, n*3, 3) from model controls (n, 2, K).

    Args:
        cfg: the simulator config.
        traits: the two speakers' traits (f0, formant scale).
        seed: corpus seed (keys the per-sample noise stream).
        dialog_index: the dialog (keys the per-sample noise stream).
    """

    def __init__(self, cfg: SimConfig, traits: tuple[SpeakerTraits, SpeakerTraits], seed: int, dialog_index: int) -> None:
        self.cfg = cfg
        self.traits = traits
        self.sr = float(cfg.audio.sample_rate)
        self.spf = cfg.samples_per_frame
        self.hpf = cfg.head_per_frame
        self.width = self.spf + 4 * ((9 * self.hpf + 3) // 4)
        self.noise = tuple(FrameStream(seed, dialog_index, i, Stream.AUDIO, self.width) for i in (0, 1))
        self.ramp = (np.arange(self.spf, dtype=np.float64) + 1.0) / self.spf
        self.koff = np.arange(self.spf, dtype=np.float64) / self.sr
        self.hramp = (np.arange(self.hpf, dtype=np.float64) + 1.0) / self.hpf
        self.hkoff = np.arange(self.hpf, dtype=np.float64) / cfg.head.rate_hz
        self.glottal = _glottal_table(_GLOTTAL_N)
        lg = cfg.laugh
        ph = (np.arange(_BURST_N) + 0.5) / _BURST_N
        duty = lg.burst_duty
        self.burst_voiced = np.where(ph < duty, np.sin(np.pi * ph / duty) ** 2, 0.0)
        self.burst_noise = 0.2 + 0.8 * np.exp(-ph / 0.12)
        self.sin_table = np.sin(2.0 * np.pi * np.arange(_SIN_N + 1) / _SIN_N)
        self.filters = [self._filters(tr) for tr in traits]

    def _filters(self, tr: SpeakerTraits) -> list[tuple[np.ndarray, np.ndarray]]:
        """All-pole vowel filters (and the fricative filter) normalised to a fixed output RMS."""
        sr = self.sr
        out = []
        n = int(0.2 * sr)
        phase = np.cumsum(np.full(n, tr.f0_hz / sr))
        pulses = self.glottal[((phase - np.floor(phase)) * _GLOTTAL_N).astype(np.int64)]
        white = np.random.default_rng(0).uniform(-1.0, 1.0, n)  # fixed probe signal, not exogenous noise
        for v in range(N_VOWELS + 1):
            if v < N_VOWELS:
                a = _allpole(VOWEL_FORMANTS[v] * tr.formant_scale, VOWEL_BANDWIDTHS * tr.formant_scale, sr)
                probe = pulses
            else:
                a = _allpole(FRICATIVE_FORMANTS, FRICATIVE_BANDWIDTHS, sr)
                probe = white
            y = lfilter([1.0], a, probe)
            rms = float(np.sqrt(np.mean(y[n // 4 :] ** 2)))
            out.append((np.array([1.0 / rms]), a))
        return out

    def initial_carry(self) -> np.ndarray:
        """Carry at the first frame of a dialog, float64 (2, len(CARRY_FIELDS))."""
        c = np.zeros((2, len(CARRY_FIELDS)))
        for i, tr in enumerate(self.traits):
            c[i, 2] = tr.f0_hz
            c[i, 12] = 20.0 if tr.role == "F" else -20.0
        return c

    def _sin(self, x: np.ndarray) -> np.ndarray:
        """sin(2 pi x) by linear interpolation in a table (exact elementwise arithmetic)."""
        f = (x - np.floor(x)) * _SIN_N
        i = f.astype(np.int64)
        w = f - i
        lo = self.sin_table[i]
        return lo + (self.sin_table[i + 1] - lo) * w

    def render(
        self, start: int, controls: np.ndarray, carry: np.ndarray, *, head: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Render frames ``start .. start+n-1``.

        Args:
            start: index of the first frame (selects the per-sample noise).
            controls: float64 (n, 2, len(CONTROL_FIELDS)) from ``DyadModel.step``.
            carry: float64 (2, len(CARRY_FIELDS)) at frame ``start``.
            head: also render head rotation.

        Returns:
            ``(audio, head, carry)``: float32 (2, n*400) microphone channels on the int16
            grid ``k / 32768`` (own voice plus crosstalk), float64 (2, n*3, 3) pitch/roll/yaw in degrees
            (or ``None``), and the carry at frame ``start + n``.
        """
        n = controls.shape[0]
        new = carry.copy()
        voices = []
        heads = []
        for i in (0, 1):
            raw = self.noise[i].raw_block(start, n)
            y = self._voice(i, controls[:, i, :], raw[:, : self.spf], new[i])
            voices.append(y)
            if head:
                heads.append(self._head(controls[:, i, :], raw[:, self.spf :], new[i]))
        xt = self.cfg.audio.crosstalk
        if xt:
            mics = (voices[0] + xt * voices[1], voices[1] + xt * voices[0])
        else:
            mics = (voices[0], voices[1])
        audio = np.stack([quantize(mics[0]), quantize(mics[1])])
        return audio, (np.stack(heads) if head else None), new

    def _ramp(self, prev: float, cur: np.ndarray) -> np.ndarray:
        before = np.concatenate(([prev], cur[:-1]))
        return before[:, None] + (cur - before)[:, None] * self.ramp[None, :]

    def _voice(self, i: int, c: np.ndarray, raw: np.ndarray, carry: np.ndarray) -> np.ndarray:
        n = c.shape[0]
        av = self._ramp(carry[0], c[:, C["voicing"]])
        an = self._ramp(carry[1], c[:, C["noise"]])
        f0 = self._ramp(carry[2], c[:, C["f0"]])
        ph = np.cumsum(np.concatenate(([carry[3]], (f0 / self.sr).ravel())))
        carry[3] = ph[-1]
        ph = ph[1:].reshape(n, self.spf)
        pulses = self.glottal[((ph - np.floor(ph)) * _GLOTTAL_N).astype(np.int64)]
        white = uniform_from_raw(raw) * 2.0 - 1.0
        lt = c[:, C["laugh_t"]]
        laughing = lt >= 0.0
        if laughing.any():
            bp = (np.maximum(lt, 0.0)[:, None] + self.koff[None, :]) * self.cfg.laugh.burst_rate_hz
            bi = ((bp - np.floor(bp)) * _BURST_N).astype(np.int64)
            mv = np.where(laughing[:, None], self.burst_voiced[bi], 1.0)
            mn = np.where(laughing[:, None], self.burst_noise[bi], 1.0)
            src = pulses * av * mv + white * an * mn
        else:
            src = pulses * av + white * an
        # A faint dither keeps the all-pole filters out of subnormal numbers during silence
        # (an exactly silent input lets their state decay into denormals, 30x slower).
        src = (src + white * _DITHER).ravel()
        vowel = c[:, C["vowel"]].astype(np.int64)
        y = np.empty_like(src)
        cuts = np.flatnonzero(np.diff(vowel)) + 1
        bounds = np.concatenate(([0], cuts, [n]))
        z = carry[_Z].copy()
        filters = self.filters[i]
        for a0, a1 in zip(bounds[:-1], bounds[1:]):
            b, a = filters[int(vowel[a0])] if 0 <= vowel[a0] <= FRICATIVE else filters[0]
            s0, s1 = a0 * self.spf, a1 * self.spf
            y[s0:s1], z = lfilter(b, a, src[s0:s1], zi=z)
        carry[_Z] = z
        carry[0] = c[-1, C["voicing"]]
        carry[1] = c[-1, C["noise"]]
        carry[2] = c[-1, C["f0"]]
        return y + white.ravel() * self.cfg.audio.noise_floor

    def _head(self, c: np.ndarray, raw: np.ndarray, carry: np.ndarray) -> np.ndarray:
        n, h = c.shape[0], self.hpf
        hd = self.cfg.head
        jit = (uniform_from_raw(raw[:, : 3 * h]) * 2.0 - 1.0).reshape(n, 3, h) * (hd.jitter_deg * 3.0**0.5)
        out = np.empty((n, h, 3))
        for k, (name, ci) in enumerate((("pitch", 10), ("roll", 11), ("yaw", 12))):
            cur = c[:, C[name]]
            before = np.concatenate(([carry[ci]], cur[:-1]))
            base = before[:, None] + (cur - before)[:, None] * self.hramp[None, :]
            if name == "pitch":
                base = base + self._gesture(c[:, C["nod_t"]], c[:, C["nod_amp"]], hd.nod_hz)
            elif name == "yaw":
                base = base + self._gesture(c[:, C["shake_t"]], np.full(n, hd.shake_amp_deg), hd.shake_hz)
            out[:, :, k] = base + jit[:, k, :]
            carry[ci] = cur[-1]
        return out.reshape(n * h, 3)

    def _gesture(self, t0: np.ndarray, amp: np.ndarray, hz: float) -> np.ndarray:
        on = t0 >= 0.0
        if not on.any():
            return np.zeros((t0.shape[0], self.hpf))
        tt = np.maximum(t0, 0.0)[:, None] + self.hkoff[None, :]
        ramp = np.minimum(1.0, tt / self.cfg.head.attack_s)
        return np.where(on[:, None], amp[:, None] * self._sin(tt * hz) * ramp, 0.0)

"""Audio files: header probing without decoding, loading to 16 kHz mono, atomic writing.

libsndfile silently shortens a truncated WAV to whatever bytes are present, so a half-copied
corpus would otherwise load as a shorter dialog with no error. :func:`wav_info` therefore checks
the RIFF ``data`` chunk size against the bytes on disk and raises :class:`AudioError` naming the
file when they disagree.

Examples:
    >>> info = wav_info("Ses01F_impro01.wav")          # doctest: +SKIP
    >>> info.channels, info.rate, round(info.duration, 2)  # doctest: +SKIP
    (2, 16000, 362.4)
    >>> x, rate = load_wav("Ses01F_impro01.wav", channel=1)  # doctest: +SKIP
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from dyad.atomic import atomic_path
from dyad.corpus.errors import AudioError
from dyad.corpus.model import SAMPLE_RATE, AudioChannel

__all__ = ["WavInfo", "WavChannelLoader", "wav_info", "load_wav", "write_wav", "resampled_length", "channel_from_file"]


@dataclass(frozen=True, slots=True)
class WavInfo:
    """What the header of an audio file says, checked against its size.

    Args:
        path: the file.
        frames: samples per channel at the original rate.
        rate: original sample rate in Hz.
        channels: number of channels.
        subtype: libsndfile subtype, e.g. ``"PCM_16"``.
    """

    path: Path
    frames: int
    rate: int
    channels: int
    subtype: str

    @property
    def duration(self) -> float:
        """Seconds at the original rate."""
        return self.frames / self.rate

    @property
    def frames_16k(self) -> int:
        """Number of samples after resampling to :data:`SAMPLE_RATE`."""
        return resampled_length(self.frames, self.rate)


def resampled_length(frames: int, rate: int) -> int:
    """Length of ``frames`` samples at ``rate`` once resampled to 16 kHz (rounded)."""
    if rate == SAMPLE_RATE:
        return int(frames)
    return int(round(frames * SAMPLE_RATE / rate))


def _check_riff(path: Path) -> None:
    """Raise AudioError if a RIFF/WAVE file's data chunk runs past the end of the file."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] not in (b"RIFF", b"RIFX") or head[8:12] != b"WAVE":
            return  # not RIFF/WAVE (or RF64/another container): libsndfile decides below
        fmt = "<I" if head[:4] == b"RIFF" else ">I"
        pos = 12
        while pos + 8 <= size:
            f.seek(pos)
            chunk = f.read(8)
            if len(chunk) < 8:
                break
            cid, (clen,) = chunk[:4], struct.unpack(fmt, chunk[4:])
            if cid == b"data":
                have = size - (pos + 8)
                # 0 and 0xFFFFFFFF are written by streaming writers that never patch the size.
                if clen not in (0, 0xFFFFFFFF) and have < clen:
                    raise AudioError(
                        f"{path}: truncated WAV: the header declares {clen} bytes of audio data "
                        f"but only {have} are present (incomplete copy or download?)"
                    )
                return
            pos += 8 + clen + (clen & 1)
        raise AudioError(f"{path}: corrupt WAV: no 'data' chunk found")


def wav_info(path: str | Path) -> WavInfo:
    """Probe an audio file's header without decoding the samples.

    Args:
        path: a WAV (or any libsndfile format) file.

    Returns:
        The :class:`WavInfo`.

    Raises:
        AudioError: the file is missing, unreadable, truncated or corrupt (the message names it).

    Examples:
        >>> wav_info("a.wav").rate  # doctest: +SKIP
        16000
    """
    p = Path(path)
    if not p.is_file():
        raise AudioError(f"{p}: audio file not found")
    try:
        _check_riff(p)
        info = sf.info(str(p))
    except AudioError:
        raise
    except (sf.SoundFileError, RuntimeError, OSError, struct.error) as exc:
        raise AudioError(f"{p}: unreadable or corrupt audio file ({exc})") from exc
    if info.frames <= 0 or info.samplerate <= 0:
        raise AudioError(f"{p}: audio file has no samples (frames={info.frames}, rate={info.samplerate})")
    return WavInfo(p, int(info.frames), int(info.samplerate), int(info.channels), str(info.subtype))


def load_wav(path: str | Path, *, channel: int | None = None) -> tuple[np.ndarray, int]:
    """Load one channel (or the mean of all channels) as float32 mono at 16 kHz.

    Args:
        path: the audio file.
        channel: 0-based channel of a multichannel file; ``None`` mixes all channels down.

    Returns:
        ``(samples, original_rate)``: float32 (n,) at 16 kHz (resampled with soxr when the
        file has another rate) and the file's own rate.

    Raises:
        AudioError: missing, truncated or corrupt file, or a channel the file does not have.

    Examples:
        >>> x, rate = load_wav("speaker_A.wav")  # doctest: +SKIP
        >>> x.dtype, rate
        (dtype('float32'), 44100)
    """
    info = wav_info(path)
    if channel is not None and not (0 <= channel < info.channels):
        raise AudioError(f"{info.path}: channel {channel} requested but the file has {info.channels} channel(s)")
    try:
        data, rate = sf.read(str(info.path), dtype="float32", always_2d=True)
    except (sf.SoundFileError, RuntimeError, OSError) as exc:
        raise AudioError(f"{info.path}: cannot decode audio ({exc})") from exc
    if data.shape[0] < info.frames:
        raise AudioError(f"{info.path}: truncated audio: decoded {data.shape[0]} of {info.frames} frames")
    x = data[:, channel] if channel is not None else data.mean(axis=1)
    x = np.ascontiguousarray(x, dtype=np.float32)
    if rate != SAMPLE_RATE:
        import soxr

        x = np.asarray(soxr.resample(x, rate, SAMPLE_RATE, quality="HQ"), dtype=np.float32)
    return x, int(rate)


@dataclass(frozen=True, slots=True)
class WavChannelLoader:
    """Picklable loader of one channel at 16 kHz, trimmed or zero-padded to ``n_samples``.

    A plain object rather than a closure, so dialogs can be sent to worker processes.
    """

    path: Path
    channel: int | None
    n_samples: int

    def __call__(self) -> np.ndarray:
        x, _ = load_wav(self.path, channel=self.channel)
        n = self.n_samples
        if len(x) >= n:
            return x[:n]
        return np.concatenate([x, np.zeros(n - len(x), dtype=np.float32)])


def channel_from_file(info: WavInfo, channel: int | None, n_samples: int | None = None) -> AudioChannel:
    """A lazy :class:`AudioChannel` over one channel of an audio file.

    Args:
        info: the probed file (:func:`wav_info`).
        channel: channel index, or ``None`` for a mono file / mix-down.
        n_samples: length at 16 kHz the channel must have (the dialog length); the decoded
            signal is trimmed or zero-padded to it so both speakers share one clock.

    Examples:
        >>> ch = channel_from_file(wav_info("dialog.wav"), 1)  # doctest: +SKIP
        >>> ch.loaded
        False
    """
    n = info.frames_16k if n_samples is None else int(n_samples)
    loader = WavChannelLoader(info.path, channel, n)
    return AudioChannel(loader, source=info.path, original_rate=info.rate, channel=channel, duration=n / SAMPLE_RATE)


def write_wav(path: str | Path, samples: np.ndarray, rate: int = SAMPLE_RATE) -> Path:
    """Write int16 PCM atomically (temp file in the same folder, then ``os.replace``).

    Args:
        path: destination (parent folders are created).
        samples: float array, (n,) mono or (n, channels); values are clipped to [-1, 1].
        rate: sample rate in Hz.

    Returns:
        The path written.

    Examples:
        >>> write_wav("out/a.wav", np.zeros(16000, np.float32))  # doctest: +SKIP
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    x = np.asarray(samples, dtype=np.float32)
    if x.ndim not in (1, 2):
        raise ValueError(f"{p}: samples must be (n,) or (n, channels), got shape {x.shape}")
    x = np.clip(x, -1.0, 1.0)
    with atomic_path(p) as tmp:
        sf.write(tmp, x, int(rate), subtype="PCM_16", format="WAV")
    return p

"""The corpus model: recorded dyads as two speakers with audio, turns, events and head motion.

Every reader (``iemocap``, ``generic``, ``simulated``) produces these objects and every later
stage (features, rewards, the MDP) reads only these objects, never a reader's files.

Times are seconds on the dialog clock. Intervals are half-open ``[start, end)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from dyad.corpus.errors import CorpusError

#: Sample rate of every audio channel in the corpus model. Readers resample to it.
SAMPLE_RATE = 16_000

#: Event types the platform knows; readers and annotation maps may add others.
KNOWN_EVENT_TYPES: tuple[str, ...] = ("laugh", "smile", "nod", "shake", "gaze_at_partner")


@dataclass(frozen=True, slots=True)
class Event:
    """A typed interval produced by one speaker.

    Args:
        type: event type, e.g. ``"laugh"``; open-ended.
        start: onset in seconds.
        end: offset in seconds (``end >= start``; a point event has ``end == start``).
        source: where it came from, e.g. ``"forced_alignment"``, ``"transcription"``,
            ``"elan:Smile"``, ``"head_motion"``, ``"simulator"``.
        precision: temporal precision in seconds (0.01 for forced alignment, the utterance
            length for a transcription tag, ...).
    """

    type: str
    start: float
    end: float
    source: str = "unknown"
    precision: float = 0.0

    def __post_init__(self) -> None:
        _check_interval(self.start, self.end, f"event {self.type!r}")

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True, slots=True)
class Turn:
    """One utterance interval with its text."""

    start: float
    end: float
    text: str = ""
    utterance_id: str = ""

    def __post_init__(self) -> None:
        _check_interval(self.start, self.end, f"turn {self.utterance_id!r}")

    @property
    def duration(self) -> float:
        return self.end - self.start


def _check_interval(start: float, end: float, what: str) -> None:
    if not (math.isfinite(start) and math.isfinite(end)):
        raise CorpusError(f"{what}: interval [{start}, {end}] is not finite")
    if start < 0:
        raise CorpusError(f"{what}: negative start {start}")
    if end < start:
        raise CorpusError(f"{what}: inverted interval [{start}, {end}]")


class AudioChannel:
    """One speaker's mono audio at :data:`SAMPLE_RATE`, loaded lazily.

    Args:
        loader: returns the float32 samples at 16 kHz when first needed.
        source: the file it comes from (``None`` for in-memory audio).
        original_rate: the rate of the source before resampling.
        channel: the channel index in a multi-channel source, if any.
        duration: the duration in seconds if known without loading.
    """

    __slots__ = ("_loader", "_samples", "source", "original_rate", "channel", "_duration")

    def __init__(
        self,
        loader: Callable[[], np.ndarray],
        *,
        source: Path | None = None,
        original_rate: int = SAMPLE_RATE,
        channel: int | None = None,
        duration: float | None = None,
    ) -> None:
        self._loader = loader
        self._samples: np.ndarray | None = None
        self.source = source
        self.original_rate = int(original_rate)
        self.channel = channel
        self._duration = duration

    @classmethod
    def from_array(cls, samples: np.ndarray, *, source: Path | None = None) -> "AudioChannel":
        arr = np.ascontiguousarray(samples, dtype=np.float32)
        if arr.ndim != 1:
            raise CorpusError(f"audio must be mono (1-D), got shape {arr.shape}")
        ch = cls(lambda: arr, source=source, duration=len(arr) / SAMPLE_RATE)
        ch._samples = arr
        return ch

    @property
    def samples(self) -> np.ndarray:
        if self._samples is None:
            samples = np.ascontiguousarray(self._loader(), dtype=np.float32)
            if samples.ndim != 1:
                raise CorpusError(f"{self.source}: loader returned shape {samples.shape}, expected mono")
            self._samples = samples
            self._duration = len(samples) / SAMPLE_RATE
        return self._samples

    @property
    def loaded(self) -> bool:
        return self._samples is not None

    @property
    def duration(self) -> float:
        if self._duration is None:
            return len(self.samples) / SAMPLE_RATE
        return self._duration

    def release(self) -> None:
        """Drop the loaded samples (they are reloaded on the next access)."""
        if self.source is not None:
            self._samples = None

    def __repr__(self) -> str:
        return (
            f"AudioChannel(source={str(self.source)!r}, channel={self.channel}, "
            f"original_rate={self.original_rate}, loaded={self.loaded})"
        )


@dataclass(slots=True)
class HeadMotion:
    """Head rotation series of a motion-capture wearer.

    Args:
        times: (n,) seconds on the dialog clock, increasing.
        angles: (n, 3) degrees, columns named by ``names`` (``pitch``, ``roll``, ``yaw``).
            Marker dropouts are NaN.
        rate: nominal frame rate in Hz.
    """

    times: np.ndarray
    angles: np.ndarray
    names: tuple[str, str, str] = ("pitch", "roll", "yaw")
    rate: float = 120.0
    source: Path | None = None

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=np.float64)
        self.angles = np.asarray(self.angles, dtype=np.float64)
        if self.times.ndim != 1 or self.angles.shape != (len(self.times), 3):
            raise CorpusError(
                f"{self.source}: head motion needs times (n,) and angles (n, 3), "
                f"got {self.times.shape} and {self.angles.shape}"
            )

    def column(self, name: str) -> np.ndarray:
        return self.angles[:, self.names.index(name)]


@dataclass(slots=True)
class Speaker:
    """One side of a dyad."""

    id: str
    role: str
    audio: AudioChannel | None = None
    turns: list[Turn] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    head: HeadMotion | None = None

    def events_of(self, *types: str) -> list[Event]:
        wanted = set(types)
        return [e for e in self.events if e.type in wanted]

    def event_types(self) -> set[str]:
        return {e.type for e in self.events}


@dataclass(slots=True)
class Dialog:
    """A recorded dyad: exactly two speakers on one clock.

    Args:
        id: unique dialog id.
        session: the unit of leave-one-session-out.
        speakers: the two speakers, in a fixed order (agent index 0 and 1).
        duration: seconds; every per-frame array of the dialog covers ``[0, duration)``.
        metadata: free-form reader metadata (channel mapping decisions, emotions, ...).
    """

    id: str
    session: str
    speakers: tuple[Speaker, Speaker]
    duration: float
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.speakers) != 2:
            raise CorpusError(f"dialog {self.id}: a dyad has 2 speakers, got {len(self.speakers)}")
        if self.speakers[0].id == self.speakers[1].id:
            raise CorpusError(f"dialog {self.id}: both speakers have id {self.speakers[0].id!r}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise CorpusError(f"dialog {self.id}: duration must be positive, got {self.duration}")
        self.speakers = tuple(self.speakers)  # type: ignore[assignment]

    def speaker(self, key: int | str) -> Speaker:
        if isinstance(key, int):
            return self.speakers[key]
        for s in self.speakers:
            if s.id == key or s.role == key:
                return s
        raise KeyError(f"dialog {self.id} has no speaker {key!r}")

    def partner(self, key: int | str) -> Speaker:
        me = self.speaker(key)
        return self.speakers[1] if me is self.speakers[0] else self.speakers[0]

    def index_of(self, key: str) -> int:
        return self.speakers.index(self.speaker(key))


@dataclass(frozen=True, slots=True)
class Skip:
    """Something a reader skipped, and why (reported by ``dyad inspect``)."""

    file: str
    line: int | None
    reason: str

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        return f"{where}: {self.reason}"


@dataclass(slots=True)
class Corpus:
    """A set of dialogs plus what was skipped while reading them."""

    name: str
    dialogs: list[Dialog]
    skipped: list[Skip] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)
    #: input repaired while reading (intervals clipped to the audio end, ambiguous channel maps)
    warnings: list[Skip] = field(default_factory=list)

    def __iter__(self) -> Iterator[Dialog]:
        return iter(self.dialogs)

    def __len__(self) -> int:
        return len(self.dialogs)

    @property
    def sessions(self) -> list[str]:
        return sorted({d.session for d in self.dialogs})

    def dialog(self, dialog_id: str) -> Dialog:
        for d in self.dialogs:
            if d.id == dialog_id:
                return d
        raise KeyError(f"corpus {self.name} has no dialog {dialog_id!r}")

    def select(self, sessions: Iterable[str]) -> "Corpus":
        keep = set(sessions)
        return Corpus(
            self.name, [d for d in self.dialogs if d.session in keep], list(self.skipped),
            dict(self.provenance), list(self.warnings),
        )


def clip_events(
    events: Sequence[Event], duration: float, *, where: str, warn: Callable[[str], None]
) -> list[Event]:
    """Clip events to ``[0, duration]``; report each clip through ``warn``; drop empty ones."""
    out: list[Event] = []
    for e in events:
        if e.end <= duration:
            out.append(e)
            continue
        if e.start >= duration:
            warn(f"{where}: {e.type} event [{e.start:.3f}, {e.end:.3f}] starts after the audio end {duration:.3f}; dropped")
            continue
        warn(f"{where}: {e.type} event [{e.start:.3f}, {e.end:.3f}] clipped to the audio end {duration:.3f}")
        out.append(Event(e.type, e.start, duration, e.source, e.precision))
    return out


def clip_turns(turns: Sequence[Turn], duration: float, *, where: str, warn: Callable[[str], None]) -> list[Turn]:
    """Clip turns to ``[0, duration]`` like :func:`clip_events`."""
    out: list[Turn] = []
    for t in turns:
        if t.end <= duration:
            out.append(t)
        elif t.start >= duration:
            warn(f"{where}: turn {t.utterance_id} [{t.start:.3f}, {t.end:.3f}] starts after the audio end {duration:.3f}; dropped")
        else:
            warn(f"{where}: turn {t.utterance_id} [{t.start:.3f}, {t.end:.3f}] clipped to the audio end {duration:.3f}")
            out.append(Turn(t.start, duration, t.text, t.utterance_id))
    return out


def summarize_events(events: Sequence[Event]) -> Mapping[str, dict[str, float]]:
    """Count and duration statistics per event type (used by ``dyad inspect``)."""
    by_type: dict[str, list[float]] = {}
    for e in events:
        by_type.setdefault(e.type, []).append(e.duration)
    out: dict[str, dict[str, float]] = {}
    for t, d in sorted(by_type.items()):
        a = np.asarray(d)
        out[t] = {"count": int(a.size), "mean": float(a.mean()), "std": float(a.std()), "max": float(a.max())}
    return out

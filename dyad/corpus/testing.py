"""Miniature corpora for tests: a generic-layout folder and an IEMOCAP-layout tree.

Both generators write small deterministic trees and return exactly what a correct reader must
produce (intervals in seconds), so tests of any stage can build a corpus in ``tmp_path``:

    >>> mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")        # doctest: +SKIP
    >>> corpus = read_corpus("iemocap", root=mini.root)                     # doctest: +SKIP
    >>> mini.dialogs["Ses01F_impro01"].laughs["F"]                          # doctest: +SKIP
    [(1.61, 2.1, 'forced_alignment', 0.01)]

The audio is band-limited noise in each speaker's turns with the partner's voice leaking into
the other channel at ``leak`` amplitude (like IEMOCAP's two lapel microphones).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from dyad.corpus.audio import write_wav
from dyad.corpus.model import SAMPLE_RATE

__all__ = [
    "ExpectedDialog",
    "GenericCorpusSpec",
    "MiniIemocap",
    "make_generic_corpus",
    "make_mini_iemocap",
    "speech_like",
]


def speech_like(duration_s: float, turns: Sequence[Sequence[tuple[float, float]]], *, rate: int = SAMPLE_RATE,
                leak: float = 0.1, seed: int = 0) -> np.ndarray:
    """(n, 2) float32 signal: speaker ``i`` loud in channel ``i`` inside its turns, leaking into the other.

    Args:
        duration_s: length in seconds.
        turns: per speaker, ``(start, end)`` intervals where that speaker talks.
        rate: sample rate.
        leak: amplitude of a speaker in the partner's channel (relative to 1).
        seed: noise seed.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate))
    out = (rng.standard_normal((n, 2)) * 0.002).astype(np.float32)  # room noise floor
    for i, spk_turns in enumerate(turns):
        voice = np.zeros(n, dtype=np.float32)
        for s, e in spk_turns:
            a, b = int(round(s * rate)), min(n, int(round(e * rate)))
            voice[a:b] = rng.standard_normal(b - a).astype(np.float32) * 0.2
        out[:, i] += voice
        out[:, 1 - i] += leak * voice
    return out


# --------------------------------------------------------------------------- generic layout
@dataclass
class ExpectedDialog:
    """What a reader must return for one dialog (times in seconds).

    Args:
        id, session, duration: as in :class:`~dyad.corpus.model.Dialog`.
        speakers: speaker ids in order; ``roles`` their roles.
        turns: per role/speaker id, ``(start, end)`` turns in order.
        laughs / events: per role/speaker id, expected events: IEMOCAP laughs as
            ``(start, end, source, precision)``, generic events as ``(type, start, end)``.
        channel_map: role/speaker id -> channel of the stereo file, when stereo.
        head: whether (and whose) head motion exists: speaker id -> number of valid rows.
        extra: anything else a test checks.
    """

    id: str
    session: str
    duration: float
    speakers: tuple[str, str]
    roles: tuple[str, str]
    turns: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    laughs: dict[str, list[tuple[float, float, str, float]]] = field(default_factory=dict)
    events: dict[str, list[tuple[str, float, float]]] = field(default_factory=dict)
    channel_map: dict[str, int] = field(default_factory=dict)
    head: dict[str, int] = field(default_factory=dict)
    extra: dict = field(default_factory=dict)


@dataclass
class GenericCorpusSpec:
    """The written generic corpus and its expected contents."""

    root: Path
    dialogs: dict[str, ExpectedDialog]


def _write_table(path: Path, header: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    sep = "," if path.suffix == ".csv" else "\t"
    lines = [sep.join(header)] + [sep.join("" if v is None else str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def make_generic_corpus(
    root: str | Path,
    *,
    n_dialogs: int = 2,
    n_sessions: int = 2,
    duration_s: float = 4.0,
    stereo: bool = False,
    rate: int = SAMPLE_RATE,
    fmt: str = "tsv",
    head: bool = True,
    annotations: str | None = None,
    seed: int = 0,
) -> GenericCorpusSpec:
    """Write a small generic-layout corpus and return what reading it must give.

    Args:
        root: folder to create.
        n_dialogs: number of dialogs (spread round-robin over ``n_sessions`` sessions).
        duration_s: length of every dialog.
        stereo: one stereo wav per dialog (speaker 0 on channel 1, speaker 1 on channel 0,
            to catch readers that assume the row order) instead of one mono wav per speaker.
        rate: sample rate of the written wavs (not 16 kHz exercises resampling).
        fmt: ``"tsv"`` or ``"csv"`` tables.
        head: write ``head/<dialog>/<speaker 0>.tsv`` at 100 Hz with a dropout row.
        annotations: ``"eaf"`` or ``"textgrid"``: also write smile tiers for speaker 1 in
            ``annotations/<dialog>``, tier named ``<speaker id>_smile``.
        seed: audio noise seed.
    """
    base = Path(root)
    base.mkdir(parents=True, exist_ok=True)
    ext = f".{fmt}"
    spk_rows, turn_rows, event_rows = [], [], []
    expected: dict[str, ExpectedDialog] = {}
    for k in range(n_dialogs):
        did = f"dyad{k:02d}"
        session = f"S{k % n_sessions + 1}"
        ids = (f"{did}_A", f"{did}_B")
        # Speaker A talks first, B answers; fixed, hand-checkable times (ms grid).
        ta = [(0.25, 1.5), (2.5, 3.25)]
        tb = [(1.5, 2.5), (3.25, duration_s - 0.25)]
        events_a = [("laugh", 1.0, 1.375), ("nod", 2.6, 2.9)]
        events_b = [("laugh", 2.0, 2.25), ("gaze_at_partner", 0.5, 1.75)]
        sig = speech_like(duration_s, [ta, tb], rate=rate, seed=seed + k)
        if stereo:
            wav = f"audio/{did}.wav"
            write_wav(base / wav, sig[:, ::-1], rate)  # A on channel 1, B on channel 0
            spk_rows += [(did, session, ids[0], "L", wav, 1), (did, session, ids[1], "R", wav, 0)]
        else:
            for i, sid in enumerate(ids):
                wav = f"audio/{sid}.wav"
                write_wav(base / wav, sig[:, i], rate)
                spk_rows.append((did, session, sid, "L" if i == 0 else "R", wav, None))
        for i, (sid, tt) in enumerate(zip(ids, (ta, tb))):
            for j, (s, e) in enumerate(tt):
                turn_rows.append((did, sid, s, e, f"{sid}_{j:03d}", f"turn {j} of {sid}"))
        for sid, evs in zip(ids, (events_a, events_b)):
            for typ, s, e in evs:
                event_rows.append((did, sid, typ, s, e, "annotator", 0.01))
        exp = ExpectedDialog(
            did, session, duration_s, ids, ("L", "R"),
            turns={ids[0]: ta, ids[1]: tb},
            events={ids[0]: list(events_a), ids[1]: list(events_b)},
            channel_map={ids[0]: 1, ids[1]: 0} if stereo else {},
        )
        if head:
            t = np.arange(0, duration_s, 0.01)
            ang = np.stack([np.sin(t), np.cos(t), 0.1 * t], axis=1)
            hd = base / "head" / did
            hd.mkdir(parents=True, exist_ok=True)
            lines = ["time\tpitch\troll\tyaw"]
            for i, (ti, a) in enumerate(zip(t, ang)):
                cells = ["", "", ""] if i == 5 else [f"{v:.6f}" for v in a]  # a marker dropout
                lines.append("\t".join([f"{ti:.4f}", *cells]))
            (hd / f"{ids[0]}.tsv").write_text("\n".join(lines) + "\n", encoding="utf-8")
            exp.head = {ids[0]: len(t)}
        if annotations:
            smiles = [(0.75, 1.25), (3.5, 3.625)]
            _write_annotation(base / "annotations", did, annotations, {f"{ids[1]}_smile": smiles}, duration_s)
            exp.events[ids[1]] += [("smile", s, e) for s, e in smiles]
        expected[did] = exp
    has_channel = stereo
    spk_header = ["dialog", "session", "speaker", "role", "audio"] + (["channel"] if has_channel else [])
    _write_table(base / f"speakers{ext}", spk_header, [r if has_channel else r[:5] for r in spk_rows])
    _write_table(base / f"turns{ext}", ["dialog", "speaker", "start", "end", "utterance", "text"], turn_rows)
    _write_table(base / f"events{ext}", ["dialog", "speaker", "type", "start", "end", "source", "precision"], event_rows)
    (base / "corpus.json").write_text(json.dumps({"name": "mini-generic", "provenance": {"generator": "dyad.corpus.testing"},
                                                  "dialogs": {d: {"topic": "test"} for d in expected}}), encoding="utf-8")
    return GenericCorpusSpec(base, expected)


def _write_annotation(folder: Path, dialog: str, kind: str, tiers: dict[str, list[tuple[float, float]]], duration: float) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if kind == "eaf":
        from pympi.Elan import Eaf

        eaf = Eaf()
        for name, spans in tiers.items():
            eaf.add_tier(name)
            for s, e in spans:
                eaf.add_annotation(name, int(round(s * 1000)), int(round(e * 1000)), "x")
        eaf.remove_tier("default")
        path = folder / f"{dialog}.eaf"
        eaf.to_file(str(path))
        return path
    if kind == "textgrid":
        from pympi.Praat import TextGrid

        tg = TextGrid(xmax=duration)
        for name, spans in tiers.items():
            tier = tg.add_tier(name, tier_type="IntervalTier")
            for s, e in spans:
                tier.add_interval(s, e, "smile")
        path = folder / f"{dialog}.TextGrid"
        tg.to_file(str(path))
        return path
    raise ValueError(f"annotation kind must be 'eaf' or 'textgrid', got {kind!r}")

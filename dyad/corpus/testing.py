"""Miniature corpora for tests: a generic-layout folder and an IEMOCAP-layout tree.

Both generators write small deterministic trees and return exactly what a correct reader must
produce (intervals in seconds), so tests of any stage can build a corpus in ``tmp_path``:

    >>> mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")        # doctest: +SKIP
    >>> corpus = read_corpus("iemocap", root=mini.root)                     # doctest: +SKIP
    >>> mini.dialogs["Ses01F_impro01"].laughs["F"]                          # doctest: +SKIP
    [(0.8, 1.1, 'forced_alignment', 0.01), (4.1, 5.7, 'transcription', 1.6)]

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


# --------------------------------------------------------------------------- IEMOCAP layout
@dataclass
class MiniIemocap:
    """The written miniature IEMOCAP tree and what the reader must return.

    Args:
        root: the ``IEMOCAP_full_release`` folder.
        dialogs: dialog id -> :class:`ExpectedDialog` (turns and laughs keyed by role
            ``"F"``/``"M"``; ``channel_map`` role -> channel; ``head`` speaker id -> rows).
        unmatched_lines: transcription lines that are not utterances, per dialog.
        no_mocap: dialogs without motion capture.
    """

    root: Path
    dialogs: dict[str, ExpectedDialog]
    unmatched_lines: dict[str, int]
    no_mocap: list[str]


@dataclass
class _Utt:
    num: str  # "000", "XX0"
    who: str
    start: float
    end: float
    text: str
    # wdseg rows (SFrm, EFrm, word); None = no alignment file
    align: list[tuple[int, int, str]] | None


def _fa(words: Sequence[tuple[int, int, str]]) -> str:
    rows = ["\t SFrm  EFrm    SegAScr Word"]
    rows += [f"\t{s:5d} {e:5d} {-1000 * (e - s + 1):10d} {w}" for s, e, w in words]
    rows.append(" Total score:    -12345678")
    return "\n".join(rows) + "\n"


def _mini_dialogs() -> dict[str, dict]:
    """The hand-written content of the miniature tree (hand-checkable 10 ms arithmetic)."""
    return {
        "Ses01F_impro01": dict(session="Session1", order="FM", duration=8.0, mocap="named", utts=[
            # aligned laugh in two touching rows -> one laugh [0.5 + 0.30, 0.5 + 0.60)
            _Utt("000", "F", 0.5, 2.0, "Hello there [LAUGHTER] yes.",
                 [(0, 9, "<s>"), (10, 29, "HELLO"), (30, 44, "++LAUGHTER++"), (45, 59, "++LAUGHTER++"), (60, 99, "YES"), (100, 149, "</s>")]),
            _Utt("000", "M", 2.2, 3.6, "Oh really.", [(0, 20, "<s>"), (21, 80, "OH"), (81, 139, "REALLY(2)")]),
            # XX line tagged [LAUGHTER]: no alignment exists -> coarse [3.6, 4.0)
            _Utt("XX0", "M", 3.6, 4.0, "[LAUGHTER]", None),
            # tagged line whose alignment file is missing -> coarse [4.1, 5.7)
            _Utt("001", "F", 4.1, 5.7, "[LAUGHTER] That's funny.", None),
            # untagged line whose alignment has a laugh -> fine [5.8 + 1.00, 5.8 + 1.30)
            _Utt("001", "M", 5.8, 7.3, "Yeah right.", [(0, 9, "<sil>"), (10, 99, "YEAH"), (100, 129, "++LAUGHTER++"), (130, 149, "RIGHT")]),
        ]),
        "Ses01M_script01_1": dict(session="Session1", order="MF", duration=6.0, mocap="positional", utts=[
            _Utt("000", "M", 0.3, 2.1, "I came [LAUGHTER] back.", [(0, 49, "I"), (50, 69, "++LAUGHTER++"), (70, 179, "BACK")]),
            _Utt("000", "F", 2.4, 4.2, "Did you? [BREATHING]", [(0, 179, "DID")]),
            _Utt("001", "M", 4.4, 5.6, "Yes.", [(0, 119, "YES")]),
        ]),
        "Ses02F_impro02": dict(session="Session2", order="FM", duration=5.0, mocap=None, utts=[
            _Utt("000", "F", 0.2, 1.9, "No motion capture here [LAUGHTER].",
                 [(0, 99, "NO"), (100, 119, "++LAUGHTER++"), (125, 139, "++LAUGHTER++"), (140, 169, "</s>")]),
            _Utt("000", "M", 2.1, 4.5, "Fine.", [(0, 239, "FINE")]),
        ]),
        "Ses05M_script01_1b": dict(session="Session5", order="MF", duration=5.0, mocap="alias", utts=[
            _Utt("000", "M", 0.4, 2.0, "The b part.", [(0, 159, "PART")]),
            _Utt("000", "F", 2.3, 4.6, "[LAUGHTER] okay.", [(0, 229, "OKAY")]),
        ]),
    }


def make_mini_iemocap(root: str | Path, *, seed: int = 0, leak: float = 0.15) -> MiniIemocap:
    """Write a miniature IEMOCAP release covering every quirk of the real layout.

    Quirks covered: transcription lines that are not utterances (skipped, counted), an ``XX``
    out-of-turn utterance tagged ``[LAUGHTER]``, a tagged utterance whose alignment is missing,
    laughs found only in the alignment, touching ``++LAUGHTER++`` rows (merged), pronunciation
    variants, stereo wavs in both channel orders, a dialog without motion capture, motion capture
    with and without column names and with NaN dropouts, and ``Ses05M_script01_1b`` whose motion
    capture is stored as ``Ses05M_script01_1``. Also writes EmoEvaluation and lab files.

    Args:
        root: the ``IEMOCAP_full_release`` folder to create.
        seed: audio noise seed.
        leak: partner's voice amplitude in an actor's channel.

    Returns:
        :class:`MiniIemocap` with the exact expected intervals.
    """
    base = Path(root)
    spec = _mini_dialogs()
    expected: dict[str, ExpectedDialog] = {}
    unmatched: dict[str, int] = {}
    no_mocap: list[str] = []
    for k, (did, d) in enumerate(spec.items()):
        sdir = base / d["session"]
        ddir = sdir / "dialog"
        for sub in ("wav", "transcriptions", "EmoEvaluation/Categorical", "MOCAP_head", "MOCAP_hand"):
            (ddir / sub).mkdir(parents=True, exist_ok=True)
        sess = did[3:5]
        utts: list[_Utt] = d["utts"]
        uid = lambda u: f"{did}_{u.who}{u.num}"  # noqa: E731
        # transcription: utterances in time order, plus lines the reader must skip
        lines = [f"{uid(u)} [{u.start:07.4f}-{u.end:07.4f}]: {u.text}" for u in sorted(utts, key=lambda u: u.start)]
        extra = ["M: [BREATHING] (an annotator's note)", "", "F: no timestamp here"] if k % 2 == 0 else ["% comment line"]
        lines[1:1] = extra
        unmatched[did] = sum(1 for x in extra if x.strip())
        (ddir / "transcriptions" / f"{did}.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
        # EmoEvaluation (header, blank-line separated blocks)
        emo = ["% [START_TIME - END_TIME] TURN_NAME EMOTION [V, A, D]", ""]
        for u in utts:
            if u.num.startswith("XX"):
                continue
            emo += [f"[{u.start:.4f} - {u.end:.4f}]\t{uid(u)}\tneu\t[2.5000, 2.5000, 2.5000]", "C-E2:\tNeutral;\t()", ""]
        (ddir / "EmoEvaluation" / f"{did}.txt").write_text("\n".join(emo), encoding="utf-8")
        # lab files (not needed by the reader; present in the release)
        for who in "FM":
            lab = ddir / "lab" / f"Ses{sess}_{who}"
            lab.mkdir(parents=True, exist_ok=True)
            rows = [f"{u.start:.4f} {u.end:.4f} {uid(u)}" for u in utts if u.who == who]
            (lab / f"{did}.lab").write_text("\n".join([f"Ses{sess}_{who}"] + rows) + "\n", encoding="utf-8")
        # forced alignment
        fa = sdir / "sentences" / "ForcedAlignment" / did
        fa.mkdir(parents=True, exist_ok=True)
        for u in utts:
            if u.align is not None:
                (fa / f"{uid(u)}.wdseg").write_text(_fa(u.align), encoding="utf-8")
        # stereo wav in the dialog's channel order
        turns = {w: [(u.start, u.end) for u in utts if u.who == w] for w in "FM"}
        order = d["order"]
        sig = speech_like(d["duration"], [turns[order[0]], turns[order[1]]], leak=leak, seed=seed + k)
        write_wav(ddir / "wav" / f"{did}.wav", sig)
        # expected laughs (the reader's documented arithmetic: start + frame * 0.01, EFrm inclusive)
        laughs: dict[str, list[tuple[float, float, str, float]]] = {"F": [], "M": []}
        for u in utts:
            fine = []
            if u.align is not None:
                rows = sorted((s, e) for s, e, w in u.align if w.upper().startswith("++LAUGHTER++"))
                merged: list[list[int]] = []
                for s, e in rows:
                    if merged and s == merged[-1][1] + 1:
                        merged[-1][1] = e
                    else:
                        merged.append([s, e])
                fine = [(round(u.start + s * 0.01, 6), round(u.start + (e + 1) * 0.01, 6), "forced_alignment", 0.01) for s, e in merged]
            if fine:
                laughs[u.who] += fine
            elif "[LAUGHTER]" in u.text:
                laughs[u.who].append((u.start, u.end, "transcription", round(u.end - u.start, 6)))
        exp = ExpectedDialog(
            did, d["session"], d["duration"], (f"Ses{sess}_F", f"Ses{sess}_M"), ("F", "M"),
            turns={w: sorted(turns[w]) for w in "FM"},
            laughs={w: sorted(v) for w, v in laughs.items()},
            channel_map={order[0]: 0, order[1]: 1},
        )
        # motion capture of the marker wearer (6th character)
        wearer = did[5]
        if d["mocap"] is None:
            no_mocap.append(did)
        else:
            name = "Ses05M_script01_1" if d["mocap"] == "alias" else did
            rate = 120.0
            n = int(d["duration"] * rate)
            t = (np.arange(n) + 1) / rate
            ang = np.stack([10 * np.sin(2 * np.pi * t), 5 * np.cos(t), t], axis=1)
            header = "Frame# Time pitch roll yaw tra_x tra_y tra_z" if d["mocap"] != "positional" else "Frame# Time H1 H2 H3 T1 T2 T3"
            rows = [header, "  (units) deg deg deg mm mm mm"]
            for i in range(n):
                a = ["NaN", "NaN", "NaN"] if 20 <= i < 26 else [f"{v:.4f}" for v in ang[i]]
                rows.append(" ".join([str(i + 1), f"{t[i]:.5f}", *a, "1.0", "2.0", "3.0"]))
            (ddir / "MOCAP_head" / f"{name}.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
            exp.head = {f"Ses{sess}_{wearer}": n}
            exp.extra["mocap_nan_rows"] = 6
            exp.extra["mocap_first_pitch"] = float(f"{ang[0, 0]:.4f}")
        expected[did] = exp
    (base / "README.txt").write_text("Miniature IEMOCAP tree written by dyad.corpus.testing\n", encoding="utf-8")
    (base / "Documentation").mkdir(exist_ok=True)
    return MiniIemocap(base, expected, unmatched, no_mocap)

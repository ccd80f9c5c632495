"""Write a simulated corpus: the generic layout (default) or the IEMOCAP tree.

``simulate_corpus`` generates ``sessions x dialogs_per_session`` dialogs (two speakers per
session, female = speaker 0, male = speaker 1, as in IEMOCAP), writes them to a temporary
folder next to ``out`` and renames it into place, so an interrupted run never leaves a
partial corpus. Every dialog also gets ``sim/<dialog>.npz`` (its latent-state checkpoints,
events and engagement trace: see :class:`~dyad.simulate.recording.Recording`), which the
``simulated`` reader exposes as ``dialog.metadata["sim_state"]``.

Generic layout (``docs/data.md``)::

    OUT/speakers.tsv  turns.tsv  events.tsv  corpus.json
        audio/<dialog>.wav               stereo int16 16 kHz, channel 0 = F, 1 = M
        head/<dialog>/<speaker>.tsv      head rotation of the marker wearer(s), 120 Hz
        sim/<dialog>.npz

IEMOCAP layout (``/work/shared/reference/iemocap-format.md``): ``Session<k>/dialog/{wav,
transcriptions, EmoEvaluation, lab, MOCAP_head}`` and ``Session<k>/sentences/ForcedAlignment``
with ``++LAUGHTER++`` rows. A laugh becomes an utterance of its own (text ``[LAUGHTER]``) or,
when it overlaps one of the speaker's turns, part of that turn's utterance, as in the release.

Examples:
    >>> from dyad.simulate.config import SimConfig
    >>> simulate_corpus(SimConfig(sessions=1, dialogs_per_session=1, minutes=0.2), "out/sim")  # doctest: +SKIP
    PosixPath('out/sim')
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from dyad.atomic import atomic_path
from dyad.atomic import atomic_dir
from dyad.simulate.config import SimConfig, sim_config_from
from dyad.simulate.recording import EVENT_TYPES, Recording, record_dialog
from dyad.simulate.synthesis import to_pcm16

__all__ = ["simulate_corpus", "record_corpus", "dialog_plan", "DialogPlan", "LAYOUTS"]

LAYOUTS = ("generic", "iemocap")
_ROLES = ("F", "M")
_NAME_KINDS = [f"impro{j:02d}" for j in range(1, 10)] + [f"script{j:02d}" for j in range(1, 10)] + [
    f"impro{j:02d}{x}" for x in "ab" for j in range(1, 10)
]


class DialogPlan:
    """Names and indices of one dialog of the corpus."""

    __slots__ = ("index", "session_index", "dialog_id", "session", "wearers")

    def __init__(self, index: int, session_index: int, dialog_id: str, session: str, wearers: tuple[int, ...]) -> None:
        self.index = index
        self.session_index = session_index
        self.dialog_id = dialog_id
        self.session = session
        self.wearers = wearers

    def speaker_id(self, i: int) -> str:
        return f"Ses{self.session_index + 1:02d}_{_ROLES[i]}"


def dialog_plan(cfg: SimConfig) -> list[DialogPlan]:
    """The dialogs of a corpus: global index, session, IEMOCAP-style id, motion-capture wearer(s).

    Dialog ``d`` of a session is recorded with the markers on speaker ``d mod 2`` (F, M, F, ...)
    and is named ``Ses<ss><W>_<kind>`` like IEMOCAP (``Ses01F_impro01``, ``Ses01M_impro01``, ...).
    """
    if cfg.dialogs_per_session > 2 * len(_NAME_KINDS):
        raise ValueError(f"simulate: at most {2 * len(_NAME_KINDS)} dialogs per session, got {cfg.dialogs_per_session}")
    out = []
    for s in range(cfg.sessions):
        for d in range(cfg.dialogs_per_session):
            w = d % 2
            did = f"Ses{s + 1:02d}{_ROLES[w]}_{_NAME_KINDS[d // 2]}"
            mode = cfg.head.wearer
            wearers = (0, 1) if mode == "both" else ((w,) if mode == "alternate" else (int(mode),))
            out.append(DialogPlan(s * cfg.dialogs_per_session + d, s, did, f"Session{s + 1}", wearers))
    return out


def record_corpus(cfg: SimConfig | Any, *, audio: bool = False, progress: bool = False) -> list[Recording]:
    """Simulate every dialog of a corpus in memory, by default latent-only (no audio synthesis).

    The latent-only path runs the generative model without rendering audio, head motion or
    the synthesis controls: the turns, events, engagement traces and state checkpoints are the
    ones :func:`simulate_corpus` would write (same seed, same dialog keys), about 7x faster
    than writing the corpus (``benchmarks/simulator.py``: 2.0 vs 14.8 s of one core per hour). Use it for corpus statistics (the calibration figures, the laugh
    durations at paper scale) and for event-level ground truth
    (``InteractivePartner(..., audio=False, recording=rec)``); its checkpoints cannot restore
    audio.

    Args:
        cfg: the simulator config (or a mapping of its fields).
        audio: also render audio (then the recordings' checkpoints carry the synthesis state;
            the audio itself is dropped).
        progress: show a tqdm progress bar (frames simulated).

    Returns:
        One :class:`~dyad.simulate.recording.Recording` per dialog, in :func:`dialog_plan` order.

    Examples:
        >>> recs = record_corpus(SimConfig(sessions=1, dialogs_per_session=2, minutes=0.5))
        >>> [r.dialog_id for r in recs], recs[0].n_frames
        (['Ses01F_impro01', 'Ses01M_impro01'], 1200)
    """
    cfg = sim_config_from(cfg)
    plans = dialog_plan(cfg)
    bar = _progress(progress, len(plans) * cfg.frames_per_dialog)
    try:
        return [
            record_dialog(cfg, cfg.seed, plan.index, plan.session_index, dialog_id=plan.dialog_id, audio=audio,
                          on_frames=bar.update if bar is not None else None)[0]
            for plan in plans
        ]
    finally:
        if bar is not None:
            bar.close()


def _fmt(x: float) -> str:
    return f"{x:.4f}"


def simulate_corpus(
    cfg: SimConfig | Any,
    out: str | Path,
    *,
    layout: str = "generic",
    progress: bool = True,
    overwrite: bool = False,
) -> Path:
    """Generate and write a simulated corpus.

    Args:
        cfg: the simulator config (or a mapping of its fields).
        out: the corpus folder to create.
        layout: ``"generic"`` or ``"iemocap"``.
        progress: show a tqdm progress bar (frames simulated).
        overwrite: replace an existing ``out``.

    Returns:
        ``out`` as a :class:`Path`.

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is false.
        ValueError: unknown layout, or more than 5 sessions or ``head.wearer="both"`` for the
            IEMOCAP layout.
    """
    cfg = sim_config_from(cfg)
    if layout not in LAYOUTS:
        raise ValueError(f"simulate: layout must be one of {list(LAYOUTS)}, got {layout!r}")
    if layout == "iemocap" and cfg.sessions > 5:
        raise ValueError(f"simulate: the IEMOCAP layout has at most 5 sessions (Session1..5), got {cfg.sessions}")
    if layout == "iemocap" and cfg.head.wearer == "both":
        # an IEMOCAP dialog has one MOCAP_head file: the tree cannot carry a second wearer
        raise ValueError("simulate: head.wearer=both is not possible with layout=iemocap (IEMOCAP's "
                         "MOCAP_head holds one wearer per dialog); use wearer=alternate|0|1, or layout=generic")
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite=True (dyad simulate overwrite=true) to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    plans = dialog_plan(cfg)
    bar = _progress(progress, len(plans) * cfg.frames_per_dialog)
    try:
        with atomic_dir(out) as tmp:
            meta: dict[str, Any] = {}
            tables = _Tables()
            for plan in plans:
                if bar is not None:
                    bar.set_postfix_str(plan.dialog_id)
                rec, audio, head = record_dialog(
                    cfg, cfg.seed, plan.index, plan.session_index, dialog_id=plan.dialog_id,
                    on_frames=bar.update if bar is not None else None,
                )
                rel_state = f"sim/{plan.dialog_id}.npz"
                rec.save(tmp / rel_state)
                if layout == "generic":
                    _write_generic_dialog(tmp, plan, rec, audio, head, tables)
                else:
                    _write_iemocap_dialog(tmp, plan, rec, audio, head)
                eng = rec.engagement.astype(np.float64)
                meta[plan.dialog_id] = {
                    "sim_state": rel_state, "dialog_index": plan.index, "session_index": plan.session_index,
                    "mocap_wearer": [plan.speaker_id(w) for w in plan.wearers],
                    "mean_engagement": [round(float(eng[:, 0].mean()), 6), round(float(eng[:, 1].mean()), 6)],
                }
            if layout == "generic":
                tables.write(tmp)
            corpus_json = {
                "name": "simulated",
                "provenance": {"reader": "simulated", "simulator": "dyad.simulate", "layout": layout,
                               "config": asdict(cfg), "seed": cfg.seed},
                "dialogs": meta,
            }
            (tmp / "corpus.json").write_text(json.dumps(corpus_json, indent=1, sort_keys=True) + "\n")
    finally:
        if bar is not None:
            bar.close()
    return out


def _progress(enabled: bool, total: int) -> Any:
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="frame", unit_scale=True, desc="simulate", smoothing=0.1)


def _write_wav(path: Path, audio: np.ndarray) -> None:
    """Stereo int16 PCM at 16 kHz, atomically (temp file in the same folder, then rename).

    The samples are written as integers (``to_pcm16``), not through a float conversion, so
    reading the file back gives exactly the interactive partner's audio.
    """
    import soundfile as sf

    with atomic_path(path) as tmp:
        sf.write(tmp, to_pcm16(audio).T, 16000, subtype="PCM_16", format="WAV")


# ---------------------------------------------------------------- generic layout
class _Tables:
    def __init__(self) -> None:
        self.speakers = ["dialog\tsession\tspeaker\trole\taudio\tchannel"]
        self.turns = ["dialog\tspeaker\tstart\tend\tutterance\ttext"]
        self.events = ["dialog\tspeaker\ttype\tstart\tend\tsource\tprecision"]

    def write(self, root: Path) -> None:
        for name, rows in (("speakers", self.speakers), ("turns", self.turns), ("events", self.events)):
            (root / f"{name}.tsv").write_text("\n".join(rows) + "\n")


def _write_generic_dialog(root: Path, plan: DialogPlan, rec: Recording, audio: np.ndarray, head: np.ndarray, tables: _Tables) -> None:
    did = plan.dialog_id
    _write_wav(root / "audio" / f"{did}.wav", audio)
    for i in (0, 1):
        sid = plan.speaker_id(i)
        tables.speakers.append(f"{did}\t{plan.session}\t{sid}\t{_ROLES[i]}\taudio/{did}.wav\t{i}")
        for k, t in enumerate(rec.turn_objects(i)):
            tables.turns.append(f"{did}\t{sid}\t{_fmt(t.start)}\t{_fmt(t.end)}\t{did}_{_ROLES[i]}{k:03d}\t{t.text}")
        for e in rec.event_objects(i):
            tables.events.append(f"{did}\t{sid}\t{e.type}\t{_fmt(e.start)}\t{_fmt(e.end)}\tsimulator\t0")
    for w in plan.wearers:
        _write_head_table(root / "head" / did / f"{plan.speaker_id(w)}.tsv", head[w], rec.cfg.head.rate_hz)


def _write_head_table(path: Path, angles: np.ndarray, rate: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    times = np.arange(len(angles)) / rate
    with open(path, "w") as f:
        f.write("time\tpitch\troll\tyaw\n")
        np.savetxt(f, np.column_stack([times, angles]), fmt=["%.6f", "%.4f", "%.4f", "%.4f"], delimiter="\t")


# ---------------------------------------------------------------- IEMOCAP layout
def _utterances(rec: Recording, i: int) -> list[dict[str, Any]]:
    """Speaker ``i``'s utterances: turns, with laughs merged into the turns they overlap."""
    items = [(t.start, t.end, "turn", t) for t in rec.turn_objects(i)]
    items += [(e.start, e.end, "laugh", e) for e in rec.event_objects(i) if e.type == "laugh"]
    items.sort(key=lambda x: (x[0], x[1]))
    groups: list[dict[str, Any]] = []
    for start, end, kind, obj in items:
        if groups and start < groups[-1]["end"]:
            g = groups[-1]
            g["end"] = max(g["end"], end)
        else:
            g = {"start": start, "end": end, "turns": [], "laughs": []}
            groups.append(g)
        g["turns" if kind == "turn" else "laughs"].append(obj)
    return groups


def _wdseg(g: dict[str, Any]) -> str:
    """Sphinx-3 style word segmentation of one utterance (10 ms frames from its start)."""
    u0 = g["start"]
    n = max(1, int(math.floor((g["end"] - u0) / 0.01 + 0.5)))
    fr = lambda x: int(math.floor((x - u0) / 0.01 + 0.5))  # noqa: E731
    laughs = sorted((fr(e.start), fr(e.end) - 1) for e in g["laughs"])
    words = [w.upper() for t in g["turns"] for w in t.text.split()] or ["<sil>"]
    rows: list[tuple[int, int, str]] = []
    pos, wi = 0, 0

    def fill(a: int, b: int) -> None:
        nonlocal wi
        k = a
        while k <= b:
            e = min(b, k + 24)
            rows.append((k, e, words[wi % len(words)]))
            wi += 1
            k = e + 1

    for a, b in laughs:
        if a > pos:
            fill(pos, a - 1)
        rows.append((a, max(a, b), "++LAUGHTER++"))
        pos = max(a, b) + 1
    if pos < n:
        fill(pos, n - 1)
    lines = ["\t SFrm  EFrm    SegAScr Word"]
    for a, b, w in rows:
        lines.append(f"\t{a:5d} {b:5d} {-1000 * (b - a + 1):10d} {w}")
    lines.append(f" Total score:    {-1000 * n}")
    return "\n".join(lines) + "\n"


def _write_iemocap_dialog(root: Path, plan: DialogPlan, rec: Recording, audio: np.ndarray, head: np.ndarray) -> None:
    did = plan.dialog_id
    sess = root / plan.session
    ddir = sess / "dialog"
    _write_wav(ddir / "wav" / f"{did}.wav", audio)
    lines: list[tuple[float, str]] = []
    emo: list[tuple[float, str]] = []
    align = sess / "sentences" / "ForcedAlignment" / did
    align.mkdir(parents=True, exist_ok=True)
    for i in (0, 1):
        role = _ROLES[i]
        lab = [f"{did} {role}"]
        for k, g in enumerate(_utterances(rec, i)):
            uid = f"{did}_{role}{k:03d}"
            text = " ".join(t.text for t in g["turns"])
            if g["laughs"]:
                text = (text + " [LAUGHTER]").strip()
            lines.append((g["start"], f"{uid} [{g['start']:08.4f}-{g['end']:08.4f}]: {text}"))
            emo.append((g["start"], f"[{g['start']:.4f} - {g['end']:.4f}]\t{uid}\t{'hap' if g['laughs'] else 'neu'}\t[2.5000, 2.5000, 2.5000]\n"
                        f"C-E1:\t{'Happiness' if g['laughs'] else 'Neutral'};\t()\nA-E1:\tval 3; act 3; dom  3;\t()\n"))
            lab.append(f"{g['start']:.4f} {g['end']:.4f} {uid}")
            (align / f"{uid}.wdseg").write_text(_wdseg(g))
        (ddir / "lab" / f"Ses{plan.session_index + 1:02d}_{role}").mkdir(parents=True, exist_ok=True)
        (ddir / "lab" / f"Ses{plan.session_index + 1:02d}_{role}" / f"{did}.lab").write_text("\n".join(lab) + "\n")
    (ddir / "transcriptions").mkdir(parents=True, exist_ok=True)
    (ddir / "transcriptions" / f"{did}.txt").write_text("\n".join(x for _, x in sorted(lines)) + "\n")
    (ddir / "EmoEvaluation").mkdir(parents=True, exist_ok=True)
    (ddir / "EmoEvaluation" / f"{did}.txt").write_text(
        "% [START_TIME - END_TIME] TURN_NAME EMOTION [V, A, D]\n\n" + "\n".join(x for _, x in sorted(emo))
    )
    w = plan.wearers[0]
    rate = rec.cfg.head.rate_hz
    ang = head[w]
    times = np.arange(len(ang)) / rate
    (ddir / "MOCAP_head").mkdir(parents=True, exist_ok=True)
    with open(ddir / "MOCAP_head" / f"{did}.txt", "w") as f:
        f.write("Frame# Time pitch roll yaw tra_x tra_y tra_z\n")
        f.write("# deg deg deg mm mm mm\n")
        data = np.column_stack([np.arange(1, len(ang) + 1), times, ang, np.zeros((len(ang), 3))])
        np.savetxt(f, data, fmt=["%d", "%.6f", "%.4f", "%.4f", "%.4f", "%.1f", "%.1f", "%.1f"], delimiter=" ")


def iter_event_rows(rec: Recording) -> Iterator[tuple[int, str, float, float]]:
    """``(speaker, type, start, end)`` of a recording's events (for tests and reports)."""
    hop = rec.hop
    for s, c, a, b in rec.events.tolist():
        yield s, EVENT_TYPES[c], round(a * hop, 9), round(b * hop, 9)

"""The ``iemocap`` reader: USC SAIL's IEMOCAP release as dyads (layout in ``docs/data.md``).

What comes from where:

- dialogs and sessions from ``Session<k>/dialog/transcriptions/<dialog>.txt``; speakers
  ``Ses0k_F`` and ``Ses0k_M`` (roles ``F``/``M``, in that order); session ``Session<k>``;
- turns from the transcription lines (lines that are not utterances are skipped and counted);
- laughs from ``++LAUGHTER++`` rows of ``sentences/ForcedAlignment/<dialog>/<utt>.wdseg`` at
  10 ms (utterance start + frame * 0.01; rows that touch are merged), source
  ``forced_alignment``, precision 0.01. A ``[LAUGHTER]``-tagged utterance without such rows
  (``XX`` utterances, missing alignment) gives a coarse laugh over the utterance span, source
  ``transcription``, precision = the utterance duration;
- audio from the stereo ``dialog/wav/<dialog>.wav``: which channel carries which actor is
  decided per dialog from the energy of each channel inside each actor's solo speech (only
  those spans are read), stored in ``dialog.metadata["channel_map"]`` /
  ``["channel_decision"]``, overridable by config;
- head rotation of the marker wearer (6th character of the dialog id) from
  ``dialog/MOCAP_head/<dialog>.txt`` (``Ses05M_script01_1b`` is stored as ``Ses05M_script01_1``);
- emotion labels from ``EmoEvaluation`` into ``dialog.metadata["emotions"]``;
- smiles, gaze and annotated nods from extra annotation files (``annotations.dir``).
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import soundfile as sf

from dyad.corpus.annotations import merge_annotations
from dyad.corpus.cache import cached_corpus
from dyad.corpus.audio import WavInfo, channel_from_file, wav_info
from dyad.corpus.config import AnnotationConfig, IemocapConfig, coerce_config
from dyad.corpus.errors import AudioError, CorpusError, ParseError
from dyad.corpus.headmotion import read_mocap_head
from dyad.corpus.layout import SESSION_RE, is_iemocap_root
from dyad.corpus.model import SAMPLE_RATE, Corpus, Dialog, Event, Speaker, Turn, clip_events, clip_turns
from dyad.corpus.registry import register_reader
from dyad.corpus.skiplog import CorpusWarning, SkipLog, log_read_summary, record_read_summary

__all__ = [
    "ChannelDecision",
    "DIALOG_RE",
    "UTTERANCE_RE",
    "detect_channel_map",
    "is_iemocap_root",
    "parse_transcription",
    "parse_wdseg",
    "read_iemocap",
]

DIALOG_RE = re.compile(r"Ses\d{2}[MF]_(?:impro|script)\d{2}[ab]?(?:_\d[ab]?)?")
#: ``<utt> [start-end]: text``; the id is checked against the dialog separately.
_LINE_RE = re.compile(r"^(?P<utt>Ses\S+)\s+\[(?P<times>[^\]]*)\]:?\s?(?P<text>.*)$")
# signs are accepted here so that a negative time is reported as such, not as "malformed"
_TIMES_RE = re.compile(r"^\s*(?P<start>-?[0-9]+(?:\.[0-9]*)?)\s*-\s*(?P<end>-?[0-9]+(?:\.[0-9]*)?)\s*$")
UTTERANCE_RE = re.compile(r"^(?P<dialog>.+)_(?P<who>[MF])(?P<num>[X\d]{2}\d)$")
_SESSION_RE = SESSION_RE
_EMO_RE = re.compile(r"^\[(?P<start>[\d.]+)\s*-\s*(?P<end>[\d.]+)\]\t(?P<utt>\S+)\t(?P<cat>\S+)\t\[(?P<vad>[^\]]*)\]")
_VARIANT_RE = re.compile(r"\(\d+\)$")


@dataclass(frozen=True, slots=True)
class Utterance:
    """One transcription line."""

    id: str
    who: str  # "F" or "M"
    out_of_turn: bool  # an XX utterance
    start: float
    end: float
    text: str
    line: int


def parse_transcription(path: Path, dialog_id: str, log: SkipLog) -> list[Utterance]:
    """The utterances of ``transcriptions/<dialog>.txt``.

    Lines that do not start with an utterance id (the release has some) are skipped and
    counted; a line that starts with one of this dialog's utterance ids but has no or
    malformed times, or an inverted or negative interval, is malformed (raises when strict).
    """
    out: list[Utterance] = []
    for i, raw in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        m = _LINE_RE.match(line)
        u = UTTERANCE_RE.match(m.group("utt")) if m else None
        if m is None or u is None or u.group("dialog") != dialog_id:
            own = UTTERANCE_RE.match(line.split(maxsplit=1)[0].rstrip(":"))
            if m is None and own is not None and own.group("dialog") == dialog_id:
                # this dialog's utterance id without its times: a damaged line, not a note
                log.bad(ParseError(path, i, "utterance times '[start-end]' after the utterance id", line))
                continue
            log.skip(path, i, f"not an utterance line of {dialog_id} (expected '<utterance id> [start-end]: text'): {line[:60]!r}")
            continue
        t = _TIMES_RE.match(m.group("times"))
        if t is None:
            log.bad(ParseError(path, i, "utterance times '[start-end]' in seconds", m.group("times")))
            continue
        start, end = float(t.group("start")), float(t.group("end"))
        if start < 0 or end < 0:
            log.bad(ParseError(path, i, "non-negative utterance times", f"[{m.group('times')}]"))
            continue
        if end < start:
            log.bad(ParseError(path, i, "end >= start (not an inverted interval)", f"[{start}-{end}]"))
            continue
        out.append(Utterance(m.group("utt"), u.group("who"), "X" in u.group("num"), start, end, m.group("text").strip(), i))
    return out


def parse_wdseg(
    path: Path, token: str, log: SkipLog, *, frame_s: float, offset: float, merge_gap_s: float
) -> list[tuple[float, float]] | None:
    """Laugh spans ``(start, end)`` on the dialog clock from a Sphinx ``.wdseg`` file.

    Args:
        path: the alignment file.
        token: the laugh token (``++LAUGHTER++``; pronunciation variants ``(2)`` accepted).
        log: skip policy for malformed rows.
        frame_s: alignment frame length (0.01 s).
        offset: the utterance start on the dialog clock.
        merge_gap_s: rows closer than this are one laugh.

    Returns:
        The spans (``[]`` if the file has no laugh), or ``None`` if unreadable.

    Notes:
        ``EFrm`` is inclusive (the next row starts at ``EFrm + 1``), so a row covers
        ``[offset + SFrm * frame_s, offset + (EFrm + 1) * frame_s)``.
    """
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        log.bad(CorpusError(f"{path}: cannot read alignment ({exc})"), file=path)
        return None
    tok = token.upper()
    if tok not in text.upper():
        return []  # fast path: most utterances have no laugh; their rows are never used
    frames: list[tuple[int, int]] = []
    for i, raw in enumerate(text.splitlines(), start=1):
        parts = raw.split()
        if not parts or parts[0] == "SFrm" or raw.strip().lower().startswith("total score"):
            continue
        if len(parts) != 4:
            log.bad(ParseError(path, i, "4 fields 'SFrm EFrm SegAScr Word'", raw.strip()))
            continue
        try:
            sf_, ef = int(parts[0]), int(parts[1])
            int(parts[2])
        except ValueError:
            log.bad(ParseError(path, i, "integer SFrm, EFrm and SegAScr", raw.strip()))
            continue
        if sf_ < 0 or ef < sf_:
            log.bad(ParseError(path, i, "0 <= SFrm <= EFrm", raw.strip()))
            continue
        if _VARIANT_RE.sub("", parts[3]).upper() == tok:
            frames.append((sf_, ef))
    spans: list[tuple[float, float]] = []
    gap_frames = merge_gap_s / frame_s
    for sf_, ef in sorted(frames):
        if spans and sf_ - (spans[-1][1] + 1) <= gap_frames + 1e-9:
            spans[-1] = (spans[-1][0], max(spans[-1][1], ef))
        else:
            spans.append((sf_, ef))
    # Rounded to the microsecond so that 6.2901 + 0.12 reads back as 6.4101, not 6.410100000000001.
    return [(round(offset + a * frame_s, 6), round(offset + (b + 1) * frame_s, 6)) for a, b in spans]


@dataclass(frozen=True, slots=True)
class ChannelDecision:
    """Which channel of the dialog wav carries which actor, and how that was decided.

    Args:
        order: ``"FM"`` (channel 0 = female actor) or ``"MF"``.
        method: ``"energy"``, ``"config"`` or ``"mono"``.
        margin_db: half the log-energy contrast between the two hypotheses (energy only):
            how many dB louder each actor is on their own channel, on average.
        ambiguous: margin below ``channel_ambiguous_db`` or no solo speech to probe.
        probed_s: seconds of solo speech read per role.
    """

    order: str
    method: str
    margin_db: float | None = None
    ambiguous: bool = False
    probed_s: tuple[float, float] = (0.0, 0.0)

    def channel_of(self, role: str) -> int:
        return self.order.index(role)

    def as_dict(self) -> dict[str, Any]:
        return {
            "order": self.order, "method": self.method,
            "margin_db": None if self.margin_db is None else round(self.margin_db, 2),
            "ambiguous": self.ambiguous, "probed_s": {"F": round(self.probed_s[0], 3), "M": round(self.probed_s[1], 3)},
            "evidence": self.evidence,
        }

    @property
    def evidence(self) -> str:
        """Whose solo speech the decision rests on: ``"both"``, ``"F"``, ``"M"`` or ``"none"``.

        One-sided evidence is flagged ambiguous: unlike the two-sided contrast it does not
        cancel a gain difference between the microphones.
        """
        if self.method != "energy":
            return "none"
        f, m = (p > 0 for p in self.probed_s)
        return "both" if f and m else "F" if f else "M" if m else "none"


def _subtract(spans: Sequence[tuple[float, float]], other: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """Parts of ``spans`` not covered by any of ``other`` (solo speech)."""
    out: list[tuple[float, float]] = []
    others = sorted(other)
    for s, e in spans:
        pieces = [(s, e)]
        for a, b in others:
            if b <= s or a >= e:
                continue
            nxt = []
            for ps, pe in pieces:
                if b <= ps or a >= pe:
                    nxt.append((ps, pe))
                    continue
                if a > ps:
                    nxt.append((ps, a))
                if b < pe:
                    nxt.append((b, pe))
            pieces = nxt
        out.extend(p for p in pieces if p[1] > p[0])
    return out


def detect_channel_map(
    info: WavInfo,
    f_turns: Sequence[tuple[float, float]],
    m_turns: Sequence[tuple[float, float]],
    *,
    probe_s: float,
    ambiguous_db: float,
) -> ChannelDecision:
    """Decide which channel carries the female actor from energy in each actor's solo speech.

    Both lapel microphones hear both actors; each actor is louder on their own. With
    ``E[c, r]`` the mean power of channel ``c`` over role ``r``'s solo speech, the contrast
    ``10 log10(E[0,F]/E[1,F]) - 10 log10(E[0,M]/E[1,M])`` is positive when channel 0 is F.
    Only the probed spans are read from disk.

    Examples:
        >>> detect_channel_map(wav_info("Ses01F_impro01.wav"), [(6.29, 8.24)], [(8.9, 12.0)],  # doctest: +SKIP
        ...                    probe_s=60, ambiguous_db=1.0).order
        'FM'
    """
    if info.channels < 2:
        return ChannelDecision("FM", "mono", None, True)
    solo = (_subtract(f_turns, m_turns), _subtract(m_turns, f_turns))
    power = np.zeros((2, 2))  # [role, channel]
    probed = [0.0, 0.0]
    eps = 1e-12
    with sf.SoundFile(str(info.path)) as f:
        for r, spans in enumerate(solo):
            acc, count = np.zeros(2), 0
            for s, e in spans:
                take = min(e - s, probe_s - probed[r])
                if take <= 0:
                    break
                a = int(s * info.rate)
                n = int(take * info.rate)
                if n <= 0 or a >= info.frames:
                    continue
                f.seek(a)
                block = f.read(min(n, info.frames - a), dtype="float32", always_2d=True)
                if block.size == 0:
                    continue
                acc += np.einsum("ij,ij->j", block[:, :2], block[:, :2], dtype=np.float64)
                count += block.shape[0]
                probed[r] += block.shape[0] / info.rate
            power[r] = acc / count if count else np.nan
    terms = []
    if np.all(np.isfinite(power[0])):
        terms.append(10 * math.log10((power[0, 0] + eps) / (power[0, 1] + eps)))
    if np.all(np.isfinite(power[1])):
        terms.append(-10 * math.log10((power[1, 0] + eps) / (power[1, 1] + eps)))
    if not terms:
        return ChannelDecision("FM", "energy", None, True, (probed[0], probed[1]))
    contrast = float(sum(terms))
    margin = contrast / len(terms)
    order = "FM" if contrast >= 0 else "MF"
    return ChannelDecision(order, "energy", abs(margin), abs(margin) < ambiguous_db or len(terms) < 2, (probed[0], probed[1]))


def _session_dirs(root: Path, wanted: Sequence[str]) -> list[Path]:
    if _SESSION_RE.match(root.name) and (root / "dialog").is_dir():
        found = [root]
    else:
        found = [p for p in root.iterdir() if p.is_dir() and _SESSION_RE.match(p.name)]
    found.sort(key=lambda p: int(_SESSION_RE.match(p.name).group(1)))  # type: ignore[union-attr]
    if wanted:
        wanted = [f"Session{w}" if str(w).isdigit() else str(w) for w in wanted]  # sessions=[1, 2] works too
        names = {p.name for p in found}
        missing = [w for w in wanted if w not in names]
        if missing:
            raise CorpusError(f"{root}: session(s) {missing} not found; found {sorted(names)}")
        found = [p for p in found if p.name in set(wanted)]
    return found


def _parse_emotions(path: Path, log: SkipLog) -> dict[str, str]:
    out: dict[str, str] = {}
    for i, raw in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if not raw.startswith("["):
            continue
        m = _EMO_RE.match(raw)
        if m is None:
            log.bad(ParseError(path, i, "'[start - end]<TAB>utterance<TAB>category<TAB>[v, a, d]'", raw.strip()))
            continue
        out[m.group("utt")] = m.group("cat")
    return out


def _resolve_order(dialog_id: str, cfg: IemocapConfig) -> str | None:
    order = cfg.channel_overrides.get(dialog_id, cfg.channel_map)
    if order == "auto":
        return None
    if order not in ("FM", "MF"):
        raise CorpusError(f"iemocap: channel map for {dialog_id} must be 'auto', 'FM' or 'MF', got {order!r}")
    return order


def _read_dialog(session_dir: Path, dialog_id: str, cfg: IemocapConfig, log: SkipLog) -> Dialog | None:
    ddir = session_dir / "dialog"
    trans = ddir / "transcriptions" / f"{dialog_id}.txt"
    utts = parse_transcription(trans, dialog_id, log)
    wav = ddir / "wav" / f"{dialog_id}.wav"
    try:
        info = wav_info(wav)
    except AudioError as exc:
        log.bad(exc, file=wav, dropped=dialog_id)
        return None
    duration = info.frames_16k / SAMPLE_RATE
    sess_no = dialog_id[3:5]
    ids = {"F": f"Ses{sess_no}_F", "M": f"Ses{sess_no}_M"}
    turns: dict[str, list[tuple[Turn, int]]] = {"F": [], "M": []}
    laughs: dict[str, list[tuple[Event, Path, int | None]]] = {"F": [], "M": []}
    align_dir = session_dir / "sentences" / "ForcedAlignment" / dialog_id
    # one directory listing instead of a stat per utterance (10k utterances in the release)
    aligned = {p.name for p in align_dir.iterdir()} if align_dir.is_dir() else set()
    n_fine = n_coarse = 0
    for u in utts:
        if cfg.include_xx_turns or not u.out_of_turn:
            turns[u.who].append((Turn(u.start, u.end, u.text, u.id), u.line))
        spans: list[tuple[float, float]] | None = None
        wd = align_dir / f"{u.id}.wdseg"
        # XX utterances have no alignment in the release; if a writer supplies one, use it.
        if wd.name in aligned:
            spans = parse_wdseg(wd, cfg.laugh_token, log, frame_s=cfg.alignment_frame_s,
                                offset=u.start, merge_gap_s=cfg.laugh_merge_gap_s)
        if spans:
            for s, e in spans:
                laughs[u.who].append((Event("laugh", s, e, cfg.fine_source, cfg.alignment_frame_s), wd, None))
                n_fine += 1
        elif cfg.laugh_tag.upper() in u.text.upper():
            laughs[u.who].append((Event("laugh", u.start, u.end, cfg.coarse_source, round(u.end - u.start, 6)), trans, u.line))
            n_coarse += 1

    order = _resolve_order(dialog_id, cfg)
    if order is not None:
        decision = ChannelDecision(order, "config")
    else:
        decision = detect_channel_map(
            info, [(t.start, t.end) for t, _ in turns["F"]], [(t.start, t.end) for t, _ in turns["M"]],
            probe_s=cfg.channel_probe_s, ambiguous_db=cfg.channel_ambiguous_db,
        )
        if decision.ambiguous:
            margin = "n/a" if decision.margin_db is None else f"{decision.margin_db:.1f} dB"
            log.warn(wav, None, f"channel map of {dialog_id} is ambiguous (margin {margin}, solo speech probed: "
                     f"F {decision.probed_s[0]:.1f} s, M {decision.probed_s[1]:.1f} s); using {decision.order}; "
                     f"if it is wrong, set corpus.channel_overrides.{dialog_id}=FM or =MF "
                     f"(dyad inspect: --override {dialog_id}=FM)")
    n = info.frames_16k
    speakers = []
    for role in ("F", "M"):
        ch = None if info.channels < 2 else decision.channel_of(role)
        spk = Speaker(ids[role], role, audio=channel_from_file(info, ch, n))
        for t, line in sorted(turns[role], key=lambda x: (x[0].start, x[0].end)):
            spk.turns.extend(clip_turns([t], duration, where=dialog_id, warn=log.warner(trans, line)))
        for ev, f, line in laughs[role]:
            spk.events.extend(clip_events([ev], duration, where=dialog_id, warn=log.warner(f, line)))
        speakers.append(spk)
    meta: dict[str, Any] = {
        "channel_map": {ids[r]: (None if info.channels < 2 else decision.channel_of(r)) for r in ("F", "M")},
        "channel_decision": decision.as_dict(),
        "audio": [str(wav), str(wav)],  # per speaker, as in the generic reader
        "original_rate": [info.rate, info.rate],
        "laughs": {"forced_alignment": n_fine, "transcription": n_coarse},
    }

    wearer = dialog_id[5]
    meta["mocap_wearer"] = ids[wearer]
    mocap_dir = ddir / "MOCAP_head"
    candidates = [mocap_dir / f"{dialog_id}.txt"]
    if dialog_id in cfg.mocap_aliases:
        candidates.append(mocap_dir / f"{cfg.mocap_aliases[dialog_id]}.txt")
    mocap = next((c for c in candidates if c.is_file()), None)
    if mocap is None:
        log.skip(candidates[0], None, f"no motion capture for the marker wearer {ids[wearer]} of {dialog_id}: head motion unavailable")
    else:
        head = read_mocap_head(mocap, log, angle_names=cfg.mocap_angle_names, angle_columns=cfg.mocap_angle_columns,
                               time_column=cfg.mocap_time_column, rate=cfg.mocap_rate_hz)
        speakers["FM".index(wearer)].head = head
        meta["mocap_source"] = str(mocap)

    if cfg.emotions:
        emo = ddir / "EmoEvaluation" / f"{dialog_id}.txt"
        if emo.is_file():
            meta["emotions"] = _parse_emotions(emo, log)
    return Dialog(dialog_id, session_dir.name, (speakers[0], speakers[1]), duration, meta)


@register_reader("iemocap")
def read_iemocap(
    root: str | Path,
    *,
    strict: bool = False,
    annotations: AnnotationConfig | Mapping[str, Any] | None = None,
    **options: Any,
) -> Corpus:
    """Read an IEMOCAP release (or one ``Session<k>`` folder of it).

    Args:
        root: the ``IEMOCAP_full_release`` folder.
        strict: raise on malformed lines instead of skipping and reporting them.
        annotations: extra annotation files (smiles, gaze, nods): :class:`AnnotationConfig`
            or a mapping of its fields. Speakers are named ``Ses01_F`` / role ``F`` / ``0``.
        **options: further :class:`~dyad.corpus.config.IemocapConfig` fields
            (``sessions``, ``dialogs``, ``channel_map``, ``channel_overrides``, ...).

    Returns:
        The :class:`Corpus` (dialogs in session then id order); ``corpus.skipped`` holds every
        skipped line and why, ``corpus.warnings`` every repair.

    Raises:
        CorpusError: ``root`` is not an IEMOCAP tree; in strict mode any malformed input.

    Examples:
        >>> corpus = read_iemocap("/data/IEMOCAP_full_release", sessions=["Session1"])  # doctest: +SKIP
        >>> corpus.dialog("Ses01F_impro01").metadata["channel_map"]                   # doctest: +SKIP
        {'Ses01_F': 0, 'Ses01_M': 1}
    """
    cfg: IemocapConfig = coerce_config(IemocapConfig, {"root": str(root), "strict": strict, "annotations": annotations, **options})
    if cfg.root in ("", "???"):
        raise CorpusError("iemocap reader: corpus root is not set (corpus.root = path of IEMOCAP_full_release)")
    base = Path(cfg.root)
    if not base.is_dir():
        raise CorpusError(f"{base}: IEMOCAP folder not found")
    if not is_iemocap_root(base):
        raise CorpusError(f"{base}: not an IEMOCAP release: expected Session1..Session5/dialog/transcriptions/ (see docs/data.md)")
    sessions = _session_dirs(base, cfg.sessions)
    if cfg.cache_dir is None:
        corpus = _read_sessions(base, sessions, cfg)
        log_read_summary(corpus, base)
        return corpus
    inputs: list[Path] = []
    for sdir in sessions:
        inputs += [sdir / "dialog" / sub for sub in ("transcriptions", "wav", "MOCAP_head", "EmoEvaluation")]
        inputs.append(sdir / "sentences" / "ForcedAlignment")
    # the other sessions' dialog ids decide "not selected" vs "unknown dialog"
    inputs += [sdir / "dialog" / "transcriptions" for sdir in _session_dirs(base, []) if sdir not in sessions]
    if cfg.annotations.dir:
        inputs.append(Path(cfg.annotations.dir))
    options = {k: v for k, v in asdict(cfg).items() if k != "cache_dir"}
    options["root"] = str(base.resolve())
    corpus = cached_corpus(cfg.cache_dir, "iemocap", options, inputs, lambda: _read_sessions(base, sessions, cfg))
    if corpus.provenance["cache"]["hit"] and corpus.warnings:
        warnings.warn(f"{base}: {len(corpus.warnings)} repairs recorded when this corpus was first read "
                      "(cached read); see corpus.warnings or `dyad inspect`", CorpusWarning, stacklevel=2)
    log_read_summary(corpus, base)
    return corpus


def _dialog_ids(session_dir: Path) -> list[str]:
    tdir = session_dir / "dialog" / "transcriptions"
    if not tdir.is_dir():
        return []
    return sorted(t.stem for t in tdir.iterdir() if t.is_file() and t.suffix == ".txt" and DIALOG_RE.fullmatch(t.stem))


def _read_sessions(base: Path, sessions: Sequence[Path], cfg: IemocapConfig) -> Corpus:
    log = SkipLog(cfg.strict)
    wanted = set(cfg.dialogs)
    # every dialog of the release (a listing per session): what "not selected" and
    # "unknown dialog" are decided against
    in_tree = {did: sdir.name for sdir in _session_dirs(base, []) for did in _dialog_ids(sdir)}
    for did in sorted(cfg.channel_overrides):
        if did not in in_tree:
            log.warn(base, None, f"corpus.channel_overrides names {did!r}, which is not a dialog of this corpus: "
                     "the override has no effect (check the id, e.g. Ses01M_script01_1)")
    dialogs: list[Dialog] = []
    unread: dict[str, str] = {}
    for sdir in sessions:
        tdir = sdir / "dialog" / "transcriptions"
        if not tdir.is_dir():
            log.skip(tdir, None, "session without dialog/transcriptions")
            continue
        for t in sorted(tdir.iterdir()):
            if not t.is_file() or t.name.startswith("."):
                continue
            if t.suffix != ".txt" or not DIALOG_RE.fullmatch(t.stem):
                log.skip(t, None, "not a dialog transcription (expected <dialog id>.txt, e.g. Ses01F_impro01.txt)")
                continue
            if wanted and t.stem not in wanted:
                continue
            d = _read_dialog(sdir, t.stem, cfg, log)
            if d is not None:
                dialogs.append(d)
            else:
                unread[t.stem] = "was not read (its skip is listed above)"
    read_ids = {d.id for d in dialogs}
    for did, session in in_tree.items():
        if did not in read_ids and did not in unread:
            unread[did] = "is not selected (corpus.sessions / corpus.dialogs)"
    if wanted:
        missing = sorted(wanted - read_ids)
        for m in missing:
            log.skip(base, None, f"requested dialog {m} not found or unreadable")
    if cfg.annotations.dir:
        merge_annotations(dialogs, [Path(cfg.annotations.dir)], cfg.annotations, log, unread=unread)
        for d in dialogs:
            for s in d.speakers:
                s.events.sort(key=lambda e: (e.start, e.end, e.type))
    provenance = {"reader": "iemocap", "root": str(base.resolve()), "sessions": sorted({d.session for d in dialogs})}
    return record_read_summary(Corpus("iemocap", dialogs, log.skipped, provenance, log.warnings), log)

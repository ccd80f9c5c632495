"""The ``generic`` reader: a folder of wavs plus speakers, turns and events tables.

Layout (CSV or TSV by extension, header row required; ``docs/data.md`` has a worked example)::

    ROOT/
      speakers.tsv   dialog session speaker role audio [channel]   (2 rows per dialog, in order)
      turns.tsv      dialog speaker start end [utterance] [text]
      events.tsv     dialog speaker type start end [source] [precision]
      head/<dialog>/<speaker>.tsv      optional: time pitch roll yaw
      annotations/<dialog>.eaf | .TextGrid   optional: tiers mapped by AnnotationConfig
      corpus.json    optional {"name", "provenance", "dialogs": {<dialog>: {metadata}}}

Only headers and tables are read: audio stays on disk until a stage asks for the samples, so
reading an hour-long corpus costs milliseconds per dialog.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

from dyad.corpus.annotations import add_event, merge_annotations, read_events_table, resolve_speaker
from dyad.corpus.cache import cached_corpus
from dyad.corpus.audio import WavInfo, channel_from_file, wav_info
from dyad.corpus.config import AnnotationConfig, GenericConfig, coerce_config
from dyad.corpus.errors import AudioError, CorpusError, ParseError
from dyad.corpus.headmotion import read_head_table
from dyad.corpus.model import SAMPLE_RATE, Corpus, Dialog, Speaker, Turn, clip_turns
from dyad.corpus.registry import register_reader
from dyad.corpus.skiplog import CorpusWarning, SkipLog, log_read_summary, record_read_summary
from dyad.corpus.tables import Row, find_table, read_table

__all__ = ["read_generic", "SPEAKER_COLUMNS", "TURN_COLUMNS"]

SPEAKER_COLUMNS = ("dialog", "session", "speaker", "role", "audio")
SPEAKER_OPTIONAL = ("channel",)
TURN_COLUMNS = ("dialog", "speaker", "start", "end")
TURN_OPTIONAL = ("utterance", "text")


@dataclass(slots=True)
class _SpeakerRow:
    row: Row
    speaker: str
    role: str
    session: str
    audio: Path
    channel: int | None


def _speaker_row(row: Row, root: Path) -> _SpeakerRow:
    ch_raw = row.get("channel")
    channel: int | None = None
    if ch_raw:
        try:
            channel = int(ch_raw)
        except ValueError:
            raise ParseError(row.file, row.line, "a 0-based integer in column 'channel' (empty for a mono file)", ch_raw) from None
        if channel < 0:
            raise ParseError(row.file, row.line, "a 0-based integer in column 'channel'", ch_raw)
    return _SpeakerRow(
        row, row.require("speaker"), row.require("role"), row.require("session"), root / row.require("audio"), channel
    )


def _load_json(path: Path, log: SkipLog) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        log.bad(ParseError(path, exc.lineno, "valid JSON", exc.msg))
        return {}
    if not isinstance(data, dict):
        log.bad(ParseError(path, 1, 'a JSON object {"name":..., "provenance":..., "dialogs":...}', type(data).__name__))
        return {}
    return data


def _audio_for(sr: _SpeakerRow, infos: dict[Path, WavInfo]) -> WavInfo:
    info = infos.get(sr.audio)
    if info is None:
        try:
            info = wav_info(sr.audio)
        except AudioError as exc:
            raise AudioError(f"{exc} (listed at {sr.row.file}:{sr.row.line})") from exc
        infos[sr.audio] = info
    if info.channels > 1 and sr.channel is None:
        raise ParseError(sr.row.file, sr.row.line, f"a 'channel' value: {sr.audio.name} has {info.channels} channels", "empty")
    if sr.channel is not None and sr.channel >= info.channels:
        raise ParseError(sr.row.file, sr.row.line, f"a channel < {info.channels} (channels of {sr.audio.name})", str(sr.channel))
    return info


def _build_dialog(dialog_id: str, rows: list[_SpeakerRow], cfg: GenericConfig, infos: dict[Path, WavInfo], log: SkipLog) -> Dialog:
    first = rows[0].row
    if len(rows) != 2:
        raise ParseError(first.file, first.line, f"exactly 2 speaker rows for dialog {dialog_id!r}", f"{len(rows)} rows")
    if rows[0].session != rows[1].session:
        raise ParseError(rows[1].row.file, rows[1].row.line, f"the same session for both speakers of {dialog_id!r}", f"{rows[0].session} vs {rows[1].session}")
    if rows[0].speaker == rows[1].speaker:
        raise ParseError(rows[1].row.file, rows[1].row.line, f"two different speaker ids in dialog {dialog_id!r}", rows[1].speaker)
    if rows[0].audio == rows[1].audio and rows[0].channel == rows[1].channel:
        raise ParseError(rows[1].row.file, rows[1].row.line,
                         f"a different audio file or channel for each speaker of {dialog_id!r}",
                         f"both use {rows[1].audio.name} channel {rows[1].channel}")
    audio = [_audio_for(r, infos) for r in rows]
    lengths = [a.frames_16k for a in audio]
    n = min(lengths)
    if abs(lengths[0] - lengths[1]) / SAMPLE_RATE > cfg.duration_mismatch_tol_s:
        log.warn(first.file, first.line, f"dialog {dialog_id}: speaker audio lengths differ "
                 f"({lengths[0] / SAMPLE_RATE:.3f} s vs {lengths[1] / SAMPLE_RATE:.3f} s); using the shorter")
    speakers = tuple(
        Speaker(r.speaker, r.role, audio=channel_from_file(a, r.channel, n)) for r, a in zip(rows, audio)
    )
    meta: dict[str, Any] = {
        "audio": [str(a.path) for a in audio],
        "original_rate": [a.rate for a in audio],
    }
    if any(r.channel is not None for r in rows):
        meta["channel_map"] = {r.speaker: r.channel for r in rows}
    return Dialog(dialog_id, rows[0].session, speakers, n / SAMPLE_RATE, meta)  # type: ignore[arg-type]


def _read_turns(path: Path, by_id: Mapping[str, Dialog], log: SkipLog, unread: Mapping[str, str]) -> None:
    for row in read_table(path, TURN_COLUMNS, TURN_OPTIONAL, log=log):
        try:
            d = by_id.get(row.require("dialog"))
            if d is None and row.get("dialog") in unread:
                log.skip(row.file, row.line, f"row of dialog {row.get('dialog')}, which {unread[row.get('dialog')]}")
                continue
            if d is None:
                raise ParseError(row.file, row.line, "a dialog listed in speakers table", row.get("dialog"))
            idx = resolve_speaker(row.require("speaker"), d.speakers)
            if idx is None:
                raise ParseError(row.file, row.line, f"a speaker of dialog {d.id} ({d.speakers[0].id}, {d.speakers[1].id})", row.get("speaker"))
            start, end = row.interval()
            turn = Turn(start, end, row.get("text"), row.get("utterance"))
        except CorpusError as exc:
            log.bad(exc, file=row.file, line=row.line)
            continue
        d.speakers[idx].turns.extend(clip_turns([turn], d.duration, where=d.id, warn=log.warner(row.file, row.line)))


@register_reader("generic")
def read_generic(
    root: str | Path,
    *,
    strict: bool = False,
    annotations: AnnotationConfig | Mapping[str, Any] | None = None,
    **options: Any,
) -> Corpus:
    """Read a corpus in the generic layout.

    Args:
        root: the corpus folder.
        strict: raise on the first malformed line instead of skipping and reporting it.
        annotations: ELAN/TextGrid tier map and extra annotation folder (:class:`AnnotationConfig`
            or a mapping of its fields).
        **options: further :class:`~dyad.corpus.config.GenericConfig` fields
            (``default_precision_s``, ``duration_mismatch_tol_s``, ``cache_dir``; ``reader``
            is accepted and ignored so a whole config can be splatted in).

    Returns:
        The :class:`Corpus`; ``corpus.skipped`` lists every skipped line/dialog and why,
        ``corpus.warnings`` every repair (clipped intervals, length mismatches).

    Raises:
        CorpusError: ``root`` is not a generic corpus; in strict mode, any malformed input
            (:class:`ParseError` with file, line and what was expected; :class:`AudioError`
            naming a missing, truncated or corrupt audio file).

    Examples:
        >>> corpus = read_generic("my_corpus")              # doctest: +SKIP
        >>> d = corpus.dialogs[0]; d.speakers[0].events[:1]  # doctest: +SKIP
        [Event(type='laugh', start=1.25, end=2.0, source='annotation', precision=0.0)]
    """
    cfg: GenericConfig = coerce_config(GenericConfig, {"root": str(root), "strict": strict, "annotations": annotations, **options})
    base = Path(cfg.root)
    if cfg.root in ("", "???"):
        raise CorpusError("generic reader: corpus root is not set (corpus.root)")
    if not base.is_dir():
        raise CorpusError(f"{base}: corpus folder not found")
    spk_table = find_table(base, "speakers")
    if spk_table is None:
        raise CorpusError(f"{base}: not a generic corpus: expected speakers.tsv or speakers.csv (see docs/data.md)")
    if cfg.cache_dir is None:
        corpus = _read(base, spk_table, cfg)
        log_read_summary(corpus, base)
        return corpus
    inputs = [base]  # everything under ROOT (audio files are stat-ed, not read)
    if cfg.annotations.dir:
        inputs.append(Path(cfg.annotations.dir))
    opts = {k: v for k, v in asdict(cfg).items() if k != "cache_dir"}
    opts["root"] = str(base.resolve())
    corpus = cached_corpus(cfg.cache_dir, "generic", opts, inputs, lambda: _read(base, spk_table, cfg))
    if corpus.provenance["cache"]["hit"] and corpus.warnings:
        warnings.warn(f"{base}: {len(corpus.warnings)} repairs recorded when this corpus was first read "
                      "(cached read); see corpus.warnings or `dyad inspect`", CorpusWarning, stacklevel=2)
    log_read_summary(corpus, base)
    return corpus


def _read(base: Path, spk_table: Path, cfg: GenericConfig) -> Corpus:
    log = SkipLog(cfg.strict)
    meta_file = base / "corpus.json"
    meta = _load_json(meta_file, log) if meta_file.is_file() else {}

    grouped: dict[str, list[_SpeakerRow]] = {}
    for row in read_table(spk_table, SPEAKER_COLUMNS, SPEAKER_OPTIONAL, log=log):
        try:
            grouped.setdefault(row.require("dialog"), []).append(_speaker_row(row, base))
        except CorpusError as exc:
            log.bad(exc, file=row.file, line=row.line)
    dialogs: list[Dialog] = []
    infos: dict[Path, WavInfo] = {}
    # dialogs of the speakers table that could not be built: their other rows are counted
    # skips that point at the reason, not further "unknown dialog" errors
    unread: dict[str, str] = {}
    for dialog_id, rows in grouped.items():
        try:
            dialogs.append(_build_dialog(dialog_id, rows, cfg, infos, log))
        except CorpusError as exc:
            log.bad(exc, file=rows[0].row.file, line=rows[0].row.line, dropped=dialog_id)
            unread[dialog_id] = "was not read (its skip is listed above)"
    by_id = {d.id: d for d in dialogs}

    turns = find_table(base, "turns")
    if turns is not None:
        _read_turns(turns, by_id, log, unread)
    events = find_table(base, "events")
    if events is not None:
        rows = read_events_table(
            events, lambda k: by_id[k].speakers if k in by_id else None, log,
            default_source="events_table", default_precision=cfg.default_precision_s, unread=unread,
        )
        for dialog_id, idx, ev, line in rows:
            add_event(by_id[dialog_id], idx, ev, events, line, log)

    for d in dialogs:
        for s in d.speakers:
            for ext in (".tsv", ".csv"):
                hp = base / "head" / d.id / f"{s.id}{ext}"
                if hp.is_file():
                    s.head = read_head_table(hp, log)
                    break

    folders = [base / "annotations"] if (base / "annotations").is_dir() else []
    if cfg.annotations.dir:
        folders.append(Path(cfg.annotations.dir))
    if folders:
        merge_annotations(dialogs, folders, cfg.annotations, log, unread=unread)

    extra = meta.get("dialogs", {}) if isinstance(meta.get("dialogs", {}), dict) else {}
    for d in dialogs:
        for s in d.speakers:
            s.turns.sort(key=lambda t: (t.start, t.end))
            s.events.sort(key=lambda e: (e.start, e.end, e.type))
        if isinstance(extra.get(d.id), dict):
            # corpus.json adds metadata; it cannot contradict what the reader derived itself
            d.metadata = {**extra[d.id], **d.metadata}
    provenance = dict(meta.get("provenance", {})) if isinstance(meta.get("provenance", {}), dict) else {}
    provenance.setdefault("reader", "generic")
    provenance.setdefault("root", str(base.resolve()))
    return record_read_summary(Corpus(str(meta.get("name", base.name)), dialogs, log.skipped, provenance, log.warnings), log)

"""Annotation import: events tables, ELAN ``.eaf`` and Praat ``.TextGrid`` tiers.

Researchers annotate smiles, nods and gaze in ELAN or Praat. Both formats are parsed with
maintained parsers: ``pympi-ling`` for ELAN, Praat itself (through ``praat-parselmouth``) for
TextGrid. A tier becomes events of one
speaker and one type through :class:`~dyad.corpus.config.AnnotationConfig`:

- ``tiers={"Smile (A)": "0:smile", "Gaze B": "Ses01_M:gaze_at_partner", "F": "F:*"}``;
  ``*`` takes each annotation's value as its type;
- ``auto_map`` maps tiers named ``<speaker><sep><type>`` (``F_smile``, ``Ses01_M gaze_at_partner``);
- any other tier is reported as a skip (never silently dropped).

Examples:
    >>> events = read_annotation_file(Path("annotations/d1.eaf"), dialog.speakers,  # doctest: +SKIP
    ...                               AnnotationConfig(tiers={"Smile A": "0:smile"}), SkipLog())
    >>> events[0]                                                                    # doctest: +SKIP
    (0, Event(type='smile', start=1.2, end=2.05, source='elan:Smile A', precision=0.001))
"""

from __future__ import annotations

import importlib
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from types import ModuleType
from typing import Callable, Mapping, Sequence

from dyad.corpus.config import AnnotationConfig
from dyad.corpus.errors import CorpusError, MissingDependencyError, ParseError
from dyad.corpus.model import Dialog, Event, Speaker, clip_events
from dyad.corpus.skiplog import SkipLog
from dyad.corpus.tables import Row, read_table

__all__ = [
    "add_event",
    "merge_annotations",
    "EVENT_COLUMNS",
    "EVENT_OPTIONAL",
    "annotation_files",
    "event_from_row",
    "read_annotation_file",
    "read_eaf",
    "read_events_table",
    "read_textgrid",
    "resolve_speaker",
    "tier_target",
]

EVENT_COLUMNS = ("dialog", "speaker", "type", "start", "end")
EVENT_OPTIONAL = ("source", "precision")
ANNOTATION_SUFFIXES = (".eaf", ".textgrid")

#: (speaker index, event, line) of an annotation; line is ``None`` where the format has none
#: (an ELAN reference annotation, a binary TextGrid).
Located = tuple[int, Event, int | None]

#: The ``pip install`` extra that brings the annotation parsers.
ANNOTATIONS_EXTRA = 'pip install "dyad[annotations]"'


def _require(module: str, package: str, path: Path, what: str) -> ModuleType:
    """Import an optional parser or raise :class:`MissingDependencyError` naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"{path}: reading {what} needs the {package} package, which is not installed: {ANNOTATIONS_EXTRA} "
            f"(or pip install {package})"
        ) from exc


def resolve_speaker(key: str, speakers: Sequence[Speaker]) -> int | None:
    """Index of the speaker named by an id, a role (if unique) or ``"0"``/``"1"``."""
    key = key.strip()
    for i, s in enumerate(speakers):
        if s.id == key:
            return i
    by_role = [i for i, s in enumerate(speakers) if s.role == key]
    if len(by_role) == 1:
        return by_role[0]
    if key in ("0", "1"):
        return int(key)
    return None


def tier_target(tier: str, speakers: Sequence[Speaker], cfg: AnnotationConfig) -> tuple[int, str] | None:
    """``(speaker index, type or "*")`` a tier maps to, or ``None`` if it is not mapped.

    Raises:
        CorpusError: an explicit ``tiers`` entry is malformed or names an unknown speaker.
    """
    if tier in cfg.tiers:
        spec = cfg.tiers[tier]
        who, sep, typ = spec.rpartition(":")
        if not sep or not who or not typ:
            raise CorpusError(f"annotations.tiers[{tier!r}] = {spec!r}: expected 'SPEAKER:TYPE'")
        idx = resolve_speaker(who, speakers)
        if idx is None:
            names = [s.id for s in speakers] + [s.role for s in speakers] + ["0", "1"]
            raise CorpusError(f"annotations.tiers[{tier!r}] = {spec!r}: unknown speaker {who!r}; expected one of {names}")
        return idx, typ.strip()
    if not cfg.auto_map:
        return None
    keys = sorted({s.id for s in speakers} | {s.role for s in speakers}, key=len, reverse=True)
    for key in keys:
        if len(tier) > len(key) + 1 and tier.startswith(key) and tier[len(key)] in cfg.separators:
            typ = tier[len(key) + 1 :].strip().lower().replace(" ", "_")
            idx = resolve_speaker(key, speakers)
            if idx is not None and typ in cfg.event_types:
                return idx, typ
    return None


def _label_type(value: str) -> str:
    return value.strip().lower().replace(" ", "_")


def _emit(
    out: list[Located],
    path: Path,
    tier: str,
    target: tuple[int, str],
    start: float,
    end: float,
    value: str,
    source: str,
    cfg: AnnotationConfig,
    log: SkipLog,
    line: int | None = None,
) -> None:
    idx, typ = target
    if typ == "*":
        typ = _label_type(value)
        if not typ:
            log.skip(path, line, f"tier {tier!r}: empty annotation at [{start:.3f}, {end:.3f}] in a '*' tier (no type)")
            return
        if typ not in cfg.event_types:
            log.skip(path, line, f"tier {tier!r}: annotation value {value!r} is not an event type in annotations.event_types")
            return
    if start < 0 or end < start:
        log.bad(ParseError(path, line, f"tier {tier!r}: annotations with 0 <= start <= end", f"[{start}, {end}]"))
        return
    out.append((idx, Event(typ, start, end, source, cfg.precision_s), line))


_ANNOTATION_ID = re.compile(r'ANNOTATION_ID\s*=\s*"([^"]*)"')


def _annotation_lines(path: Path) -> dict[str, int]:
    """``ANNOTATION_ID`` -> line of an ELAN file (pympi keeps no positions)."""
    out: dict[str, int] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for i, raw in enumerate(f, start=1):
            if "ANNOTATION_ID" in raw:
                for m in _ANNOTATION_ID.finditer(raw):
                    out.setdefault(m.group(1), i)
    return out


def _eaf_rows(eaf: object, tier: str, lines: Mapping[str, int], path: Path) -> list[tuple[float | None, float | None, str, int | None]]:
    """``(start_ms, end_ms, value, line)`` of a tier; reference annotations take their parent's times."""
    aligned, refs = eaf.tiers[tier][0], eaf.tiers[tier][1]  # type: ignore[attr-defined]
    slots = eaf.timeslots  # type: ignore[attr-defined]
    rows: list[tuple[float | None, float | None, str, int | None]] = []
    for aid, (ts1, ts2, value, _) in aligned.items():
        rows.append((slots.get(ts1), slots.get(ts2), value or "", lines.get(aid)))
    for aid, (ref, value, _, _) in refs.items():
        parent = eaf.get_parent_aligned_annotation(ref)  # type: ignore[attr-defined]
        rows.append((slots.get(parent[0]), slots.get(parent[1]), value or "", lines.get(aid)))
    return rows


def read_eaf(path: Path, speakers: Sequence[Speaker], cfg: AnnotationConfig, log: SkipLog) -> list[Located]:
    """Events from the mapped tiers of an ELAN file (times in ms in the file).

    Each event carries the line of its ``ANNOTATION_ID`` in the file.

    Raises:
        MissingDependencyError: ``pympi-ling`` is not installed (``pip install "dyad[annotations]"``).
    """
    elan = _require("pympi.Elan", "pympi-ling", path, "ELAN .eaf files")
    try:
        eaf = elan.Eaf(str(path))
    except Exception as exc:  # pympi wraps XML errors in a plain Exception without the position
        try:
            ET.parse(str(path))
        except ET.ParseError as xml_exc:
            line = xml_exc.position[0] if getattr(xml_exc, "position", None) else None
            log.bad(ParseError(path, line, "well-formed ELAN (.eaf) XML", str(xml_exc)))
            return []
        log.bad(ParseError(path, None, "an ELAN (.eaf) annotation document", f"{type(exc).__name__}: {exc}"))
        return []
    lines = _annotation_lines(path)
    out: list[Located] = []
    for tier in eaf.get_tier_names():
        target = tier_target(tier, speakers, cfg)
        if target is None:
            log.skip(path, None, f"tier {tier!r} is not mapped to (speaker, event type); see annotations.tiers")
            continue
        try:
            rows = _eaf_rows(eaf, tier, lines, path)
        except Exception as exc:
            log.bad(ParseError(path, None, f"readable annotations in tier {tier!r}", f"{type(exc).__name__}: {exc}"))
            continue
        for start_ms, end_ms, value, line in sorted(rows, key=lambda r: (r[0] is None, r[0] or 0, r[1] or 0)):
            if start_ms is None or end_ms is None:
                log.bad(ParseError(path, line, f"tier {tier!r}: a time-aligned annotation (both time slots with a TIME_VALUE)",
                                   value))
                continue
            if cfg.skip_empty_values and not value.strip():
                continue
            _emit(out, path, tier, target, start_ms / 1000.0, end_ms / 1000.0, value, f"elan:{tier}", cfg, log, line)
    return out


_PRAAT_LINE = re.compile(r"\(line (\d+)\)")


def _textgrid_tiers(path: Path) -> list[tuple[str, bool, list[tuple[float, float, str]]]]:
    """``(name, is_interval_tier, [(start, end, label)])`` per tier, read by Praat itself.

    Praat is the reference TextGrid implementation (text, short and binary formats, any
    encoding Praat writes); pympi's TextGrid parser was measured to read a malformed number
    as 0.0 without complaint, so it is not used here.

    Raises:
        MissingDependencyError: ``praat-parselmouth`` is not installed.
    """
    parselmouth = _require("parselmouth", "praat-parselmouth", path, "Praat TextGrid files")
    call = _require("parselmouth.praat", "praat-parselmouth", path, "Praat TextGrid files").call

    tg = parselmouth.read(str(path))
    if not isinstance(tg, parselmouth.TextGrid):
        raise CorpusError(f"{path}: Praat reads it as a {type(tg).__name__}, not a TextGrid")
    tiers = []
    for k in range(1, int(call(tg, "Get number of tiers")) + 1):
        name = call(tg, "Get tier name", k)
        if call(tg, "Is interval tier", k):
            items = [
                (call(tg, "Get start time of interval", k, i), call(tg, "Get end time of interval", k, i),
                 call(tg, "Get label of interval", k, i))
                for i in range(1, int(call(tg, "Get number of intervals", k)) + 1)
            ]
            tiers.append((name, True, items))
        else:
            items = []
            for i in range(1, int(call(tg, "Get number of points", k)) + 1):
                t = call(tg, "Get time of point", k, i)
                items.append((t, t, call(tg, "Get label of point", k, i)))
            tiers.append((name, False, items))
    return tiers


def read_textgrid(path: Path, speakers: Sequence[Speaker], cfg: AnnotationConfig, log: SkipLog) -> list[Located]:
    """Events from the mapped tiers of a Praat TextGrid (parsed by Praat via parselmouth).

    A text-format file is first validated line by line (:func:`dyad.corpus.textgrid.scan_textgrid`:
    numbers where numbers belong, tiers inside the grid, item counts equal to the declared
    sizes), because Praat silently misreads some malformed files; each event then carries the
    line of its interval or point. Empty intervals are the gaps Praat stores between labels
    and are never events; a point tier gives point events (``start == end``). A malformed
    file is a :class:`ParseError` naming the line.

    Raises:
        MissingDependencyError: ``praat-parselmouth`` is not installed.
    """
    from dyad.corpus.textgrid import scan_textgrid

    _require("parselmouth", "praat-parselmouth", path, "Praat TextGrid files")
    try:
        scanned = scan_textgrid(path)
    except ParseError as exc:
        log.bad(exc)
        return []
    try:
        tiers = _textgrid_tiers(path)
    except MissingDependencyError:
        raise
    except CorpusError as exc:
        log.bad(exc, file=path)
        return []
    except Exception as exc:  # parselmouth.PraatError: "... (line 22). ..."
        msg = str(exc)
        m = _PRAAT_LINE.search(msg)
        first = msg.strip().splitlines()[0] if msg.strip() else type(exc).__name__
        log.bad(ParseError(path, int(m.group(1)) if m else None, "a Praat TextGrid (text or binary)", first))
        return []
    out: list[Located] = []
    for k, (name, is_interval, items) in enumerate(tiers):
        target = tier_target(name, speakers, cfg)
        if target is None:
            log.skip(path, None, f"tier {name!r} is not mapped to (speaker, event type); see annotations.tiers")
            continue
        lines: list[int | None] = [None] * len(items)
        if scanned is not None and k < len(scanned.tiers) and len(scanned.tiers[k].items) == len(items):
            lines = [it[3] for it in scanned.tiers[k].items]
        for (start, end, label), line in zip(items, lines):
            if is_interval and not (label or "").strip():
                continue
            _emit(out, path, name, target, float(start), float(end), label or "", f"textgrid:{name}", cfg, log, line)
    return out


def read_annotation_file(path: Path, speakers: Sequence[Speaker], cfg: AnnotationConfig, log: SkipLog) -> list[Located]:
    """Dispatch on the suffix: ``.eaf`` to :func:`read_eaf`, ``.TextGrid`` to :func:`read_textgrid`."""
    suffix = path.suffix.lower()
    if suffix == ".eaf":
        return read_eaf(path, speakers, cfg, log)
    if suffix == ".textgrid":
        return read_textgrid(path, speakers, cfg, log)
    raise CorpusError(f"{path}: not an annotation file (expected .eaf or .TextGrid)")


def annotation_files(folders: Sequence[Path], dialog_id: str | None = None) -> list[Path]:
    """The ``<dialog>.eaf`` / ``<dialog>.TextGrid`` files in ``folders`` (of one dialog, or all)."""
    out: list[Path] = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix.lower() in ANNOTATION_SUFFIXES and (dialog_id is None or p.stem == dialog_id):
                out.append(p)
    return out


def event_from_row(row: Row, *, default_source: str, default_precision: float) -> Event:
    """An :class:`Event` from an events-table row (raises :class:`ParseError`)."""
    start, end = row.interval()
    precision = row.number("precision", default_precision)
    if precision < 0:
        raise ParseError(row.file, row.line, "a non-negative 'precision' (seconds)", str(precision))
    typ = row.require("type").strip().lower()
    return Event(typ, start, end, row.get("source", default_source), precision)


def read_events_table(
    path: Path,
    lookup: Callable[[str], Sequence[Speaker] | None],
    log: SkipLog,
    *,
    default_source: str,
    default_precision: float,
    unread: Mapping[str, str] | None = None,
) -> list[tuple[str, int, Event, int]]:
    """Rows of an events table as ``(dialog id, speaker index, event, line)``.

    Args:
        path: the table (columns dialog, speaker, type, start, end, [source], [precision]).
        lookup: dialog id -> its speakers, or ``None`` for a dialog the corpus does not have.
        log: skip policy.
        default_source: ``source`` of rows that have none.
        default_precision: ``precision`` of rows that have none.
        unread: dialogs that exist but were not read, id -> why (``"is not selected ..."``):
            their rows are counted skips, never malformed (even when strict).
    """
    unread = unread or {}
    out: list[tuple[str, int, Event, int]] = []
    for row in read_table(path, EVENT_COLUMNS, EVENT_OPTIONAL, log=log):
        try:
            dialog = row.require("dialog")
            speakers = lookup(dialog)
            if speakers is None and dialog in unread:
                log.skip(row.file, row.line, f"row of dialog {dialog}, which {unread[dialog]}")
                continue
            if speakers is None:
                raise ParseError(row.file, row.line, "a dialog listed in the corpus", dialog)
            idx = resolve_speaker(row.require("speaker"), speakers)
            if idx is None:
                names = ", ".join(s.id for s in speakers)
                raise ParseError(row.file, row.line, f"a speaker of dialog {dialog} ({names}, a role or 0/1)", row.get("speaker"))
            ev = event_from_row(row, default_source=default_source, default_precision=default_precision)
        except CorpusError as exc:
            log.bad(exc, file=row.file, line=row.line)
            continue
        out.append((dialog, idx, ev, row.line))
    return out


def add_event(dialog: Dialog, idx: int, ev: Event, file: Path | str, line: int | None, log: SkipLog) -> None:
    """Append ``ev`` to speaker ``idx``, clipped to the dialog (a clip is warned and recorded)."""
    kept = clip_events([ev], dialog.duration, where=dialog.id, warn=log.warner(file, line))
    dialog.speakers[idx].events.extend(kept)


def merge_annotations(
    dialogs: Sequence[Dialog],
    folders: Sequence[Path],
    cfg: AnnotationConfig,
    log: SkipLog,
    *,
    unread: Mapping[str, str] | None = None,
) -> int:
    """Merge annotation files into ``dialogs``; return the number of events added.

    Args:
        dialogs: the dialogs read so far (events are appended to their speakers).
        folders: annotation folders, each holding ``<dialog>.eaf`` / ``<dialog>.TextGrid``
            files and, optionally, events tables (``*.tsv`` / ``*.csv``).
        cfg: tier mapping.
        log: skip policy.
        unread: dialogs of the corpus that exist but were not read, id -> why (not selected
            by ``sessions``/``dialogs``, or skipped): their rows and files are counted skips,
            not errors. Rows and files naming any other dialog are malformed.

    Raises:
        MissingDependencyError: a file needs a parser that is not installed (always raised).
    """
    unread = unread or {}
    by_id = {d.id: d for d in dialogs}
    n = 0
    for folder in folders:
        if not folder.is_dir():
            # a configuration mistake, not a malformed line: never silently read no annotations
            raise CorpusError(f"{folder}: annotation folder not found (corpus.annotations.dir)")
        for table in sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in (".tsv", ".csv")):
            rows = read_events_table(
                table,
                lambda d: by_id[d].speakers if d in by_id else None,
                log,
                default_source=f"annotation:{table.name}",
                default_precision=cfg.precision_s,
                unread=unread,
            )
            for dialog_id, idx, ev, line in rows:
                add_event(by_id[dialog_id], idx, ev, table, line, log)
                n += 1
    for f in annotation_files(list(folders)):
        d = by_id.get(f.stem)
        if d is None:
            if f.stem in unread:
                log.skip(f, None, f"annotations of dialog {f.stem}, which {unread[f.stem]}")
            else:
                log.bad(CorpusError(f"{f}: expected an annotation file named after a dialog of the corpus "
                                    f"(<dialog>.eaf / <dialog>.TextGrid); {f.stem!r} is none"), file=f)
            continue
        try:
            located = read_annotation_file(f, d.speakers, cfg, log)
        except MissingDependencyError:
            raise
        except CorpusError as exc:
            log.bad(exc, file=f)
            continue
        for idx, ev, line in located:
            add_event(d, idx, ev, f, line, log)
            n += 1
    return n

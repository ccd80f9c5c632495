"""``dyad inspect PATH``: what a corpus folder holds, and everything skipped while reading it.

Per session and in total: dialogs, hours of audio and of speech per speaker, turns, and for each
event type its count, rate (events per minute of dialog) and duration mean/std/max with the
sources it came from; optionally one row per dialog; then the channel maps (and how each was decided) and every skip and
repair with its file, line and reason. ``--json`` prints the same as one JSON object.

Examples:
    $ dyad inspect /data/IEMOCAP_full_release
    $ dyad inspect my_corpus --json > summary.json
    $ dyad inspect my_corpus --reader generic --strict
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import warnings
from collections import Counter
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from dyad.corpus.errors import CorpusError
from dyad.corpus.model import Corpus, Dialog, Skip
from dyad.corpus.layout import detect_reader, is_iemocap_root
from dyad.corpus.registry import BUILTIN_READERS, read_corpus
from dyad.corpus.skiplog import CorpusWarning, skips_by_kind

__all__ = ["detect_reader", "summarize_corpus", "format_summary", "main"]


def _stats(durations: list[float]) -> dict[str, float]:
    a = np.asarray(durations, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std()), "max": float(a.max())}


def _block(dialogs: Sequence[Dialog]) -> dict[str, Any]:
    minutes = sum(d.duration for d in dialogs) / 60.0
    speakers: dict[str, dict[str, Any]] = {}
    durations: dict[str, list[float]] = {}
    sources: dict[str, Counter] = {}
    by_speaker: dict[str, Counter] = {}
    n_turns = 0
    for d in dialogs:
        for s in d.speakers:
            row = speakers.setdefault(s.id, {"role": s.role, "dialogs": 0, "audio_hours": 0.0, "speech_hours": 0.0, "turns": 0, "head_motion_dialogs": 0})
            row["dialogs"] += 1
            row["audio_hours"] += d.duration / 3600.0
            row["speech_hours"] += sum(t.duration for t in s.turns) / 3600.0
            row["turns"] += len(s.turns)
            row["head_motion_dialogs"] += int(s.head is not None)
            n_turns += len(s.turns)
            for e in s.events:
                durations.setdefault(e.type, []).append(e.duration)
                sources.setdefault(e.type, Counter())[e.source] += 1
                by_speaker.setdefault(s.id, Counter())[e.type] += 1
    events = {
        t: {
            "count": len(durations[t]),
            "rate_per_min": len(durations[t]) / minutes if minutes > 0 else 0.0,
            "duration_s": _stats(durations[t]),
            "sources": dict(sorted(sources[t].items())),
        }
        for t in sorted(durations)
    }
    return {
        "dialogs": len(dialogs),
        "hours": minutes / 60.0,
        "turns": n_turns,
        "speakers": dict(sorted(speakers.items())),
        "events": events,
        "events_by_speaker": {k: dict(sorted(v.items())) for k, v in sorted(by_speaker.items())},
    }


def _skips(items: Sequence[Skip]) -> dict[str, Any]:
    return {
        "count": len(items),
        "by_kind": skips_by_kind(items),
        "items": [{"file": s.file, "line": s.line, "reason": s.reason} for s in items],
    }


def summarize_corpus(corpus: Corpus, *, path: str | Path | None = None, reader: str | None = None) -> dict[str, Any]:
    """The ``dyad inspect`` summary of a corpus as a JSON-ready dict.

    Examples:
        >>> summary = summarize_corpus(read_corpus("generic", root="my_corpus"))  # doctest: +SKIP
        >>> summary["total"]["events"]["laugh"]["count"]                          # doctest: +SKIP
        12
    """
    sessions = {s: _block([d for d in corpus.dialogs if d.session == s]) for s in corpus.sessions}
    channel_maps = {
        d.id: {k: d.metadata[k] for k in ("channel_map", "channel_decision") if k in d.metadata}
        for d in corpus.dialogs
        if "channel_map" in d.metadata
    }
    per_dialog = {
        d.id: {
            "session": d.session,
            "duration_s": d.duration,
            "speakers": [s.id for s in d.speakers],
            "turns": [len(s.turns) for s in d.speakers],
            "events": [dict(sorted(Counter(e.type for e in s.events).items())) for s in d.speakers],
            "head_motion": [s.head is not None for s in d.speakers],
        }
        for d in corpus.dialogs
    }
    return {
        "path": None if path is None else str(path),
        "reader": reader,
        "corpus": corpus.name,
        "provenance": corpus.provenance,
        "sessions": sessions,
        "total": _block(corpus.dialogs),
        "dialogs": per_dialog,
        "channel_maps": channel_maps,
        "skipped": _skips(corpus.skipped),
        "warnings": _skips(corpus.warnings),
    }


def _table(rows: list[list[str]], indent: str = "  ", align: str | None = None) -> list[str]:
    """Aligned columns; ``align`` has one ``l``/``r`` per column (default: names and the last
    free-text column left, numbers right)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    if align is None:
        last = len(widths) - 1
        numeric_last = all(r[last].replace(".", "").isdigit() for r in rows[1:])
        align = "l" + "r" * (last - 1) + ("r" if numeric_last else "l")
    out = []
    for r in rows:
        cells = [c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(r, widths, align)]
        out.append(indent + "  ".join(cells).rstrip())
    return out


def _format_block(name: str, b: dict[str, Any]) -> list[str]:
    n = b["dialogs"]
    lines = [f"{name}: {n} dialog{'s' if n != 1 else ''}, {b['hours']:.3f} h, {b['turns']} turns"]
    rows = [["speaker", "role", "dialogs", "audio h", "speech h", "turns", "head"]]
    for sid, s in b["speakers"].items():
        rows.append([sid, s["role"], str(s["dialogs"]), f"{s['audio_hours']:.3f}", f"{s['speech_hours']:.3f}",
                     str(s["turns"]), str(s["head_motion_dialogs"])])
    lines += _table(rows)
    if b["events"]:
        rows = [["event", "count", "per min", "mean s", "std s", "max s", "sources"]]
        for t, e in b["events"].items():
            d = e["duration_s"]
            src = ", ".join(f"{k}={v}" for k, v in e["sources"].items())
            rows.append([t, str(e["count"]), f"{e['rate_per_min']:.2f}", f"{d['mean']:.3f}", f"{d['std']:.3f}", f"{d['max']:.3f}", src])
        lines += _table(rows)
    else:
        lines.append("  no events")
    return lines


def _format_skips(title: str, s: dict[str, Any], limit: int) -> list[str]:
    lines = [f"{title}: {s['count']}"]
    for kind, n in s["by_kind"].items():
        lines.append(f"  {n:5d} x {kind}")
    if s["items"]:
        shown = s["items"] if limit < 0 else s["items"][:limit]
        for it in shown:
            where = it["file"] if it["line"] is None else f"{it['file']}:{it['line']}"
            lines.append(f"    {where}: {it['reason']}")
        if len(shown) < len(s["items"]):
            lines.append(f"    ... and {len(s['items']) - len(shown)} more (--all or --json lists them)")
    return lines


def _format_dialogs(dialogs: dict[str, Any]) -> list[str]:
    rows = [["dialog", "session", "minutes", "turns", "events (speaker 0 | speaker 1)", "head"]]
    for did, d in dialogs.items():
        ev = " | ".join(", ".join(f"{k}={v}" for k, v in e.items()) or "-" for e in d["events"])
        head = "/".join("yes" if h else "no" for h in d["head_motion"])
        rows.append([did, d["session"], f"{d['duration_s'] / 60:.2f}", "+".join(map(str, d["turns"])), ev, head])
    return ["dialogs:"] + _table(rows, align="llrrll") + [""]


def format_summary(summary: dict[str, Any], *, limit: int = 20, dialogs: bool = False) -> str:
    """The human-readable report of :func:`summarize_corpus`.

    Args:
        summary: from :func:`summarize_corpus`.
        limit: skip/warning lines to list (-1 = all).
        dialogs: add one row per dialog.
    """
    lines = [f"corpus {summary['corpus']!r} (reader {summary['reader']}) at {summary['path']}", ""]
    for name, b in summary["sessions"].items():
        lines += _format_block(name, b) + [""]
    lines += _format_block("total", summary["total"]) + [""]
    if dialogs:
        lines += _format_dialogs(summary["dialogs"])
    if summary["channel_maps"]:
        lines.append("channel maps:")
        for did, cm in summary["channel_maps"].items():
            m = ", ".join(f"{k}->ch{v}" for k, v in cm["channel_map"].items())
            dec = cm.get("channel_decision")
            how = ""
            if dec:
                how = f"  ({dec['method']}"
                if dec.get("margin_db") is not None:
                    how += f", margin {dec['margin_db']:.1f} dB"
                how += ", AMBIGUOUS)" if dec.get("ambiguous") else ")"
            lines.append(f"  {did}: {m}{how}")
        lines.append("")
    lines += _format_skips("skipped", summary["skipped"], limit) + [""]
    lines += _format_skips("warnings (repaired input)", summary["warnings"], limit)
    return "\n".join(lines)


@contextmanager
def _quiet_read_summary() -> Iterator[None]:
    """Silence the readers' one-line skip summary (the report itself lists every skip)."""
    logger = logging.getLogger("dyad.corpus")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _parse_override(text: str) -> tuple[str, str]:
    dialog, sep, order = text.partition("=")
    order = order.strip().upper()
    if not sep or not dialog.strip() or order not in ("FM", "MF"):
        raise argparse.ArgumentTypeError(f"expected DIALOG=FM or DIALOG=MF, got {text!r}")
    return dialog.strip(), order


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dyad inspect``; returns the exit code (0 ok, 1 bad corpus, 2 usage)."""
    parser = argparse.ArgumentParser(prog="dyad inspect", description="Summarise a corpus folder: dialogs, hours, turns, events, channel maps, skips.")
    parser.add_argument("path", help="corpus folder (IEMOCAP release, generic or simulated layout)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--reader", default=None, help=f"reader to use instead of auto-detection ({', '.join(BUILTIN_READERS)} or a plugin's)")
    parser.add_argument("--strict", action="store_true", help="fail on the first malformed line instead of skipping it")
    parser.add_argument("--annotations", metavar="DIR", default=None,
                        help="extra annotation folder merged in (<dialog>.eaf, <dialog>.TextGrid, events tables): "
                             "e.g. your IEMOCAP smiles and gaze (= corpus.annotations.dir)")
    parser.add_argument("--override", metavar="DIALOG=FM|MF", action="append", type=_parse_override, default=[],
                        help="IEMOCAP channel map of one dialog (FM: channel 0 = female actor); repeatable "
                             "(= corpus.channel_overrides)")
    parser.add_argument("--all", action="store_true", help="list every skip and warning (text output)")
    parser.add_argument("--dialogs", action="store_true", help="add one row per dialog (text output; always in --json)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        reader = args.reader or detect_reader(args.path)
        options: dict[str, Any] = {"strict": args.strict}
        if args.annotations is not None:
            options["annotations"] = {"dir": args.annotations}
        if args.override:
            if reader != "iemocap" and not (reader == "simulated" and is_iemocap_root(args.path)):
                raise CorpusError(f"--override sets IEMOCAP channel maps; a {reader} corpus takes its channels from its speakers table")
            options["channel_overrides"] = dict(args.override)
        with warnings.catch_warnings(), _quiet_read_summary():
            # Repairs and skips are the report; do not also spray them on stderr.
            warnings.simplefilter("ignore", CorpusWarning)
            if reader == "simulated":  # it forwards options to the layout's own reader
                corpus = read_corpus(reader, root=args.path, reader_options=options)
            else:
                corpus = read_corpus(reader, root=args.path, **options)
    except (CorpusError, ValueError, TypeError) as exc:
        print(f"dyad inspect: error: {exc}", file=sys.stderr)
        return 1
    summary = summarize_corpus(corpus, path=args.path, reader=reader)
    text = json.dumps(summary, indent=2, default=str) if args.json else format_summary(summary, limit=-1 if args.all else 20, dialogs=args.dialogs)
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:  # `dyad inspect PATH | head`: the reader left, not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0

"""Write any corpus in the generic layout (the inverse of :func:`~dyad.corpus.generic.read_generic`).

Uses: converting a corpus (IEMOCAP plus your annotations, a simulated corpus) to the one layout
every tool reads; sharing annotations with the audio; writing test corpora. The folder is built
next to its destination and renamed into place at the end, so an interrupted write leaves no
half-written corpus.

Examples:
    >>> corpus = read_corpus("iemocap", root="/data/IEMOCAP_full_release", annotations={"dir": "ann"})  # doctest: +SKIP
    >>> write_generic(corpus, "iemocap_generic")                                                      # doctest: +SKIP
    >>> read_corpus("generic", root="iemocap_generic")  # the same dialogs, turns, events, head motion  # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from dyad.atomic import atomic_dir
from dyad.corpus.audio import write_wav
from dyad.corpus.errors import CorpusError
from dyad.corpus.model import SAMPLE_RATE, Corpus, Dialog

__all__ = ["write_generic"]


def _num(x: float) -> str:
    # repr round-trips a float exactly; NaN stays readable as "nan"
    return "nan" if math.isnan(x) else repr(float(x))


def _cell(text: str, sep: str) -> str:
    # one row per line: tabs, newlines and (for CSV) commas/quotes must not split a cell
    clean = " ".join(str(text).split())
    if sep == "," and ("," in clean or '"' in clean):
        clean = '"' + clean.replace('"', '""') + '"'
    return clean


def _jsonable(meta: dict[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(meta, default=str))


def write_generic(
    corpus: Corpus | Iterable[Dialog],
    root: str | Path,
    *,
    fmt: str = "tsv",
    stereo: bool = False,
    name: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write dialogs (with their audio) as a generic-layout corpus folder.

    Args:
        corpus: a :class:`Corpus` or dialogs; every speaker needs audio.
        root: destination folder (must not exist unless ``overwrite``).
        fmt: ``"tsv"`` or ``"csv"`` tables.
        stereo: one stereo wav per dialog (channel = speaker index) instead of a mono wav per
            speaker.
        name: corpus name for ``corpus.json`` (default: the corpus's name or the folder name).
        overwrite: replace an existing ``root``.

    Returns:
        ``root``.

    Raises:
        FileExistsError: ``root`` exists and ``overwrite`` is false.
        CorpusError: a speaker without audio.

    Examples:
        >>> write_generic(corpus, "out/my_corpus", stereo=True)  # doctest: +SKIP
    """
    if fmt not in ("tsv", "csv"):
        raise ValueError(f"fmt must be 'tsv' or 'csv', got {fmt!r}")
    dest = Path(root)
    if dest.exists() and not overwrite:
        raise FileExistsError(f"{dest} exists (pass overwrite=True to replace it)")
    dialogs = list(corpus)
    if dest.exists():
        inside = [s.audio.source for d in dialogs for s in d.speakers
                  if s.audio is not None and s.audio.source is not None
                  and Path(s.audio.source).resolve().is_relative_to(dest.resolve())]
        if inside:
            raise ValueError(f"{dest}: cannot overwrite the folder the corpus's audio is read from ({inside[0]})")
    corpus_name = name or (corpus.name if isinstance(corpus, Corpus) else dest.name)
    provenance = dict(corpus.provenance) if isinstance(corpus, Corpus) else {}
    sep = "\t" if fmt == "tsv" else ","
    dest.parent.mkdir(parents=True, exist_ok=True)
    with atomic_dir(dest) as tmp:
        spk = [["dialog", "session", "speaker", "role", "audio"] + (["channel"] if stereo else [])]
        turns = [["dialog", "speaker", "start", "end", "utterance", "text"]]
        events = [["dialog", "speaker", "type", "start", "end", "source", "precision"]]
        meta: dict[str, Any] = {}
        for d in dialogs:
            n = int(round(d.duration * SAMPLE_RATE))
            chans = []
            for s in d.speakers:
                if s.audio is None:
                    raise CorpusError(f"dialog {d.id}: speaker {s.id} has no audio; the generic layout needs it")
                was_loaded = s.audio.loaded
                x = s.audio.samples[:n]
                chans.append(np.pad(x, (0, n - len(x))))
                if not was_loaded:
                    s.audio.release()  # one dialog in memory at a time, however big the corpus
            if stereo:
                rel = f"audio/{d.id}.wav"
                write_wav(tmp / rel, np.stack(chans, axis=1))
                spk += [[d.id, d.session, s.id, s.role, rel, str(i)] for i, s in enumerate(d.speakers)]
            else:
                for s, x in zip(d.speakers, chans):
                    rel = f"audio/{d.id}/{s.id}.wav"
                    write_wav(tmp / rel, x)
                    spk.append([d.id, d.session, s.id, s.role, rel])
            for s in d.speakers:
                turns += [[d.id, s.id, _num(t.start), _num(t.end), _cell(t.utterance_id, sep), _cell(t.text, sep)] for t in s.turns]
                events += [[d.id, s.id, e.type, _num(e.start), _num(e.end), _cell(e.source, sep), _num(e.precision)] for e in s.events]
                if s.head is not None:
                    h = tmp / "head" / d.id / f"{s.id}.{fmt}"
                    h.parent.mkdir(parents=True, exist_ok=True)
                    cols = [s.head.times] + [s.head.column(c) for c in ("pitch", "roll", "yaw")]
                    rows = [sep.join(["time", "pitch", "roll", "yaw"])]
                    rows += [sep.join(_num(v) for v in r) for r in zip(*cols)]
                    h.write_text("\n".join(rows) + "\n", encoding="utf-8")
            meta[d.id] = _jsonable(d.metadata)
        for stem, rows in (("speakers", spk), ("turns", turns), ("events", events)):
            (tmp / f"{stem}.{fmt}").write_text("\n".join(sep.join(r) for r in rows) + "\n", encoding="utf-8")
        (tmp / "corpus.json").write_text(json.dumps(
            {"name": corpus_name, "provenance": _jsonable(provenance), "dialogs": meta}, indent=1), encoding="utf-8")
    return dest

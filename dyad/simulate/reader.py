"""The ``simulated`` corpus reader: a simulated corpus, generated once and cached.

``read_corpus("simulated", root=DIR)`` reads a corpus written by ``dyad simulate`` (generic or
IEMOCAP layout, detected from the folder) with the matching reader and adds
``dialog.metadata["sim_state"]``: the absolute path of the dialog's latent-state file, which
:meth:`InteractivePartner.from_dialog <dyad.simulate.partner.InteractivePartner.from_dialog>`
loads. Without ``root`` the corpus of the given simulator config is written on first use to
``cache_dir/simulated-<layout>-<config hash>`` (under a file lock, atomically) and read from
there afterwards.

Examples:
    >>> corpus = read_corpus("simulated", sim={"sessions": 2, "minutes": 1.0})  # doctest: +SKIP
    >>> corpus.dialogs[0].metadata["sim_state"]  # doctest: +SKIP
    '/.../sim/Ses01F_impro01.npz'
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

from dyad.corpus.errors import CorpusError
from dyad.corpus.model import Corpus
from dyad.corpus.registry import read_corpus, register_reader
from dyad.simulate.config import SimConfig, SimulatedCorpusConfig, config_hash, sim_config_from

__all__ = ["read_simulated", "cached_corpus_root"]


def cached_corpus_root(cfg: SimConfig, cache_dir: str | Path, layout: str = "generic") -> Path:
    """Where the cached corpus of ``cfg`` lives."""
    return Path(cache_dir) / f"simulated-{layout}-{config_hash(cfg)}"


@register_reader("simulated")
def read_simulated(
    root: str | Path | None = None,
    *,
    sim: SimConfig | Any = None,
    cache_dir: str | Path = SimulatedCorpusConfig.cache_dir,
    layout: str = "generic",
    generate: bool = True,
    progress: bool = True,
    reader: str | None = None,
    reader_options: dict[str, Any] | None = None,
    **sim_fields: Any,
) -> Corpus:
    """Read (and if needed first generate) a simulated corpus.

    Args:
        root: an existing simulated corpus folder; ``None``: the cached corpus of the
            simulator config.
        sim: simulator config used when generating (ignored for an existing ``root``); the
            :class:`SimConfig` fields may instead be passed directly (``seed=3, minutes=2``),
            as the flat ``conf/corpus/simulated.yaml`` does.
        cache_dir: folder of cached generated corpora.
        layout: layout to generate (``"generic"`` or ``"iemocap"``); an existing ``root``'s
            layout is detected.
        generate: generate a missing corpus (else raise).
        progress: progress bar while generating.
        reader: ignored (the ``reader`` key of a corpus config).
        reader_options: passed to the underlying ``generic`` / ``iemocap`` reader.

    Raises:
        CorpusError: ``root`` is not a simulated corpus, or is missing and ``generate`` is off.
    """
    options = dict(reader_options or {})
    valid = {f.name for f in fields(SimConfig)}
    unknown = sorted(set(sim_fields) - valid)
    if unknown:
        raise TypeError(f"read_simulated: unknown option(s) {unknown}: not simulator fields; options of the "
                        f"underlying generic/iemocap reader go in reader_options={{...}}")
    if root is None:
        if sim is not None and sim_fields:
            raise TypeError("read_simulated: pass the simulator config either as sim=... or as fields, not both")
        cfg = sim_config_from(sim if sim is not None else sim_fields)
        base = cached_corpus_root(cfg, cache_dir, layout)
        if not (base / "corpus.json").is_file():
            if not generate:
                raise CorpusError(f"{base}: simulated corpus not generated yet (generate=false)")
            _generate_locked(cfg, base, layout, progress)
    else:
        base = Path(root)
    meta_file = base / "corpus.json"
    if not meta_file.is_file():
        raise CorpusError(f"{base}: not a simulated corpus (no corpus.json); write one with `dyad simulate out={base}`")
    try:
        meta = json.loads(meta_file.read_text())
        detected = meta["provenance"]["layout"]
        dialogs_meta = meta["dialogs"]
    except (ValueError, KeyError, TypeError) as exc:
        raise CorpusError(f"{meta_file}: not a simulator corpus.json ({exc})") from exc
    corpus = read_corpus(detected, root=str(base), **options)
    for d in corpus.dialogs:
        extra = dialogs_meta.get(d.id)
        if not isinstance(extra, dict) or "sim_state" not in extra:
            raise CorpusError(f"{meta_file}: no sim_state entry for dialog {d.id}")
        state = (base / extra["sim_state"]).resolve()
        if not state.is_file():
            raise CorpusError(f"{state}: latent state file of dialog {d.id} is missing")
        d.metadata.update({k: v for k, v in extra.items() if k != "sim_state"})
        d.metadata["sim_state"] = str(state)
    corpus.name = "simulated"
    corpus.provenance = {**corpus.provenance, "reader": "simulated", "layout": detected,
                         "simulator": meta["provenance"].get("config", {})}
    return corpus


def _generate_locked(cfg: SimConfig, base: Path, layout: str, progress: bool) -> None:
    from filelock import FileLock

    from dyad.simulate.writer import simulate_corpus

    base.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(base) + ".lock"):
        if not (base / "corpus.json").is_file():  # another process may have written it meanwhile
            simulate_corpus(cfg, base, layout=layout, progress=progress, overwrite=base.exists())


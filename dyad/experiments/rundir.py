"""The run directory of one job: the finished-job guard and the job's own record of its config.

A finished job's directory holds ``DONE.json``. Rerunning into it is refused unless
``overwrite=true``. Hydra writes ``<run_dir>/.hydra/{config,hydra,overrides}.yaml`` *before*
the task function runs, so a refused rerun would otherwise leave the finished job's
directory describing the refused command (and ``dyad report`` would group the finished
job's numbers under the wrong overrides). Two things prevent it:

- ``DONE.json`` keeps the job's own copy of its overrides and of the ``.hydra`` files as
  they were when the job ran; ``dyad report`` reads the overrides from there;
- :func:`refuse_rerun` puts those ``.hydra`` files back before the refusal is reported.

This module is light (no torch): ``dyad run`` checks the directory before importing the
pipeline.

Examples:
    >>> guard_run_dir(Path("outputs/run"), overwrite=False)   # doctest: +SKIP
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path
from typing import Any, Sequence

from dyad.atomic import write_text_atomic

log = logging.getLogger(__name__)

DONE_FILE = "DONE.json"
FOLDS_DIR = "folds"
CHECKPOINT_DIR = "checkpoints"
HYDRA_DIR = ".hydra"
#: The files Hydra writes into ``.hydra/`` before the job runs.
HYDRA_FILES = ("config.yaml", "hydra.yaml", "overrides.yaml")
#: What the report stage writes (``dyad.experiments.report.write_report``); ``results.json`` is
#: what ``dyad report`` aggregates. They exist only for a finished job: removed before a rerun.
REPORT_OUTPUTS = ("results.json", "report.md", "metrics.csv", "history.csv", "config.yaml", "versions.json",
                  "tables", "figures")
#: Written by ``prepare_only=true`` (the caches it built); never a finished job.
PREPARED_FILE = "PREPARED.json"


class JobExists(RuntimeError):
    """The run directory holds a finished job and ``overwrite`` is false."""


def is_finished(run_dir: Path) -> bool:
    return (Path(run_dir) / DONE_FILE).is_file()


def read_done(run_dir: Path) -> dict[str, Any]:
    """The finished job's record (``{}`` if none or unreadable)."""
    try:
        return json.loads((Path(run_dir) / DONE_FILE).read_text())
    except (OSError, ValueError):
        return {}


def remove_report_outputs(run_dir: Path) -> list[str]:
    """Remove what the report stage wrote (:data:`REPORT_OUTPUTS`); returns the names removed."""
    removed = []
    for name in REPORT_OUTPUTS:
        p = Path(run_dir) / name
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        elif p.exists():
            p.unlink()
        else:
            continue
        removed.append(name)
    return removed


def guard_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Refuse to overwrite a finished job; with ``overwrite`` clear its previous results.

    - A finished job (``DONE.json``) without ``overwrite``: :class:`JobExists`, nothing changed.
    - With ``overwrite``: its folds, checkpoints, ``DONE.json`` and every report output
      (``results.json``, ``report.md``, ``metrics.csv``, ``tables/``, ``figures/``, ...) are
      removed before the rerun starts, so a rerun that crashes leaves nothing that looks
      finished or that ``dyad report`` would aggregate.
    - An unfinished job (no ``DONE.json``) resumes: its finished folds are kept, but a report
      left by a crash between the report and ``DONE.json`` (``results.json`` present) is
      removed (the report is rewritten from the folds at the end).

    Raises:
        JobExists: ``run_dir`` holds ``DONE.json`` and ``overwrite`` is false (nothing is
            changed; see :func:`refuse_rerun` for the ``.hydra`` files Hydra rewrote).
    """
    run_dir = Path(run_dir)
    done = run_dir / DONE_FILE
    if done.is_file():
        if not overwrite:
            raise JobExists(
                f"{run_dir} holds a finished job ({DONE_FILE} present): its results are kept. "
                "Pass overwrite=true to rerun it there, or choose another hydra.run.dir."
            )
        log.warning("overwrite=true: removing the previous results in %s", run_dir)
        done.unlink()  # first: from here on the directory is not a finished job
        for name in (FOLDS_DIR, CHECKPOINT_DIR):
            shutil.rmtree(run_dir / name, ignore_errors=True)
        remove_report_outputs(run_dir)
    elif (run_dir / "results.json").is_file():  # a dyad job's report without DONE.json
        stale = remove_report_outputs(run_dir)
        if stale:
            log.warning("%s: removed the report of an unfinished run (%s); it is rewritten at the end",
                        run_dir, ", ".join(stale))


def restore_hydra_files(run_dir: Path) -> list[str]:
    """Put back the ``.hydra`` files of the finished job in ``run_dir`` (from ``DONE.json``).

    Returns:
        The names of the files restored (empty for a job finished before this record existed).
    """
    saved = read_done(run_dir).get("hydra_files") or {}
    restored = []
    for name, text in saved.items():
        if name in HYDRA_FILES and isinstance(text, str):
            write_text_atomic(Path(run_dir) / HYDRA_DIR / name, text)
            restored.append(name)
    return restored


def refuse_rerun(run_dir: Path) -> None:
    """The refusal path of ``dyad run``: undo Hydra's rewrite of the finished job's config."""
    restored = restore_hydra_files(run_dir)
    if restored:
        log.info("restored the finished job's %s in %s", ", ".join(restored), Path(run_dir) / HYDRA_DIR)


def done_record(run_dir: Path, *, overrides: Sequence[str] | None, seconds: float, config_hash: str = "") -> dict[str, Any]:
    """What ``DONE.json`` holds: when, how long, the job's overrides and its ``.hydra`` files."""
    hydra_files: dict[str, str] = {}
    for name in HYDRA_FILES:
        p = Path(run_dir) / HYDRA_DIR / name
        if p.is_file():
            hydra_files[name] = p.read_text()
    return {"finished_at": time.time(), "seconds": seconds, "overrides": list(overrides) if overrides is not None else None,
            "config_hash": config_hash, "hydra_files": hydra_files}


def job_overrides(run_dir: Path) -> list[str] | None:
    """The overrides the job in ``run_dir`` ran with: its own record first, then ``.hydra``."""
    rec = read_done(run_dir).get("overrides")
    if isinstance(rec, list):
        return [str(x) for x in rec]
    path = Path(run_dir) / HYDRA_DIR / "overrides.yaml"
    if path.is_file():
        from omegaconf import OmegaConf

        return [str(x) for x in (OmegaConf.load(path) or [])]
    return None


__all__ = ["DONE_FILE", "FOLDS_DIR", "CHECKPOINT_DIR", "PREPARED_FILE", "REPORT_OUTPUTS", "remove_report_outputs", "JobExists", "guard_run_dir", "refuse_rerun",
           "restore_hydra_files", "done_record", "job_overrides", "is_finished", "read_done"]

"""`dyad run`: the main job as a Hydra app (``conf/run.yaml``).

Examples::

    dyad run                                   # the default: simulated corpus, 5 folds, report
    dyad run experiment=smoke                  # < 1 minute
    dyad run action_space=multi policy=asymmetric
    dyad run -m algorithm=batch_dqn,nfq policy=symmetric,asymmetric seed=0,1,2
    dyad run -m hydra/launcher=joblib seed=0,1  # local parallel jobs
    dyad run experiment=paper prepare_only=true # build the caches only (PREPARED.json), no results

Exit codes: 2 invalid config (checked before any heavy import, ``corpus.root`` included),
3 a refused rerun into a finished job's directory, 4 bad input data (dyad's ``CorpusError`` /
``MdpError``, printed as one line without a traceback).
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

import dyad.config  # noqa: F401  (registers run_schema in the ConfigStore before Hydra composes)


def _override_key(override: str) -> str:
    key = override.split("=", 1)[0]
    return key.lstrip("+~").split("@", 1)[0]


@hydra.main(version_base="1.3", config_path="pkg://dyad.conf", config_name="run")
def main(cfg: DictConfig) -> float | None:
    """Run one job; returns the primary algorithm's mean test Bellman residual (for sweepers).

    Before the pipeline (and torch) is imported, the config is validated
    (:func:`dyad.config.to_run_config`: every stage's value checks, fold indices) and the run
    directory is checked for a finished job, so a bad override or a refused rerun costs well
    under a second.
    """
    from pathlib import Path

    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from dyad.config import ConfigError, to_run_config
    from dyad.experiments.rundir import JobExists, guard_run_dir, refuse_rerun

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    overrides = list(hc.overrides.task)
    on_cli = any(_override_key(o) == "algorithm" for o in overrides)
    multirun = hc.mode == RunMode.MULTIRUN
    try:
        rc = to_run_config(cfg)
        guard_run_dir(run_dir, rc.overwrite)
        from dyad.experiments.pipeline import run_experiment

        return run_experiment(cfg, run_dir, algorithm_on_command_line=on_cli, overrides=overrides,
                              prepare_only=rc.prepare_only)
    except ConfigError as exc:
        print(f"dyad run: invalid config: {exc}", file=sys.stderr)
        sys.exit(2)
    except JobExists as exc:
        refuse_rerun(run_dir)  # Hydra rewrote .hydra/*.yaml before we ran: put the finished job's back
        if multirun:  # a rerun sweep skips its finished jobs, never overwrites them
            print(f"dyad run: skipping finished job {run_dir}", file=sys.stderr)
            return None
        print(f"dyad run: {exc}", file=sys.stderr)
        sys.exit(3)
    except Exception as exc:
        if not is_input_error(exc):
            raise
        # bad input data (a corpus file, a dialog): its message names the file and the line
        print(f"dyad run: bad input: {one_line(exc)}", file=sys.stderr)
        sys.exit(INPUT_ERROR_EXIT)


#: Exit status of a run stopped by bad input data (a corpus file, a dialog the MDP rejects).
INPUT_ERROR_EXIT = 4

#: dyad's bad-input errors, by module and class name. They are looked up in the modules
#: already imported (an error of a module never imported cannot have been raised), so the
#: check imports nothing.
INPUT_ERRORS: tuple[tuple[str, str], ...] = (
    ("dyad.corpus.errors", "CorpusError"),
    ("dyad.mdp.tuples", "MdpError"),
)


def is_input_error(exc: BaseException) -> bool:
    """Whether ``exc`` is one of dyad's input errors (:data:`INPUT_ERRORS`)."""
    for module, name in INPUT_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(exc, cls):
            return True
    return False


def one_line(exc: BaseException) -> str:
    """The error's class and message on one line (readable, no traceback)."""
    msg = " ".join(part.strip() for part in str(exc).splitlines() if part.strip())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    main()

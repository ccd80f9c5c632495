"""The ``dyad`` console command: a thin dispatcher over the platform's apps.

``run`` and ``simulate`` are Hydra apps, so everything after the subcommand is a Hydra
override list (``dyad run experiment=smoke algorithm=nfq``, ``dyad run -m seed=0,1``).
``inspect`` and ``report`` take plain arguments.
"""

from __future__ import annotations

import sys
from typing import Callable, Sequence

_USAGE = """usage: dyad <command> [args...]

commands:
  run       the main job: corpus -> features -> rewards -> dataset -> batch RL -> evaluation -> report
            (Hydra overrides, e.g. `dyad run experiment=smoke`, `dyad run -m algorithm=batch_dqn,nfq`)
  simulate  write a simulated dyad corpus (Hydra overrides, e.g. `dyad simulate out=DIR sessions=5`)
  inspect   summarise a corpus folder: dialogs, hours, turns, events, channel maps, skips (`dyad inspect PATH [--json]`)
  report    aggregate a run or multirun directory into the paper's tables (`dyad report RUN_DIR`)

`dyad <command> --help` shows the options of one command.
"""


def _run(argv: Sequence[str]) -> int:
    from dyad.apps.run import main as run_main

    return _hydra(run_main, "dyad run", argv)


def _simulate(argv: Sequence[str]) -> int:
    from dyad.apps.simulate import main as sim_main

    return _hydra(sim_main, "dyad simulate", argv)


def _inspect(argv: Sequence[str]) -> int:
    from dyad.corpus.inspect import main as inspect_main

    return int(inspect_main(list(argv)) or 0)


def _report(argv: Sequence[str]) -> int:
    from dyad.experiments.report_cli import main as report_main

    return int(report_main(list(argv)) or 0)


def _hydra(app: Callable[[], object], prog: str, argv: Sequence[str]) -> int:
    # Hydra parses sys.argv itself; give it the overrides with the subcommand's name as argv[0].
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        app()
    finally:
        sys.argv = saved
    return 0


COMMANDS: dict[str, Callable[[Sequence[str]], int]] = {
    "run": _run,
    "simulate": _simulate,
    "inspect": _inspect,
    "report": _report,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:  # a usage error: the usage goes to stderr
        print(_USAGE, file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help", "help"):
        print(_USAGE)
        return 0
    if args[0] in ("-V", "--version"):
        from dyad import __version__

        print(f"dyad {__version__}")
        return 0
    cmd = COMMANDS.get(args[0])
    if cmd is None:
        print(f"dyad: unknown command {args[0]!r}\n\n{_USAGE}", file=sys.stderr)
        return 2
    return cmd(args[1:])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The same seed gives a byte-identical corpus across processes, not only within one.

``test_simulator.py`` compares two corpora written by one process. A dependence on the string
hash seed (set or dict iteration order), on the number of BLAS/OpenMP threads or on state left
over from an earlier call in the process would pass there. Here two fresh interpreters with
different ``PYTHONHASHSEED`` and thread counts write the corpus through the ``dyad simulate``
CLI a user types, and every file must match byte for byte.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest


def _write(out: Path, hash_seed: str, threads: str, layout: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
           "OPENBLAS_NUM_THREADS": threads}
    # the console script's entry point (dyad = dyad.cli:main), in a fresh interpreter
    cmd = [sys.executable, "-c", "import sys; from dyad.cli import main; sys.exit(main())", "simulate", f"out={out}", "sessions=1", "dialogs_per_session=1",
           "minutes=0.25", "seed=4", f"layout={layout}"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["generic", "iemocap"])
def test_corpus_is_byte_identical_across_processes(tmp_path: Path, layout: str) -> None:
    a = _write(tmp_path / "a", "1", "1", layout)
    b = _write(tmp_path / "b", "12345", "2", layout)
    assert len(a) > 5 and any(k.endswith(".wav") for k in a)
    assert a.keys() == b.keys()
    differ = sorted(k for k in a if a[k] != b[k])
    assert not differ, f"files differ between the two processes: {differ}"

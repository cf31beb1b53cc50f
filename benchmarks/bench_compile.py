"""First-use compile time: ``hiform run --controller C`` in a fresh process with an empty Numba
cache (``NUMBA_CACHE_DIR``) and an empty hiform design cache (``HIFORM_CACHE_DIR``), then again
with both warm. Prints the wall times; the target (issue 10) is <= 20 s for each first run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_compile.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time


def _run(controller: str, env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hiform.cli", "run", "--controller", controller, "--json"],
                   env=env, check=True, capture_output=True, timeout=900)
    return time.perf_counter() - t0


def main() -> int:
    for controller in ("lqr-i", "smc-pd"):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(tmp, "numba"),
                       HIFORM_CACHE_DIR=os.path.join(tmp, "hiform"))
            cold = _run(controller, env)
            warm = _run(controller, env)
        print(f"{controller:7s} first run (empty caches) {cold:6.1f} s   next run {warm:5.2f} s   "
              f"target first <= 20 s: {'met' if cold <= 20 else 'missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""First-use compile time: ``hiform run --controller C`` in a fresh process with an empty Numba
cache (``NUMBA_CACHE_DIR``) and an empty hiform design cache (``HIFORM_CACHE_DIR``), then again
with both warm. Prints the wall times; the target (issue 10) is <= 20 s for each first run of a
built-in law. The third line is a user law (the shipped ``custom_pd.py``): its kernel is compiled
by the first process and loaded from the disk cache by the next (issue 18); the ratio is the
first run's time over the next one's.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_compile.py
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time


def _cpu() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def _run(controller: str, env: dict) -> tuple[float, float]:
    """Wall time and CPU time of one fresh ``hiform run`` (the CPU time is the steadier figure
    on a machine shared with other work)."""
    t0, c0 = time.perf_counter(), _cpu()
    done = subprocess.run([sys.executable, "-m", "hiform.cli", "run", "--controller", controller,
                           "--json"], env=env, capture_output=True, text=True, timeout=900)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    # Exit status 1 with a complete JSON record: the run flew but ended unsettled (custom-pd's
    # f9 at 25 s), which is not what is timed here.
    if done.returncode not in (0, 1) or not done.stdout.startswith("{") \
            or json.loads(done.stdout)["status"] != "success":
        raise SystemExit(f"hiform run --controller {controller} failed: {done.stderr.strip()[-300:]}")
    return wall, cpu


def main() -> int:
    import hiform.examples

    user = os.path.join(os.path.dirname(hiform.examples.__file__), "custom_pd.py") + ":make_controller"
    for controller in ("lqr-i", "smc-pd", user):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(tmp, "numba"),
                       HIFORM_CACHE_DIR=os.path.join(tmp, "hiform"))
            (cold, cold_cpu), (warm, warm_cpu) = _run(controller, env), _run(controller, env)
        times = (f"{cold:6.1f} s (CPU {cold_cpu:5.1f} s)   next {warm:5.2f} s (CPU {warm_cpu:5.2f} s)")
        if controller == user:
            print(f"custom-pd (user law) first process {times}   ratio {cold / warm:5.1f}x "
                  f"(the next process loads the kernel from the cache)")
        else:
            print(f"{controller:7s} first run (empty caches) {times}   target first <= 20 s: "
                  f"{'met' if cold <= 20 else 'missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

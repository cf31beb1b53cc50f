#!/usr/bin/env python
"""Does a long-lived process slow down? (issue 14, item 7)

In one full run of ``bench_engine.py`` the 1,000-sample LQR-I Monte Carlo took 28.9 s after the
100,000-drone runs, against 7.0 s in a fresh process. This script flies, in one process:

1. the Monte Carlo of ``bench_engine.py`` section 5 (1,000 samples, masses U(0.8, 1.2) kg);
2. section 4's 100,000-drone LQR-I runs (3 s, ``record_every=100``, ``threads=1`` and ``2``);
3. the same Monte Carlo again, and once more after ``gc.collect()``.

For each phase it prints the wall time and what the time went into: this process's CPU time
(user and system), the CPU other processes of the machine took meanwhile, minor page faults, the
garbage collector's collections and time, and the peak RSS. A slowdown of the process itself shows
as more CPU time for the same work; a busy machine as a longer wall time for the same CPU time.
``--samples`` and ``--drones`` shrink it for a smoke check.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

_gc = {"t": 0.0, "n": 0, "t0": 0.0}


def _gc_callback(phase, info):
    if phase == "start":
        _gc["t0"] = time.perf_counter()
    else:
        _gc["t"] += time.perf_counter() - _gc["t0"]
        _gc["n"] += 1


def _busy() -> float:
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def measure(label: str, fn):
    r0, g0, b0 = resource.getrusage(resource.RUSAGE_SELF), dict(_gc), _busy()
    t0 = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    r1, b1 = resource.getrusage(resource.RUSAGE_SELF), _busy()
    user, sys_ = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
    other = max(b1 - b0 - user - sys_, 0.0) / wall
    print(f"{label:44s} wall {wall:7.2f} s | own CPU {user + sys_:7.2f} s (user {user:.2f}, sys {sys_:.2f}) | "
          f"others {other:.2f} CPUs | minor faults {r1.ru_minflt - r0.ru_minflt:8d} | "
          f"gc {_gc['n'] - g0['n']:4d} collections {_gc['t'] - g0['t']:.2f} s | peak RSS "
          f"{r1.ru_maxrss / 1024:.0f} MiB", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--drones", type=int, default=100_000)
    args = ap.parse_args(argv)
    import hiform
    from hiform.formation import tree_formation

    gc.callbacks.append(_gc_callback)
    print(f"long-lived process check: {args.samples}-sample LQR-I Monte Carlo around "
          f"{args.drones}-drone runs; load average {os.getloadavg()}")

    def mc():
        return hiform.monte_carlo(None, "lqr-i", "step", args.samples, seed=20240404,
                                  mass_range_kg=(0.8, 1.2))
    hiform.monte_carlo(None, "lqr-i", "step", 2, seed=1, duration_s=0.1)   # warm-up
    small = tree_formation(1000, branching=10)
    for th in (1, 2):                                                        # warm-up
        hiform.simulate(small, "lqr-i", "step", 0.02, threads=th)
    measure("1. Monte Carlo, fresh process", mc)
    big = measure(f"   tree_formation({args.drones})", lambda: tree_formation(args.drones, branching=10))
    for th in (1, 2):
        measure(f"2. {args.drones} drones x 3 s, threads={th}",
                lambda: hiform.simulate(big, "lqr-i", "step", 3.0, record_every=100, threads=th))
    measure("3. Monte Carlo after the large runs", mc)
    measure("   gc.collect()", gc.collect)
    measure("4. Monte Carlo after gc.collect()", mc)
    return 0


if __name__ == "__main__":
    sys.exit(main())

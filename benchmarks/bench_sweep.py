#!/usr/bin/env python
"""Speed of ``hiform sweep`` (issue 14): a 10,000-run LQR-I mass study on the paper formation.

Every run flies the paper's step (10 drones, 25 s) with its own plant masses, one per drone,
uniform in 0.8-1.2 kg, drawn from the run's own generator. The same runs are flown

1. directly: :func:`hiform.simulate_batch` on chunks of ``--chunk`` runs in this process, one
   thread, the record reused from chunk to chunk (as :func:`hiform.monte_carlo` does), with and
   without the sweep's per-run metrics;
2. by ``run_study`` on a LocalCluster of 1 worker, then of 2 workers (chunks of ``--chunk``).

Printed: wall time, runs/s, CPU used by this process tree and by other processes meanwhile (the
machine is shared), the overhead of the 1-worker sweep against the direct loop with the same
metrics, and runs/s over the first and the last tenth of each sweep (a long-lived worker must
not slow down). Run from the repository root, one benchmark at a time::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_sweep.py            # 10,000 runs
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_sweep.py --runs 500 # smoke check
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SPEC = """
description = "benchmark: LQR-I, paper step, per-drone masses U(0.8, 1.2) kg"
seed = 20240404
replicates = {runs}
[base]
controller = "lqr-i"
reference = "step"
duration_s = 25.0
[draw]
"plant.mass_kg.drone" = {{ uniform = [0.8, 1.2] }}
"""


def busy_seconds() -> float:
    """CPU seconds the whole machine has been busy (from /proc/stat)."""
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def tree_cpu() -> float:
    """CPU seconds of this process and its children (running or reaped)."""
    import psutil

    me = psutil.Process()
    total = sum(me.cpu_times()[:4])
    for c in me.children(recursive=True):
        try:
            total += sum(c.cpu_times()[:2])
        except psutil.NoSuchProcess:
            pass
    return total


class Meter:
    def __enter__(self):
        self.t0, self.b0, self.c0 = time.perf_counter(), busy_seconds(), tree_cpu()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t0
        busy = busy_seconds() - self.b0
        own = tree_cpu() - self.c0   # reaped children's CPU included
        self.own, self.other = own / self.wall, max(busy - own, 0.0) / self.wall
        return False

    def __str__(self):
        return f"own {self.own:.2f} CPUs, other processes {self.other:.2f} CPUs"


def direct(study, chunk: int, with_metrics: bool):
    from hiform.studies.build import batch_args
    from hiform.studies.sweep import chunk_metrics

    buffers: dict = {}
    n = study.n_runs
    times = []
    t0 = time.perf_counter()
    for lo in range(0, n, chunk):
        args = batch_args(study, range(lo, min(lo + chunk, n)))   # the same masses as the sweep's
        batch = args.fly(threads=1, buffers=buffers)
        if with_metrics:
            chunk_metrics(batch)
        times.append((time.perf_counter() - t0, len(args.controllers), 0.0))
    return times


def tenths(times, n: int) -> tuple[float, float]:
    """runs/s over the first and the last tenth of the runs (whole chunks), from (completion
    time [s], runs, ...) tuples in completion order."""
    t = np.concatenate([[0.0], [x[0] for x in times]])
    k = np.concatenate([[0], np.cumsum([x[1] for x in times])])
    i1 = max(int(np.searchsorted(k, n / 10)), 1)
    i9 = min(int(np.searchsorted(k, 0.9 * n, side="right")) - 1, len(k) - 2)
    return k[i1] / t[i1], (k[-1] - k[i9]) / max(t[-1] - t[i9], 1e-9)


def in_worker(times) -> tuple[float, float]:
    """runs/s inside the workers (chunk flying time only) over the first and last tenth of the chunks."""
    m = max(len(times) // 10, 1)
    first, last = times[:m], times[-m:]
    return (sum(x[1] for x in first) / sum(x[2] for x in first),
            sum(x[1] for x in last) / sum(x[2] for x in last))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--chunk", type=int, default=100)
    ap.add_argument("--skip", default="", help="comma-separated: direct,raw,w1,w2")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    from hiform.studies.spec import study_from_dict
    from hiform.studies.sweep import run_study

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    study = study_from_dict(tomllib.loads(SPEC.format(runs=args.runs)), source="bench")
    n = study.n_runs
    print(f"hiform sweep benchmark: {n} LQR-I runs of the paper step (10 drones, 25 s), chunks of "
          f"{args.chunk}; {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    # warm-up: compiled kernels loaded, design memos filled
    direct(study_from_dict(tomllib.loads(SPEC.format(runs=2)), source="warm-up"), 2, True)
    rows = {}
    for label, metrics_on in (("direct simulate_batch + metrics", True), ("direct simulate_batch only", False)):
        if (metrics_on and "direct" in skip) or (not metrics_on and "raw" in skip):
            continue
        with Meter() as m:
            times = direct(study, args.chunk, metrics_on)
        first, last = tenths(times, n)
        rows[label] = m.wall
        print(f"{label:34s} {m.wall:8.1f} s  {n / m.wall:7.1f} runs/s  first tenth {first:6.1f} "
              f"runs/s, last tenth {last:6.1f} runs/s  ({m})", flush=True)
    for workers in (1, 2):
        if f"w{workers}" in skip:
            continue
        out = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
        try:
            with Meter() as m:
                s = run_study(study, out / "study", workers=workers, chunk=args.chunk)
            first, last = tenths(s.rates, n)
            w_first, w_last = in_worker(s.rates)
            label = f"sweep, LocalCluster {workers} worker{'s' if workers > 1 else ''}"
            rows[label] = m.wall
            print(f"{label:34s} {m.wall:8.1f} s  {n / m.wall:7.1f} runs/s  first tenth {first:6.1f} "
                  f"runs/s, last tenth {last:6.1f} runs/s  ({m}; flying {s.wall_s:.1f} s, "
                  f"{s.failures} not successful)", flush=True)
            print(f"{'':34s} inside the workers (chunk time only): first tenth of the chunks "
                  f"{w_first:6.1f} runs/s, last tenth {w_last:6.1f} runs/s per worker", flush=True)
        finally:
            shutil.rmtree(out, ignore_errors=True)
    base = rows.get("direct simulate_batch + metrics")
    one = rows.get("sweep, LocalCluster 1 worker")
    if base and one:
        print(f"overhead of the 1-worker sweep against the direct loop with the same metrics: "
              f"{(one / base - 1) * 100:+.1f} % (target < 20 %)")
    raw = rows.get("direct simulate_batch only")
    if raw and base:
        print(f"the per-run metrics take {(base / raw - 1) * 100:.1f} % on top of simulate_batch")
    two = rows.get("sweep, LocalCluster 2 workers")
    if one and two:
        print(f"2 workers vs 1: {one / two:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

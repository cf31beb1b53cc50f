#!/usr/bin/env python
"""hiform fly (issue 13): lockstep control periods per second, and the largest formation that
holds 100 Hz in real time on this machine.

    python benchmarks/bench_fly.py                 # lockstep 10 and 100 drones, real time up to 80
    python benchmarks/bench_fly.py --quick         # shorter flights
    python benchmarks/bench_fly.py --rt-seconds 60 # the issue's 60 s real-time measurement

Lockstep: the paper's 10 drones (one process each) and a 100-drone tree (branching 3; 10 drones
per process), LQR-I at 100 Hz, 10 % loss; periods per second = control periods / wall time of the
flight (start-up excluded). Real time: trees of growing size at 100 Hz with 20 ms latency and
10 % loss, ``--drones-per-process`` chosen for 2 processes per core or fewer; a deadline miss is a
process ending a period after the next began (counted per drone); the largest size with at most
0.1 % misses is reported. Every figure is measured here, on a shared machine: other processes'
load shows in the real-time misses. Nothing is asserted.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

from hiform.formation import generate_formation, paper_formation  # noqa: E402
from hiform.network import LinkSettings, Network  # noqa: E402
from hiform.runtime import fly  # noqa: E402


def lockstep(formation, dpp, seconds):
    run = fly(formation, "lqr-i", "step", seconds, control_rate_hz=100,
              network=Network(link=LinkSettings(loss=0.1)), drones_per_process=dpp, seed=1)
    rt = run.runtime
    return rt["control_periods"] / rt["flight_wall_s"], rt


def realtime(formation, dpp, seconds):
    run = fly(formation, "lqr-i", "step", seconds, control_rate_hz=100, mode="realtime",
              network=Network(link=LinkSettings(latency_s=0.02, loss=0.1)), drones_per_process=dpp, seed=1)
    rt = run.runtime
    n = formation.n_drones
    return rt["deadline_misses"] / (rt["control_periods"] * n), rt, run.result


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rt-seconds", type=float, default=None)
    ap.add_argument("--sizes", default="10,20,40,80")
    args = ap.parse_args()
    ls = 1.0 if args.quick else 3.0
    rts = args.rt_seconds or (5.0 if args.quick else 20.0)
    print(f"hiform fly benchmark, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d %H:%M')}")
    for name, form, dpp in (("paper, 10 drones", paper_formation(), 1),
                            ("tree, 100 drones", generate_formation("tree", 100, branching=3), 10)):
        ps, rt = lockstep(form, dpp, ls)
        print(f"lockstep {name}, {rt['processes']} processes: {ps:.1f} periods/s "
              f"({rt['control_periods']} periods in {rt['flight_wall_s']:.2f} s; "
              f"{rt['messages_received']} messages received; start-up "
              f"{rt['wall_time_s'] - rt['flight_wall_s']:.1f} s)")
    best = None
    for n in (int(s) for s in args.sizes.split(",")):
        form = paper_formation() if n == 10 else generate_formation("tree", n, branching=3)
        dpp = max(1, -(-n // 4))
        miss, rt, res = realtime(form, dpp, rts)
        ok = miss <= 1e-3 and res.status.value == "success"
        print(f"realtime {n} drones, {rt['processes']} processes, {rts:g} s at 100 Hz: deadline misses "
              f"{rt['deadline_misses']} of {rt['control_periods'] * n} drone-periods ({miss:.3%})"
              f"{'' if ok else '  > 0.1 %'}")
        if ok:
            best = n
        else:
            break
    print(f"largest formation holding 100 Hz real time with <= 0.1 % misses over {rts:g} s: "
          f"{best if best else 'none of those tried'}")


if __name__ == "__main__":
    main()

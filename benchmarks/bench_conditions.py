#!/usr/bin/env python
"""Flight conditions (issue 26 item 7): drone-steps per second of a sampled-data run with every
condition on (hiform.conditions: rotors, air with Dryden turbulence and drag, downwash) against
the same run with the ideal plant, measured in the same process after a warm-up.

    python benchmarks/bench_conditions.py           # 1,000-drone tree, 10 s
    python benchmarks/bench_conditions.py --quick   # 2 s runs

A tree of 1,000 drones (branching 10), the step reference, LQR-I sampled at 100 Hz (10 ms plant
steps); conditions: the ``outdoor`` preset (rotors T/W 2.5, 30 ms, 2 % noise; 5 m/s wind with the
1/7 profile, moderate turbulence, drag; downwash), the air and the downwash together, then each
part alone. "Drone-steps" count
output steps (10 ms) times drones, per second of this process's CPU time (the whole run, set-up
included; on a shared machine wall time says more about the neighbours). The target: the
conditions cost at most 1.5x the ideal plant per drone-step. Each timing is the best of
``--repeats`` runs; nothing is asserted.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CpuMeter, fmt_s, machine_header  # noqa: E402

import hiform  # noqa: E402
from hiform.conditions import PRESETS, Conditions  # noqa: E402
from hiform.formation import tree_formation  # noqa: E402

DT_S = 0.01


def _best(formation, duration_s, repeats, **kw):
    best = None
    for _ in range(repeats):
        with CpuMeter() as cpu:
            res = hiform.simulate(formation, "lqr-i", "step", duration_s, record_every=100, control_rate_hz=100,
                                  seed=1, **kw)
        cpu.seconds = cpu.own_cpus * cpu.wall  # this process's CPU time: other processes aside
        if best is None or cpu.seconds < best[1].seconds:
            best = (res, cpu)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 s runs instead of 10 s")
    ap.add_argument("--drones", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # the 1,000-drone tree's far offsets draw a warning
    print("\n".join(machine_header()))
    duration = 2.0 if args.quick else 10.0
    f = tree_formation(args.drones, branching=10)
    steps = int(round(duration / DT_S))
    print(f"tree of {args.drones} drones (branching 10, depth {f.depth}), step reference, LQR-I at 100 Hz, "
          f"{duration:g} s = {steps} output steps")
    out = PRESETS["outdoor"]
    cases = [("ideal plant", None), ("outdoor (all on)", out),
             ("air + downwash (no rotors)", Conditions(air=out.air, downwash=out.downwash)),
             ("rotors only", Conditions(rotors=out.rotors)),
             ("rotors without noise", Conditions(rotors=replace(out.rotors, noise=0.0))),
             ("air only (turbulence, drag)", Conditions(air=out.air)),
             ("downwash only", Conditions(downwash=out.downwash))]
    for _, cond in cases:  # warm-up: compile (or load) every variant of the loop
        hiform.simulate(None, "lqr-i", "step", 0.1, control_rate_hz=100, conditions=cond)
    base_rate = None
    for name, cond in cases:
        res, cpu = _best(f, duration, args.repeats, conditions=cond)
        rate = args.drones * steps / cpu.seconds
        base_rate = base_rate or rate
        print(f"{name:28s}: {fmt_s(cpu.seconds):>8s} CPU -> {rate / 1e6:6.3f} M drone-steps/s; cost per drone-step "
              f"{base_rate / rate:.2f} x the ideal plant (target <= 1.50); {res.status.value}; CPU {cpu}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

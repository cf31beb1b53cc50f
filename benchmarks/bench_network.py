#!/usr/bin/env python
"""Networked control (issue 12): drone-steps per second of the sampled-data loop with links,
against the continuous loop measured in the same run.

    python benchmarks/bench_network.py           # 1,000-drone tree, 10 s (about 2 min on 2 cores)
    python benchmarks/bench_network.py --quick   # 2 s runs

A tree of 1,000 drones (branching 10), the step reference; for each controller:

* the continuous loop (the library's default integrator), the baseline;
* sampled-data control with a 50 Hz link, 20 ms latency and 10 % loss (hold), at 100 Hz and at
  1 kHz (SMC-PD needs about 1.1 kHz to stay within 1 cm of its continuous run on the paper's
  step; LQR-I runs its dlqr design at either).

"Drone-steps" count output steps (10 ms) times drones, as in bench_engine.py; the target is at
least half the continuous mode's rate. Every timing prints the CPU this process used and what
other processes took meanwhile (shared machines). Nothing is asserted.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CpuMeter, fmt_s, machine_header  # noqa: E402

import hiform  # noqa: E402
from hiform.formation import tree_formation  # noqa: E402
from hiform.network import LinkSettings, Network  # noqa: E402

DT_S = 0.01
NETWORK = Network(link=LinkSettings(rate_hz=50.0, latency_s=0.020, loss=0.10))


def _run(formation, controller, duration_s, **kw):
    with CpuMeter() as cpu:
        res = hiform.simulate(formation, controller, "step", duration_s, record_every=100, **kw)
    return res, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 s runs instead of 10 s")
    ap.add_argument("--drones", type=int, default=1000)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # the 1,000-drone tree's far offsets draw a warning
    print("\n".join(machine_header()))
    duration = 2.0 if args.quick else 10.0
    f = tree_formation(args.drones, branching=10)
    steps = int(round(duration / DT_S))
    print(f"tree of {args.drones} drones (branching 10, depth {f.depth}), step reference, {duration:g} s = "
          f"{steps} output steps; link: 50 Hz, 20 ms latency, 10 % loss, hold")
    for name in ("lqr-i", "smc-pd"):
        # warm-up: compile (or load) both loops
        hiform.simulate(None, name, "step", 0.1)
        hiform.simulate(None, name, "step", 0.1, control_rate_hz=100, network=NETWORK, seed=1)
        base, cpu = _run(f, name, duration)
        base_rate = args.drones * steps / cpu.wall
        print(f"{name:7s} continuous ({base.settings['method']}): {fmt_s(cpu.wall):>8s} -> "
              f"{base_rate / 1e6:6.3f} M drone-steps/s; {base.status.value}; CPU {cpu}")
        for rate_hz in (100, 1000):
            res, cpu = _run(f, name, duration, control_rate_hz=rate_hz, network=NETWORK, seed=1)
            r = args.drones * steps / cpu.wall
            net = res.network
            print(f"{name:7s} sampled {rate_hz:>4d} Hz + link: {fmt_s(cpu.wall):>8s} -> {r / 1e6:6.3f} M "
                  f"drone-steps/s = {r / base_rate:.2f} x continuous (target >= 0.50); {res.status.value}; "
                  f"lost {net['lost'] / max(net['sent'], 1):.1%} of {net['sent']}; CPU {cpu}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

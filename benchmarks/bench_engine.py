#!/usr/bin/env python
"""Engine benchmarks of issue 4: speed of hiform's simulator, and the accuracy it keeps.

Run from the repository root (one benchmark at a time on a shared machine)::

    python benchmarks/bench_engine.py            # full run (about 10-20 min on 2 cores)
    python benchmarks/bench_engine.py --quick    # smoke check (about 1-2 min)

Sections (both controllers, "lqr-i" and "smc-pd", unless said otherwise):

1. paper step case (10 drones, 25 s), a fresh controller object per call (design included),
   after one warm-up call: median and min of the repeats;
2. the ``solve_ivp`` BDF reference (rtol = atol = 1e-8) of the same closed loop: wall time,
   speed-up of hiform, max position difference, KE_max / t_PE of both; the time a drone-step
   may take at the 80x target, next to the cost of one evaluation of one drone's law and plant;
3. accuracy kept: LQR-I vs Table 4, SMC-PD t_PE with the substeps doubled;
4. drone-steps per second on trees of branching 10 with 1,000 and 100,000 drones (default
   threads, and on one thread), with the peak RSS before/after and the record size;
5. a 1,000-sample Monte Carlo of the paper case (masses uniform in 0.8-1.2 kg, seeded);
6. ``hiform run --controller lqr-i --reference step`` in a fresh process (compiled cache warm),
   and ``python -X importtime -c "import hiform"``'s top offenders.

Every timing also prints the CPU this process used and the CPU other processes took meanwhile
(the machines are shared: "other processes 1.00 CPUs" means a core was busy elsewhere).

The targets are printed next to each figure; nothing is asserted. See benchmarks/README.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (CONTROLLER_NAMES, CpuMeter, Row, array_bytes, fmt_s,  # noqa: E402
                     machine_header, med_min, new_controller, peak_rss_mib, print_table, section, time_calls)

import hiform  # noqa: E402
from hiform import metrics  # noqa: E402
from hiform.formation import tree_formation  # noqa: E402
from hiform.paper.published import table4  # noqa: E402
from hiform.params import PAPER_PARAMS  # noqa: E402
from hiform.engine import thread_chunks  # noqa: E402
from hiform.simulation import closed_loop_problem  # noqa: E402

STEP_TARGET_S = {"lqr-i": 0.030, "smc-pd": 0.060}
SPEEDUP_TARGET = 80.0
THROUGHPUT_TARGET = 2.0e6          # LQR-I drone-steps/s
MC_TARGET_S = {"lqr-i": 10.0, "smc-pd": 30.0}
CLI_TARGET_S = 3.0
DT_S = 0.01
SEED = 20240404


def clear_design_memos():
    """Forget every design this process remembers (controllers, LQR gains and filter matrices
    read from disk, ETD2 matrices), so that a timed call designs its controller again."""
    from hiform import _cache
    from hiform.engine import problem

    _cache._IN_MEMORY.clear()
    problem._LINEAR_CACHE.clear()
    problem._CONTROLLER_CACHE.clear()


def bench_step(rows, repeats):
    """Section 1; returns the last result of each controller."""
    section(f"1. paper step case, 10 drones, 25 s (a fresh controller per call, in-process design "
            f"memos cleared before each: LQR gains and filter matrices read from hiform's on-disk "
            f"memo as a fresh process does, ETD2 matrices recomputed; {repeats} repeats after 1 "
            f"warm-up)")
    results, medians = {}, {}
    for name in CONTROLLER_NAMES:
        def call():
            clear_design_memos()
            return hiform.simulate(None, new_controller(name), "step")
        call()  # warm-up: loads the compiled kernel from the on-disk cache
        with CpuMeter() as cpu:
            times, res = time_calls(call, repeats)
        med, mn = med_min(times)
        medians[name], results[name] = med, res
        s = res.settings
        print(f"{name:7s} median {fmt_s(med):>9s}  min {fmt_s(mn):>9s}  "
              f"(all: {', '.join(f'{t * 1e3:.1f}' for t in times)} ms; {s['method']} x "
              f"{s['substeps']} substeps, status {res.status.value}; {cpu})")
        rows.append(Row(f"step 10 drones {name} median (min)", f"{fmt_s(med)} ({fmt_s(mn)})",
                        f"< {STEP_TARGET_S[name] * 1e3:.0f} ms", med < STEP_TARGET_S[name]))
    return results, medians


def _reference_energies(prob, z_t):
    """KE_max and t_PE from the reference's states ``z_t`` (T, N, ns)."""
    m = prob.plant.mass_kg
    ke = 0.5 * (m * np.sum(z_t[..., 0:3] ** 2, axis=-1)).sum(axis=1)
    pe = (m * PAPER_PARAMS.g * z_t[..., 11]).sum(axis=1)
    return float(ke.max()), pe


def _evaluation_ns(name, calls=20000):
    """Cost [ns] of one closed-loop evaluation (law + plant) of one drone: the compiled
    evaluation of all 10 drones of the paper case at its start, ``calls`` times in a compiled loop."""
    from numba import njit

    from hiform._laws import law_argument
    from hiform.control.base import aux_size
    from hiform.engine.bundles import Grid, make_eval, make_scratch
    from hiform.engine.rhs import eval_all

    @njit
    def loop(calls, law, z, drones, grid, ev, s):
        for _ in range(calls):
            eval_all(law, 0.0, 0, z, drones, grid, ev, s)

    prob = closed_loop_problem(None, new_controller(name), "step")
    n, ns = prob.z0.shape
    na = aux_size(prob.controller)
    r, rd, rid = prob.reference_rows(np.array([0.0]))
    args = (law_argument(prob.controller.law), prob.z0.copy(), prob.drones(rid), Grid(r, rd, 2),
            make_eval(n, ns, na), make_scratch(ns, na))
    loop(10, *args)  # compile
    t0 = time.perf_counter()
    loop(calls, *args)
    return (time.perf_counter() - t0) / (calls * n) * 1e9


def bench_reference(rows, step_results, step_medians, repeats):
    """Section 2: solve_ivp BDF reference."""
    from scipy.integrate import solve_ivp

    section(f"2. solve_ivp reference (BDF, rtol = atol = 1e-8, jac_sparsity), {repeats} repeat(s)")
    t_eval = np.arange(int(round(25.0 / DT_S)) + 1) * DT_S
    for name in CONTROLLER_NAMES:
        def call():
            prob = closed_loop_problem(None, new_controller(name), "step")
            sol = solve_ivp(prob.rhs, (0.0, 25.0), prob.z0.ravel(), method="BDF", rtol=1e-8,
                            atol=1e-8, jac_sparsity=prob.jacobian_sparsity(), t_eval=t_eval)
            return prob, sol
        with CpuMeter() as cpu:
            times, (prob, sol) = time_calls(call, repeats)
        ref_med, ref_min = med_min(times)
        n, ns = prob.z0.shape
        z_t = sol.y.T.reshape(len(sol.t), n, ns)
        res = step_results[name]
        dpos = np.linalg.norm(res.pos_w - z_t[..., 9:12], axis=-1)
        ke_ref, pe_ref = _reference_energies(prob, z_t)
        tpe_ref = metrics.stepinfo(sol.t, pe_ref).settling_time
        ke_h, tpe_h = metrics.ke_max(res), metrics.t_pe(res)
        ratio = ref_med / step_medians[name]
        print(f"{name:7s} solve_ivp median {fmt_s(ref_med)} (min {fmt_s(ref_min)}; status "
              f"{sol.status}, nfev {sol.nfev}, njev {sol.njev}, nlu {sol.nlu}; {cpu})")
        print(f"        hiform median {fmt_s(step_medians[name])}  ->  speed-up x{ratio:.1f} "
              f"(target >= x{SPEEDUP_TARGET:.0f})")
        budget_ns = ref_med / SPEEDUP_TARGET / (n * 2500) * 1e9
        eval_ns = _evaluation_ns(name)
        print(f"        x{SPEEDUP_TARGET:.0f} leaves {budget_ns:.0f} ns a drone-step (design included); "
              f"one evaluation of one drone's law and plant costs {eval_ns:.0f} ns")
        print(f"        max |position hiform - solve_ivp| = {dpos.max():.3e} m "
              f"(drone {res.names[int(np.argmax(dpos.max(axis=0)))]}, "
              f"t = {res.t[int(np.argmax(dpos.max(axis=1)))]:.2f} s)")
        print(f"        KE_max hiform {ke_h:.4f} J, solve_ivp {ke_ref:.4f} J (diff {ke_h - ke_ref:+.2e});"
              f"  t_PE hiform {tpe_h:.4f} s, solve_ivp {tpe_ref:.4f} s (diff {tpe_h - tpe_ref:+.2e})")
        rows.append(Row(f"speed-up vs solve_ivp {name}", f"x{ratio:.1f}", f">= x{SPEEDUP_TARGET:.0f}",
                        ratio >= SPEEDUP_TARGET))
        rows.append(Row(f"max pos. diff vs solve_ivp {name}", f"{dpos.max():.2e} m"))
        rows.append(Row(f"x{SPEEDUP_TARGET:.0f} budget / one evaluation {name}",
                        f"{budget_ns:.0f} / {eval_ns:.0f} ns"))


def _one_throughput(name, formation, duration_s, record_every, threads):
    rss0 = peak_rss_mib()
    with CpuMeter() as cpu:
        res = hiform.simulate(formation, new_controller(name), "step", duration_s,
                              record_every=record_every, threads=threads)
    rss1 = peak_rss_mib()
    rec_bytes = array_bytes(res.x, res.u, res.setpoint, *res.aux.values())
    return res, cpu.wall, rss0, rss1, rec_bytes, cpu


def bench_throughput(rows, quick):
    """Section 3: drone-steps per second."""
    import numba

    section(f"4. drone-steps per second, trees of branching 10 (numba.get_num_threads() = "
            f"{numba.get_num_threads()}, threading layer chosen on first parallel call)")
    # (controller, drones, duration [s], record_every, threads)
    # threads=1 is the library's default for one formation; 2 splits its drones over both cores
    # (barriers at every stage: it pays only on an idle machine).
    if quick:
        cases = [("lqr-i", 1000, 5.0, 100, 1), ("lqr-i", 1000, 5.0, 100, 2),
                 ("lqr-i", 100_000, 0.5, 25, 1), ("lqr-i", 100_000, 0.5, 25, 2),
                 ("smc-pd", 1000, 1.0, 50, 1), ("smc-pd", 100_000, 0.05, 5, 1)]
    else:
        cases = [("lqr-i", 1000, 25.0, 250, 1), ("lqr-i", 1000, 25.0, 250, 2),
                 ("lqr-i", 100_000, 3.0, 100, 1), ("lqr-i", 100_000, 3.0, 100, 2),
                 ("smc-pd", 1000, 5.0, 100, 1), ("smc-pd", 1000, 5.0, 100, 2),
                 ("smc-pd", 100_000, 0.5, 25, 1)]
    forms = {}
    for n in sorted({c[1] for c in cases}):
        t0 = time.perf_counter()
        forms[n] = tree_formation(n, branching=10)
        print(f"tree_formation({n}, branching=10): {fmt_s(time.perf_counter() - t0)} "
              f"(not timed below), depth {forms[n].depth}")
    # warm-up of the threaded and the serial kernels for both controllers
    for name in CONTROLLER_NAMES:
        for th in (2, 1):
            hiform.simulate(forms[min(forms)], new_controller(name), "step", 0.02, threads=th)
    print(f"threading layer: {numba.threading_layer()}")
    for name, n, dur, rec_every, threads in cases:
        f = forms[n]
        _, setup, *_ = _one_throughput(name, f, DT_S, 1, threads)   # one output step ~ setup
        res, wall, rss0, rss1, rec_bytes, cpu = _one_throughput(name, f, dur, rec_every, threads)
        steps = int(round(dur / DT_S))
        rate = n * steps / wall
        rate_ex = n * (steps - 1) / max(wall - setup, 1e-9)
        th = f"{threads}{' (default)' if threads == 1 else ''}"
        used = len(thread_chunks(n, threads)) - 1  # the threads the formation was split over
        print(f"{name:7s} {n:>7d} drones x {steps:>5d} steps, threads={th} ({used} used): "
              f"{fmt_s(wall):>9s} -> {rate / 1e6:6.3f} M drone-steps/s "
              f"({rate_ex / 1e6:.3f} M excluding the setup of a 1-step run, {fmt_s(setup)}); "
              f"status {res.status.value}")
        print(f"        CPU during the run: {cpu}")
        print(f"        peak RSS (ru_maxrss) before {rss0:8.1f} MiB, after {rss1:8.1f} MiB "
              f"(+{rss1 - rss0:.1f}); record arrays {rec_bytes / 2**20:.1f} MiB "
              f"({len(res.t)} samples, record_every={rec_every})")
        target = THROUGHPUT_TARGET if name == "lqr-i" else None
        rows.append(Row(f"drone-steps/s {name} {n} drones threads={th}", f"{rate / 1e6:.3f} M",
                        f">= {THROUGHPUT_TARGET / 1e6:.0f} M" if target else "",
                        (rate >= target) if target else None))
        del res


def bench_monte_carlo(rows, n_samples, threads=None):
    """Section 4: Monte Carlo over masses."""
    section(f"5. Monte Carlo, paper step case, {n_samples} samples, masses U(0.8, 1.2) kg, "
            f"seed {SEED}, threads={'default' if threads is None else threads}")
    for name in CONTROLLER_NAMES:
        hiform.monte_carlo(None, new_controller(name), "step", 2, seed=SEED, duration_s=0.1,
                           threads=threads)
        with CpuMeter() as cpu:
            df = hiform.monte_carlo(None, new_controller(name), "step", n_samples, seed=SEED,
                                    mass_range_kg=(0.8, 1.2), threads=threads)
        wall = cpu.wall
        ok = int((df["status"] == "success").sum())
        print(f"{name:7s} {fmt_s(wall):>9s} total ({wall / n_samples * 1e3:.1f} ms/sample); "
              f"{ok}/{n_samples} success; mean KE_max {df['KE_max_J'].mean():.4f} J "
              f"(sd {df['KE_max_J'].std():.4f}), mean t_PE {df['t_PE_s'].mean():.4f} s "
              f"(sd {df['t_PE_s'].std():.4f}), min separation {df['min_separation_m'].min():.4f} m; "
              f"{cpu}")
        target = MC_TARGET_S[name] if n_samples == 1000 else None
        th = "" if threads is None else f" threads={threads}"
        rows.append(Row(f"Monte Carlo {n_samples} samples {name}{th}", fmt_s(wall),
                        f"< {MC_TARGET_S[name]:.0f} s" + ("" if target else " (at 1000)"),
                        (wall < target) if target else None))


def bench_accuracy(rows, step_results):
    """Section 5: accuracy kept."""
    section("3. accuracy kept")
    paper = table4("step")
    res = step_results["lqr-i"]
    ke, tpe = metrics.ke_max(res), metrics.t_pe(res)
    dke, dt = ke - paper["KE_max_lqr_int_J"], tpe - paper["t_PE_lqr_int_s"]
    print(f"LQR-I   KE_max {ke:.4f} J (paper {paper['KE_max_lqr_int_J']:.4f}, diff {dke:+.4f}); "
          f"t_PE {tpe:.4f} s (paper {paper['t_PE_lqr_int_s']:.4f}, diff {dt:+.4f})")
    rows.append(Row("LQR-I KE_max vs paper 40.3168 J", f"{dke:+.4f} J"))
    rows.append(Row("LQR-I t_PE vs paper 7.6156 s", f"{dt:+.5f} s"))
    res16 = step_results["smc-pd"]
    res32 = hiform.simulate(None, new_controller("smc-pd"), "step",
                            substeps=2 * res16.settings["substeps"])
    t16, t32 = metrics.t_pe(res16), metrics.t_pe(res32)
    k16, k32 = metrics.ke_max(res16), metrics.ke_max(res32)
    dpos = np.abs(res16.pos_w - res32.pos_w).max()
    print(f"SMC-PD  substeps {res16.settings['substeps']}: KE_max {k16:.4f} J, t_PE {t16:.5f} s; "
          f"substeps {res32.settings['substeps']}: KE_max {k32:.4f} J, t_PE {t32:.5f} s; "
          f"delta t_PE {t32 - t16:+.2e} s, "
          f"delta KE_max {k32 - k16:+.2e} J, max position delta {dpos:.2e} m "
          f"(paper {paper['KE_max_smc_pd_J']:.4f} J / {paper['t_PE_smc_pd_s']:.4f} s)")
    rows.append(Row(f"SMC-PD t_PE change, substeps {res16.settings['substeps']} -> "
                    f"{res32.settings['substeps']}", f"{t32 - t16:+.2e} s"))


def _run(cmd, **kw):
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    return time.perf_counter() - t0, p


def bench_cli(rows):
    """Section 6: a fresh `hiform run` and the import time."""
    section("6. fresh process: hiform run --controller lqr-i --reference step")
    exe = Path(sys.executable).with_name("hiform")
    base = [str(exe)] if exe.exists() else [sys.executable, "-c",
                                            "import sys; from hiform.cli import main; sys.exit(main())"]
    cmd = base + ["run", "--controller", "lqr-i", "--reference", "step", "--json"]
    with tempfile.TemporaryDirectory() as tmp:
        first, p1 = _run(cmd, cwd=tmp)
        second, p2 = _run(cmd, cwd=tmp)
        imp, _ = _run([sys.executable, "-c", "import hiform"], cwd=tmp)
        imp_sim, p3 = _run([sys.executable, "-c", "import hiform, hiform.simulation"], cwd=tmp)
        _, pt = _run([sys.executable, "-X", "importtime", "-c", "import hiform"], cwd=tmp)
    sim_wall = json.loads(p2.stdout)["wall_time_s"] if p2.returncode == 0 else float("nan")
    print(f"command: {' '.join(cmd)}")
    print(f"first run {fmt_s(first)} (exit {p1.returncode}), second run {fmt_s(second)} "
          f"(exit {p2.returncode}); inside the second: simulate() {fmt_s(sim_wall)}")
    print(f"python -c 'import hiform' alone: {fmt_s(imp)} (interpreter start included)")
    if p2.returncode != 0:
        print(p2.stderr[-2000:])
    rows.append(Row("fresh `hiform run` (2nd, cache warm)", fmt_s(second), f"< {CLI_TARGET_S:.0f} s",
                    second < CLI_TARGET_S))
    entries = []
    for line in pt.stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        self_us, cum_us, mod = line[len("import time:"):].split("|")
        entries.append((int(cum_us), int(self_us), mod.rstrip()))
    top_cum = sorted((e for e in entries if e[2].strip().count(".") == 0), reverse=True)[:10]
    top_self = sorted(entries, key=lambda e: e[1], reverse=True)[:10]
    print("python -X importtime -c 'import hiform': top-level packages by cumulative time")
    for cum, slf, mod in top_cum:
        print(f"    {cum / 1e3:8.1f} ms cumulative {slf / 1e3:7.1f} ms self  {mod.strip()}")
    print("  modules by self time")
    for cum, slf, mod in top_self:
        print(f"    {slf / 1e3:8.1f} ms self {cum / 1e3:8.1f} ms cumulative  {mod.strip()}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="smoke check: fewer repeats, shorter large runs, 100-sample Monte Carlo")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: "
                    "step,reference,throughput,mc,accuracy,cli (skipping step skips reference and "
                    "accuracy too)")
    ap.add_argument("--mc-threads", type=int, default=None,
                    help="threads of the Monte Carlo batches (default: the library's, i.e. all of "
                    "Numba's threads for its 1,000-drone batches); 1 avoids the threaded kernel "
                    "when another process holds a core")
    args = ap.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    t_all = time.perf_counter()
    print("hiform engine benchmarks (issue 4)" + (" -- QUICK" if args.quick else ""))
    for line in machine_header():
        print(line)
    rows: list[Row] = []
    if "step" in skip:
        print("(section 1 skipped, and with it 2 and 3, which compare with its runs)")
    else:
        step_results, step_medians = bench_step(rows, 3 if args.quick else 7)
        if "reference" not in skip:
            bench_reference(rows, step_results, step_medians, 1 if args.quick else 3)
        if "accuracy" not in skip:
            bench_accuracy(rows, step_results)
    if "throughput" not in skip:
        bench_throughput(rows, args.quick)
    if "mc" not in skip:
        bench_monte_carlo(rows, 100 if args.quick else 1000, args.mc_threads)
    if "cli" not in skip:
        bench_cli(rows)
    section(f"summary (total {fmt_s(time.perf_counter() - t_all)})")
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

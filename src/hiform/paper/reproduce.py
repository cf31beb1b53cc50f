"""The paper reproduction: every run of the paper, its metrics, the comparison and the report.

:func:`reproduce` (``hiform reproduce``) flies every controller on every reference in the
nominal case (:data:`RUNS`: the paper's step, 8 curve and spiral as flown, at 0.05 rad/s, and
Table 3's printed 2*pi*0.05 rad/s reading of the last two), every robustness case of Sec. VI on
the step, reruns each SMC-PD nominal run with the integration step halved (the convergence check
of :data:`CONVERGENCE_TOL_S`), and runs the SMC-PD calibration study of
:mod:`hiform.paper.smc_study` when that module is installed. It writes

* ``DIR/metrics.json``: every run's metrics and resolved settings, the comparison with the paper
  and the checks (schema in the README, section "The paper reproduction");
* ``DIR/report.md``: Tables 4-8 side by side with the paper, the two readings of Table 3, the
  robustness cases, the SMC-PD studies, the interpretation choices and errata, the figures;
* ``DIR/figures/*.png``: our Figs. 7-13.

Published numbers are only compared with (:mod:`hiform.report.tables`); no simulation or metric
reads them.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import hiform
from hiform.errors import ConfigError

__all__ = ["RunSpec", "RUNS", "STUDY_NAME", "run_names", "resolve_only", "CONVERGENCE_TOL_S",
           "SCHEMA_VERSION", "ROBUSTNESS_TOL_PCT", "reproduce", "analyse_robustness"]

SCHEMA_VERSION = 1
"""Version of the metrics.json layout (README, "The paper reproduction")."""

CONVERGENCE_TOL_S = 0.01
"""An SMC-PD figure counts when doubling the substeps moves t_PE by less than this [s]."""

ROBUSTNESS_TOL_PCT = 2.0
"""LQR-I must end within this percentage of its altitude setpoint in every robustness case."""

CONTROLLER_NAMES = ("lqr-i", "smc-pd")
NOMINAL_REFERENCES = ("step", "eight", "spiral", "eight-printed", "spiral-printed")
ROBUSTNESS_CASES = ("mass-mismatch", "thrust-gain", "disturbance")
FIGURE_OF_CASE = {"mass-mismatch": 11, "thrust-gain": 12, "disturbance": 13}
STUDY_NAME = "smc-study"


@dataclass(frozen=True)
class RunSpec:
    """One simulation of the reproduction: ``simulate(controller=, reference=, case=)``."""

    name: str
    controller: str
    reference: str
    case: str = "nominal"


def _build_runs() -> dict[str, RunSpec]:
    runs = {}
    for ctrl in CONTROLLER_NAMES:
        for ref in NOMINAL_REFERENCES:
            runs[f"{ctrl}/{ref}"] = RunSpec(f"{ctrl}/{ref}", ctrl, ref)
    for ctrl in CONTROLLER_NAMES:
        for case in ROBUSTNESS_CASES:
            runs[f"{ctrl}/step/{case}"] = RunSpec(f"{ctrl}/step/{case}", ctrl, "step", case)
    return runs


RUNS: dict[str, RunSpec] = _build_runs()
"""Every run by its name ``controller/reference[/case]`` (the names ``--only`` takes)."""


def run_names() -> list[str]:
    """Every name ``--only`` accepts: the runs of :data:`RUNS` and ``"smc-study"``."""
    return list(RUNS) + [STUDY_NAME]


def resolve_only(only) -> tuple[list[str], bool]:
    """The runs to do and whether to do the SMC study, from ``only`` (None: everything).

    Raises
    ------
    ConfigError
        For a name that is not in :func:`run_names`, listing the valid names.
    """
    if only is None:
        return list(RUNS), True
    if isinstance(only, str):
        only = [s.strip() for s in only.split(",") if s.strip()]
    only = list(only)
    unknown = [n for n in only if n not in RUNS and n != STUDY_NAME]
    if unknown:
        raise ConfigError(f"unknown run name(s) {', '.join(map(repr, unknown))}; "
                          f"valid: {', '.join(run_names())}")
    if not only:
        raise ConfigError(f"--only names no run; valid: {', '.join(run_names())}")
    return [n for n in RUNS if n in only], STUDY_NAME in only


# ============================================================================ jobs (workers)
def _smc_substeps() -> int:
    from hiform.simulation import DEFAULT_INTEGRATION

    return int(DEFAULT_INTEGRATION["smc-pd"][1])


def _run_metrics(res) -> dict[str, Any]:
    """Every metric of one run, JSON-ready."""
    from hiform import metrics

    out = metrics.to_json_metrics(res)
    if len(res.t) >= 2:
        info = metrics.stepinfo(res.t, metrics.potential_energy(res))
        out["pe_stepinfo"] = {k: (float(v) if np.isfinite(v) else None)
                              for k, v in asdict(info).items()}
    out["d_nom_m"] = metrics.nominal_distances(res)
    out["level_error_m"] = {str(k): v for k, v in metrics.level_error_stats(res).items()}
    cost = metrics.control_cost(res)
    out["cost"] = {
        "per_drone": {n: {"from_e": float(cost.from_e[i]), "from_x": float(cost.from_x[i]),
                          "from_u": float(cost.from_u[i]), "total": float(cost.total[i])}
                      for i, n in enumerate(res.names)},
        "per_level": {str(k): v for k, v in cost.per_level().items()},
        "swarm_total": cost.swarm_total(),
    }
    return out


def _do_job(job: tuple) -> tuple:
    """Run one job (in a worker process or inline); returns ``(kind, key, payload, wall_s)``."""
    kind, key = job[0], job[1]
    t0 = time.perf_counter()
    if kind == "run":
        from hiform.simulation import simulate

        spec = RUNS[key]
        res = simulate(controller=spec.controller, reference=spec.reference, case=spec.case)
        payload = (res, _run_metrics(res))
    elif kind == "convergence":
        from hiform import metrics
        from hiform.simulation import simulate

        spec = RUNS[key]
        sub = 2 * _smc_substeps()
        res = simulate(controller=spec.controller, reference=spec.reference, case=spec.case,
                       substeps=sub)
        ok = res.success and len(res.t) >= 2
        payload = {"substeps": sub, "status": res.status.value,
                   "t_PE_s": metrics.t_pe(res) if ok else None,
                   "KE_max_J": metrics.ke_max(res) if ok else None,
                   "d_min_m": metrics.min_distances(res) if ok else None}
    elif kind == "study":
        from hiform.paper import smc_study

        readings = [r for r in smc_study.READINGS if r["label"] == key]
        payload = smc_study.run_study(readings)
    else:  # pragma: no cover - internal
        raise ValueError(kind)
    return kind, key, payload, time.perf_counter() - t0


def _estimated_cost(job: tuple) -> float:
    """Rough wall time of a job [s], to start the longest first."""
    kind, key = job[0], job[1]
    if kind == "study":
        return 6.0
    spec = RUNS[key]
    from hiform.cases import get_case
    from hiform.references import get_reference

    duration = get_case(spec.case).default_duration_s or get_reference(spec.reference).default_duration_s
    per_s = 0.06 if spec.controller == "smc-pd" else 0.006
    return duration * per_s * (2.0 if kind == "convergence" else 1.0)


# ============================================================================ analysis
def analyse_robustness(res, nominal=None, *, onset_by_level_s=None) -> dict[str, Any]:
    """Altitude behaviour of one robustness run, per drone (Sec. VI-A/B).

    Parameters
    ----------
    res : SimResult
        The case's run.
    nominal : SimResult, optional
        The same controller's nominal step run, for the deficit below the nominal trajectory.
    onset_by_level_s : sequence of float, optional
        Disturbance onset per level (1, 2, ...) [s].

    Returns
    -------
    dict
        ``{"per_drone": {name: {...}}, "all_within_2pct": bool}``; per drone: ``level``,
        ``final_z_m``, ``setpoint_z_m`` (last sample), ``final_error_m``, ``final_error_pct``,
        ``within_2pct``, ``steady_error_m`` (mean of z - z_s over the last second),
        ``overshoot_m`` (max z above the final setpoint), ``deficit_vs_nominal_m`` (largest
        amount by which z stays below the nominal run's z over their common time span, None
        without ``nominal``) and, with onsets, ``drop_after_onset_m`` (largest fall below the
        setpoint after the drone's onset).
    """
    z = res.pos_w[:, :, 2]
    zs = res.setpoint[:, :, 2]
    last = res.t >= res.t[-1] - 1.0 + 1e-9
    per = {}
    for i, name in enumerate(res.names):
        lv = int(res.level[i])
        fz, sz = float(z[-1, i]), float(zs[-1, i])
        err = fz - sz
        pct = 100.0 * err / abs(sz) if sz != 0 else float("nan")
        rec = {"level": lv, "final_z_m": fz, "setpoint_z_m": sz, "final_error_m": err,
               "final_error_pct": pct, "within_2pct": bool(abs(pct) <= ROBUSTNESS_TOL_PCT),
               "steady_error_m": float(np.mean(z[last, i] - zs[last, i])),
               "overshoot_m": float(np.max(z[:, i]) - sz), "deficit_vs_nominal_m": None}
        if nominal is not None:
            k = min(len(nominal.t), len(res.t))
            rec["deficit_vs_nominal_m"] = float(np.max(nominal.pos_w[:k, i, 2] - z[:k, i]))
        if onset_by_level_s:
            t0 = float(onset_by_level_s[min(lv, len(onset_by_level_s)) - 1])
            after = res.t >= t0
            rec["onset_s"] = t0
            rec["drop_after_onset_m"] = (float(-np.min(z[after, i] - zs[after, i]))
                                         if after.any() else None)
        per[name] = rec
    return {"per_drone": per, "all_within_2pct": all(r["within_2pct"] for r in per.values())}


def _comparisons(runs: dict[str, dict]) -> dict[str, Any]:
    """Tables 4-8 and the Table 3 readings, from our runs' metrics."""
    from hiform.report import tables as tb

    def m(ctrl, ref):
        r = runs.get(f"{ctrl}/{ref}")
        return r["metrics"] if r and r["status"] == "success" else None

    t4_in = {ref: {ctrl: m(ctrl, ref) for ctrl in CONTROLLER_NAMES if m(ctrl, ref)}
             for ref in tb.PAPER_REFERENCES}
    out: dict[str, Any] = {"table4": tb.table4_comparison(t4_in)}
    dist, summary = {}, {}
    for ref, key in (("step", "table5"), ("eight", "table6"), ("spiral", "table7")):
        any_m = next((m(c, ref) for c in CONTROLLER_NAMES if m(c, ref)), None)
        table = tb.distance_comparison(
            ref, any_m["d_nom_m"] if any_m else None,
            {c: (m(c, ref) or {}).get("d_min_m") for c in CONTROLLER_NAMES})
        dist[key] = table
        summary[ref] = {c: tb.distance_summary(table, c) for c in CONTROLLER_NAMES}
    out.update(dist)
    out["distance_summary"] = summary

    def per_level(ctrl, ref):
        mm = m(ctrl, ref)
        return {int(k): v for k, v in mm["cost"]["per_level"].items()} if mm else None

    out["table8"] = tb.cost_comparison({ref: {c: per_level(c, ref) for c in CONTROLLER_NAMES}
                                        for ref in tb.PAPER_REFERENCES})
    out["table8_totals"] = tb.cost_totals_comparison(
        {ref: {c: (m(c, ref) or {}).get("cost", {}).get("swarm_total") for c in CONTROLLER_NAMES}
         for ref in tb.PAPER_REFERENCES})

    readings = {}
    for base in ("eight", "spiral"):
        readings[base] = {}
        for variant in (base, f"{base}-printed"):
            rec = {}
            for ctrl in CONTROLLER_NAMES:
                mm = m(ctrl, variant)
                if mm is None:
                    rec[ctrl] = None
                    continue
                t4 = tb.table4_comparison({base: {ctrl: mm}})[base]
                key = "lqr_int" if ctrl == "lqr-i" else "smc_pd"
                table = tb.distance_comparison(base, None, {ctrl: mm["d_min_m"]})
                rec[ctrl] = {"KE_max_J": t4[f"KE_max_{key}_J"], "t_PE_s": t4[f"t_PE_{key}_s"],
                             "d_min": tb.distance_summary(table, ctrl)}
            readings[base][variant] = rec
        readings[base]["matches"] = _which_reading(readings[base], base)
    out["readings"] = readings
    return out


def _which_reading(rec: dict, base: str) -> str | None:
    """The variant whose LQR-I numbers (KE_max, t_PE, d_min) lie closest to the paper's."""
    scores = {}
    for variant in (base, f"{base}-printed"):
        r = rec.get(variant, {}).get("lqr-i")
        if not r or r["d_min"] is None or r["KE_max_J"]["dev"] is None:
            continue
        scores[variant] = (abs(r["KE_max_J"]["dev"]) + abs(r["t_PE_s"]["dev"])
                           + r["d_min"]["mean_abs_dev_m"])
    return min(scores, key=scores.get) if len(scores) == 2 else None


def _checks(data: dict) -> list[dict]:
    """The issue's acceptance criteria, evaluated on our numbers."""
    checks = []
    t4 = data["comparison"]["table4"]
    for ref in ("step", "eight", "spiral"):
        ke, tp = t4[ref]["KE_max_lqr_int_J"], t4[ref]["t_PE_lqr_int_s"]
        if ke["dev"] is None or tp["dev"] is None:
            continue
        checks.append({"name": f"Table 4 LQR-I {ref}: KE_max within 0.001 J and t_PE within 0.001 s",
                       "passed": abs(ke["dev"]) <= 0.001 and abs(tp["dev"]) <= 0.001,
                       "detail": f"dKE_max = {ke['dev']:+.5f} J, dt_PE = {tp['dev']:+.5f} s"})
    for ref, s in data["comparison"]["distance_summary"].items():
        lq = s.get("lqr-i")
        if lq:
            checks.append({"name": f"d_min LQR-I {ref}: every reliable pair within 0.0005 m",
                           "passed": lq["worst_abs_dev_m"] <= 0.0005,
                           "detail": f"worst {lq['worst_abs_dev_m']:.5f} m ({lq['worst_pair']}); "
                                     f"{lq['n_within_0.0005_m']}/{lq['n_pairs']} within"})
    for name, run in data["runs"].items():
        conv = run.get("convergence")
        if conv and conv.get("delta_t_PE_s") is not None:
            checks.append({"name": f"{name}: t_PE moves < {CONVERGENCE_TOL_S} s when the step is halved",
                           "passed": conv["converged"],
                           "detail": f"substeps {conv['substeps']} -> {conv['substeps_doubled']}: "
                                     f"dt_PE = {conv['delta_t_PE_s']:+.5f} s"})
        rob = run.get("robustness")
        if rob and run["controller"] == "lqr-i":
            worst = max(abs(r["final_error_pct"]) for r in rob["per_drone"].values())
            checks.append({"name": f"{name}: every drone ends within {ROBUSTNESS_TOL_PCT:g} % of its "
                                   "altitude setpoint",
                           "passed": rob["all_within_2pct"],
                           "detail": f"worst final altitude error {worst:.4f} %"})
    return checks


# ============================================================================ figures
def _figures(results: dict, fig_dir: Path, data: dict) -> list[dict]:
    """Draw every figure the runs allow; returns ``[{"file", "caption"}]``."""
    from hiform.cases import get_case
    from hiform.report import figures as F

    F.use_agg()
    made = []

    def add(fig, fname, caption):
        F.save(fig, fig_dir / fname)
        made.append({"file": f"figures/{fname}", "caption": caption})

    def by_ctrl(ref, case="nominal"):
        suffix = "" if case == "nominal" else f"/{case}"
        return {c: results.get(f"{c}/{ref}{suffix}") for c in CONTROLLER_NAMES
                if results.get(f"{c}/{ref}{suffix}") is not None}

    for ref in NOMINAL_REFERENCES:
        runs = by_ctrl(ref)
        if runs:
            how = " (Table 3 as printed, 2*pi*0.05 rad/s)" if ref.endswith("-printed") else ""
            add(F.fig_tracking_3d(runs, ref), f"fig07_tracking_3d_{ref}.png",
                f"Fig. 7, {ref}{how}: 3-D paths of the ten drones (o start, x end, dashed: the "
                "leader's reference), one panel per controller. Axes x, -y, z in m: the paper's "
                "world frame is left-handed, so y is drawn negated to avoid a mirrored picture.")
    errors = {ref: {c: data["runs"][f"{c}/{ref}"]["metrics"]["mean_error_m"]
                    for c in CONTROLLER_NAMES if f"{c}/{ref}" in results}
              for ref in ("step", "eight", "spiral")}
    errors = {r: e for r, e in errors.items() if e}
    if errors:
        add(F.fig_mean_error(errors), "fig08_mean_error.png",
            "Fig. 8: mean Euclidean distance of each drone from its own setpoint [m] over the run, "
            "both controllers, per reference (the arithmetic mean of the 0.01 s samples).")
    step = by_ctrl("step")
    if step:
        add(F.fig_step_controls(step), "fig09_step_controls.png",
            "Fig. 9(a)-(e): commanded thrust T [N] and torques Mx, My, Mz [N m] of every drone, "
            "step reference, first 10 s (drones of one level overlap: identical dynamics).")
        add(F.fig_step_positions(step), "fig09_step_positions.png",
            "Fig. 9(f)-(h): x, y, z [m] of every drone (solid) and its setpoint (dashed: leader's "
            "position plus offset), step reference.")
        if "smc-pd" in step:
            add(F.fig_sliding_surfaces(step["smc-pd"]), "fig09_step_sliding_surfaces.png",
                "Fig. 9(i)-(l): SMC-PD sliding variables s_T [m/s], s_Mx, s_My, s_Mz [rad/s] of "
                "every drone, step reference, first 10 s.")
    energy = {ref: by_ctrl(ref) for ref in ("step", "eight", "spiral") if by_ctrl(ref)}
    if energy:
        add(F.fig_energies(energy), "fig10_energy.png",
            "Fig. 10: total kinetic energy KE [J] (top, dot at KE_max) and potential energy PE [J] "
            "(bottom, dotted line at t_PE, the 2 % settling time) of the swarm, both controllers, "
            "first 30 s of each reference.")
    for case in ROBUSTNESS_CASES:
        runs = by_ctrl("step", case)
        if runs:
            c = get_case(case)
            onsets = (dict(enumerate(c.disturbance_onset_by_level_s, start=1))
                      if c.disturbance_onset_by_level_s else None)
            add(F.fig_robustness(runs, case, nominal=step or None, onsets_s=onsets),
                f"fig{FIGURE_OF_CASE[case]}_{case}.png",
                f"Fig. {FIGURE_OF_CASE[case]}, {case}: x, y, z [m] of every drone (wide grey: the "
                "nominal case) and the altitude error z - z_s [m], step reference, per controller"
                + ("; bottom: the altitude error in mm around the -1 N thrust steps (dotted "
                   "lines, levels 1-4)." if onsets else ".")
                + " Drones of one level fly identical dynamics, so their curves overlap.")
    return made


# ============================================================================ driver
def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "value"):
        return obj.value
    return str(obj)


def _clean(obj):
    """Non-finite floats to None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def reproduce(out_dir: str | Path = "hiform-report", *, only=None, progress: bool = False,
              jobs: int | None = None) -> Path:
    """Run the paper's study and write ``report.md``, ``metrics.json`` and ``figures/``.

    Parameters
    ----------
    out_dir : path
        Report directory (created).
    only : iterable of str or str, optional
        Names of :func:`run_names` to do (default: all). The SMC-PD convergence rerun belongs to
        each SMC-PD nominal run.
    progress : bool
        Show a progress bar on stderr and print the total time.
    jobs : int, optional
        Worker processes (default: up to 2, at most the CPUs; 1 runs everything in this process).

    Returns
    -------
    Path
        The written ``report.md``.

    Raises
    ------
    ConfigError
        For unknown names in ``only``.
    """
    from tqdm import tqdm

    from hiform.report.markdown import render_report

    wall0 = time.perf_counter()
    names, do_study = resolve_only(only)
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)

    job_list: list[tuple] = [("run", n) for n in names]
    job_list += [("convergence", n) for n in names
                 if RUNS[n].controller == "smc-pd" and RUNS[n].case == "nominal"]
    study: dict[str, Any] = {"requested": do_study, "available": False, "rows": []}
    if do_study:
        from hiform.paper import smc_study

        study.update(available=True, default_reading=smc_study.DEFAULT_READING,
                     readings=[{"label": r["label"], "description": r.get("description", ""),
                                "settings": r.get("settings", {})} for r in smc_study.READINGS])
        job_list += [("study", r["label"]) for r in smc_study.READINGS]
    job_list.sort(key=_estimated_cost, reverse=True)

    if jobs is None:
        jobs = min(2, os.cpu_count() or 1)
    jobs = max(1, min(int(jobs), len(job_list) or 1))
    results: dict[str, Any] = {}
    run_data: dict[str, dict] = {}
    conv: dict[str, dict] = {}
    study_rows: dict[str, list] = {}
    job_wall: dict[str, float] = {}
    bar = tqdm(total=len(job_list), desc="hiform reproduce", unit="job", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)

    def collect(done):
        kind, key, payload, wall = done
        job_wall[f"{kind}:{key}"] = wall
        if kind == "run":
            res, met = payload
            results[key] = res
            spec = RUNS[key]
            run_data[key] = {"controller": spec.controller, "reference": spec.reference,
                             "case": spec.case, "status": res.status.value,
                             "message": res.message, "settings": res.settings, "metrics": met}
        elif kind == "convergence":
            conv[key] = payload
        else:
            study_rows[key] = payload
        bar.set_postfix_str(f"{kind} {key} ({wall:.1f} s)")
        bar.update(1)

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        if jobs == 1:
            for job in job_list:
                collect(_do_job(job))
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
                futures = [ex.submit(_do_job, job) for job in job_list]
                for fut in as_completed(futures):
                    collect(fut.result())
    finally:
        bar.close()

    # Convergence and robustness, attached to their runs.
    for key, c in conv.items():
        base = run_data.get(key)
        if base is None:
            continue
        t1, t2 = base["metrics"].get("t_PE_s"), c.get("t_PE_s")
        ke1, ke2 = base["metrics"].get("KE_max_J"), c.get("KE_max_J")
        dd = None
        if c.get("d_min_m") and base["metrics"].get("d_min_m"):
            dd = max(abs(c["d_min_m"][p] - v) for p, v in base["metrics"]["d_min_m"].items())
        delta = None if t1 is None or t2 is None else t2 - t1
        base["convergence"] = {
            "substeps": base["settings"]["substeps"], "substeps_doubled": c["substeps"],
            "status_doubled": c["status"], "t_PE_s": t1, "t_PE_doubled_s": t2,
            "delta_t_PE_s": delta,
            "delta_KE_max_J": None if ke1 is None or ke2 is None else ke2 - ke1,
            "max_delta_d_min_m": dd, "tolerance_s": CONVERGENCE_TOL_S,
            "converged": bool(delta is not None and abs(delta) < CONVERGENCE_TOL_S)}
    from hiform.cases import get_case

    for key, rd in run_data.items():
        if rd["case"] == "nominal":
            continue
        c = get_case(rd["case"])
        nominal = results.get(f"{rd['controller']}/step")
        rd["robustness"] = analyse_robustness(results[key], nominal,
                                              onset_by_level_s=c.disturbance_onset_by_level_s)
        rd["robustness"]["compared_with_nominal"] = nominal is not None

    if study["available"]:
        for r in study["readings"]:
            study["rows"].extend(study_rows.get(r["label"], []))

    data: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "hiform_version": hiform.__version__,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "command": {"out_dir": str(out_dir), "only": None if only is None else list(names)
                    + ([STUDY_NAME] if do_study else []), "jobs": jobs},
        "runs": {n: run_data[n] for n in names if n in run_data},
        "smc_study": study,
        "job_wall_time_s": job_wall,
    }
    data["comparison"] = _comparisons(data["runs"])
    data["checks"] = _checks(data)
    if progress:
        print("hiform reproduce: drawing figures", file=sys.stderr)
    data["figures"] = _figures(results, fig_dir, data)
    data["total_wall_time_s"] = time.perf_counter() - wall0
    data = _clean(json.loads(json.dumps(data, default=_json_default)))
    (out_dir / "metrics.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    report = out_dir / "report.md"
    report.write_text(render_report(data))
    if progress:
        n_pass = sum(c["passed"] for c in data["checks"])
        print(f"hiform reproduce: {len(data['runs'])} runs, {len(job_list)} jobs on {jobs} "
              f"process(es), {n_pass}/{len(data['checks'])} checks passed, total time "
              f"{data['total_wall_time_s']:.1f} s", file=sys.stderr)
    return report

"""Aggregation of the reproduction's job outcomes into the metrics.json document.

From the outcomes of :mod:`hiform.paper.jobs` this module builds every run's record
(:func:`run_record`), attaches the step-halving check (:func:`convergence_record`) and the
robustness analysis (:func:`analyse_robustness`) to their runs, collects the SMC-PD study
(:func:`study_section`), compares everything with the paper (:func:`compare_with_paper`, via
:mod:`hiform.report.tables`) and evaluates the acceptance checks (:func:`evaluate_checks`).
:func:`to_strict_json` makes the document strict JSON. Nothing here simulates or renders.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np

from hiform.control import CONTROLLERS
from hiform.paper.convergence import CONVERGENCE_TOL_S, t_pe_converged
from hiform.paper.plan import ROBUSTNESS_REFERENCE, run_name
from hiform.paper.published import DISTANCE_TABLE_NUMBER

__all__ = ["ROBUSTNESS_TOL_PCT", "TABLE4_TOL_J", "TABLE4_TOL_S", "run_record",
           "convergence_record", "analyse_robustness", "robustness_record", "study_section",
           "compare_with_paper", "which_reading", "evaluate_checks", "to_strict_json"]

ROBUSTNESS_TOL_PCT = 2.0
"""LQR-I must end within this percentage of its altitude setpoint in every robustness case."""

TABLE4_TOL_J = 0.001
"""LQR-I's KE_max must match Table 4 within this [J] (the paper prints 4 decimals)."""

TABLE4_TOL_S = 0.001
"""LQR-I's t_PE must match Table 4 within this [s]."""


# ============================================================================ runs
def run_record(spec, res, run_metrics: dict[str, Any]) -> dict[str, Any]:
    """A run's entry of ``runs`` in metrics.json: what was flown, its status, settings, metrics."""
    return {"controller": spec.controller, "reference": spec.reference, "case": spec.case,
            "status": res.status.value, "message": res.message, "settings": res.settings,
            "metrics": run_metrics}


def convergence_record(run: dict[str, Any], rerun: dict[str, Any]) -> dict[str, Any]:
    """The step-halving check of one run (its ``convergence`` entry).

    Parameters
    ----------
    run : dict
        The run's record (:func:`run_record`).
    rerun : dict
        The payload of its step-halving job (:mod:`hiform.paper.jobs`).

    Returns
    -------
    dict
        Substeps and t_PE of both, the changes of t_PE, KE_max and of the largest d_min,
        ``tolerance_s`` (:data:`~hiform.paper.convergence.CONVERGENCE_TOL_S`) and ``converged``.
    """
    met = run["metrics"]
    t1, t2 = met.get("t_PE_s"), rerun.get("t_PE_s")
    ke1, ke2 = met.get("KE_max_J"), rerun.get("KE_max_J")
    dd = None
    if rerun.get("d_min_m") and met.get("d_min_m"):
        dd = max(abs(rerun["d_min_m"][p] - v) for p, v in met["d_min_m"].items())
    delta = None if t1 is None or t2 is None else t2 - t1
    return {
        "substeps": run["settings"]["substeps"], "substeps_doubled": rerun["substeps"],
        "status_doubled": rerun["status"], "t_PE_s": t1, "t_PE_doubled_s": t2,
        "delta_t_PE_s": delta,
        "delta_KE_max_J": None if ke1 is None or ke2 is None else ke2 - ke1,
        "max_delta_d_min_m": dd, "tolerance_s": CONVERGENCE_TOL_S,
        "converged": delta is not None and t_pe_converged(t1, t2)}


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
        ``within_2pct`` (within :data:`ROBUSTNESS_TOL_PCT`), ``steady_error_m`` (mean of
        z - z_s over the last second), ``overshoot_m`` (max z above the final setpoint),
        ``deficit_vs_nominal_m`` (largest amount by which z stays below the nominal run's z over
        their common time span, None without ``nominal``) and, with onsets,
        ``drop_after_onset_m`` (largest fall below the setpoint after the drone's onset).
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


def robustness_record(run: dict[str, Any], results: Mapping[str, Any], name: str) -> dict[str, Any]:
    """The ``robustness`` entry of a robustness run: :func:`analyse_robustness` against the same
    controller's nominal step run when it was flown (``compared_with_nominal``)."""
    from hiform.cases import get_case

    nominal = results.get(run_name(run["controller"], ROBUSTNESS_REFERENCE))
    rob = analyse_robustness(results[name], nominal,
                             onset_by_level_s=get_case(run["case"]).disturbance_onset_by_level_s)
    rob["compared_with_nominal"] = nominal is not None
    return rob


def study_section(requested: bool, rows_by_label: Mapping[str, list] | None = None
                  ) -> dict[str, Any]:
    """The ``smc_study`` entry: whether requested, the readings and their rows in reading order."""
    study: dict[str, Any] = {"requested": requested, "available": False, "rows": []}
    if requested:
        from hiform.paper import smc_study

        study.update(available=True, default_reading=smc_study.DEFAULT_READING,
                     readings=[{"label": r["label"], "description": r.get("description", ""),
                                "settings": r.get("settings", {})} for r in smc_study.READINGS])
        for r in study["readings"]:
            study["rows"].extend((rows_by_label or {}).get(r["label"], []))
    return study


# ============================================================================ the paper
def _metrics_of(runs: Mapping[str, dict], controller: str, reference: str) -> dict | None:
    """A successful nominal run's metrics, or None."""
    r = runs.get(run_name(controller, reference))
    return r["metrics"] if r and r["status"] == "success" else None


def _distance_tables(runs: Mapping[str, dict], controllers=CONTROLLERS,
                     references=tuple(DISTANCE_TABLE_NUMBER), published_values: bool = True
                     ) -> tuple[dict, dict]:
    from hiform.report import tables as tb

    tables, summary = {}, {}
    for ref in references:
        mets = {c: _metrics_of(runs, c, ref) for c in controllers}
        any_m = next((m for m in mets.values() if m), None)
        table = tb.distance_comparison(ref, any_m["d_nom_m"] if any_m else None,
                                       {c: (m or {}).get("d_min_m") for c, m in mets.items()},
                                       controllers=controllers, published_values=published_values)
        tables[f"table{DISTANCE_TABLE_NUMBER[ref]}"] = table
        summary[ref] = {c: tb.distance_summary(table, c) for c in controllers}
    return tables, summary


def _cost_tables(runs: Mapping[str, dict], controllers=CONTROLLERS, references=None,
                 levels=None, published_values: bool = True) -> tuple[dict, dict]:
    from hiform.report import tables as tb

    references = tb.PAPER_REFERENCES if references is None else references

    def per_level(ctrl, ref):
        mm = _metrics_of(runs, ctrl, ref)
        return {int(k): v for k, v in mm["cost"]["per_level"].items()} if mm else None

    table8 = tb.cost_comparison({ref: {c: per_level(c, ref) for c in controllers}
                                 for ref in references}, controllers=controllers,
                                references=references, levels=levels,
                                published_values=published_values)
    totals = tb.cost_totals_comparison(
        {ref: {c: (_metrics_of(runs, c, ref) or {}).get("cost", {}).get("swarm_total")
               for c in controllers}
         for ref in references}, controllers=controllers, references=references,
        published_values=published_values)
    return table8, totals


def _table3_readings(runs: Mapping[str, dict]) -> dict[str, dict]:
    """Each curve flown at 0.05 rad/s and as Table 3 prints it, against Table 4 and Tables 6-7."""
    from hiform.report import tables as tb

    readings: dict[str, dict] = {}
    for base in ("eight", "spiral"):
        readings[base] = {}
        for variant in (base, f"{base}-printed"):
            rec = {}
            for ctrl in CONTROLLERS:
                mm = _metrics_of(runs, ctrl, variant)
                if mm is None:
                    rec[ctrl] = None
                    continue
                t4 = tb.table4_comparison({base: {ctrl: mm}})[base]
                table = tb.distance_comparison(base, None, {ctrl: mm["d_min_m"]})
                rec[ctrl] = {"KE_max_J": t4[tb.table4_key(ctrl, "KE_max_J")],
                             "t_PE_s": t4[tb.table4_key(ctrl, "t_PE_s")],
                             "d_min": tb.distance_summary(table, ctrl)}
            readings[base][variant] = rec
        readings[base]["matches"] = which_reading(readings[base], base)
    return readings


def compare_with_paper(runs: Mapping[str, dict], *, controllers=CONTROLLERS, references=None,
                       published_values: bool = True, levels: dict[int, str] | None = None,
                       readings: bool = True) -> dict[str, Any]:
    """The ``comparison`` entry: Tables 4-8 and the two readings of Table 3, from our runs' metrics.

    Parameters
    ----------
    runs : mapping
        The ``runs`` entry of the document (:func:`run_record` by run name).
    controllers : sequence of str
        The tables' columns (default the paper's two; ``hiform compare``: its controllers).
    references : sequence of str, optional
        Paper references to tabulate (default all three).
    published_values : bool
        The paper's values beside the paper's controllers (False: another formation).
    levels : dict, optional
        Table 8's column group of each level (:func:`hiform.report.tables.level_labels`).
    readings : bool
        Whether to compare the two readings of Table 3 (the reproduction's; else ``{}``).
    """
    from hiform.report import tables as tb

    references = tb.PAPER_REFERENCES if references is None else tuple(references)
    t4_in = {ref: {c: _metrics_of(runs, c, ref) for c in controllers if _metrics_of(runs, c, ref)}
             for ref in references}
    out: dict[str, Any] = {"table4": tb.table4_comparison(
        t4_in, controllers=controllers, references=references, published_values=published_values)}
    distances, summary = _distance_tables(runs, controllers, references, published_values)
    out.update(distances)
    out["distance_summary"] = summary
    out["table8"], out["table8_totals"] = _cost_tables(runs, controllers, references, levels,
                                                       published_values)
    out["readings"] = _table3_readings(runs) if readings else {}
    return out


def which_reading(rec: dict, base: str) -> str | None:
    """The variant whose LQR-I numbers (KE_max, t_PE, d_min) lie closest to the paper's."""
    scores = {}
    for variant in (base, f"{base}-printed"):
        r = rec.get(variant, {}).get("lqr-i")
        if not r or r["d_min"] is None or r["KE_max_J"]["dev"] is None:
            continue
        scores[variant] = (abs(r["KE_max_J"]["dev"]) + abs(r["t_PE_s"]["dev"])
                           + r["d_min"]["mean_abs_dev_m"])
    return min(scores, key=scores.get) if len(scores) == 2 else None


# ============================================================================ checks
def _table4_checks(t4: dict) -> list[dict]:
    from hiform.report.tables import PAPER_REFERENCES, table4_key

    checks = []
    for ref in PAPER_REFERENCES:
        row = t4.get(ref) or {}
        ke, tp = row.get(table4_key("lqr-i", "KE_max_J")), row.get(table4_key("lqr-i", "t_PE_s"))
        if ke is None or tp is None or ke["dev"] is None or tp["dev"] is None:
            continue
        checks.append({"name": f"Table 4 LQR-I {ref}: KE_max within {TABLE4_TOL_J:g} J and t_PE "
                               f"within {TABLE4_TOL_S:g} s",
                       "passed": abs(ke["dev"]) <= TABLE4_TOL_J and abs(tp["dev"]) <= TABLE4_TOL_S,
                       "detail": f"dKE_max = {ke['dev']:+.5f} J, dt_PE = {tp['dev']:+.5f} s"})
    return checks


def _distance_checks(distance_summary: dict) -> list[dict]:
    from hiform.report.tables import DISTANCE_MATCH_TOL_M, N_WITHIN_KEY

    checks = []
    for ref, s in distance_summary.items():
        lq = s.get("lqr-i")
        if lq:
            checks.append({"name": f"d_min LQR-I {ref}: every reliable pair within "
                                   f"{DISTANCE_MATCH_TOL_M:g} m",
                           "passed": lq["worst_abs_dev_m"] <= DISTANCE_MATCH_TOL_M,
                           "detail": f"worst {lq['worst_abs_dev_m']:.5f} m ({lq['worst_pair']}); "
                                     f"{lq[N_WITHIN_KEY]}/{lq['n_pairs']} within"})
    return checks


def _run_checks(name: str, run: dict) -> list[dict]:
    checks = []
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


def evaluate_checks(data: dict) -> list[dict]:
    """The acceptance criteria of the reproduction, evaluated on our numbers.

    LQR-I, whose gains come from the paper's Q and R, must meet Table 4 (:data:`TABLE4_TOL_J`,
    :data:`TABLE4_TOL_S`) and every reliable pair of Tables 5-7
    (:data:`hiform.report.tables.DISTANCE_MATCH_TOL_M`) and end every robustness case within
    :data:`ROBUSTNESS_TOL_PCT` of its altitude setpoint; every step-halving check must pass.
    """
    checks = _table4_checks(data["comparison"]["table4"])
    checks += _distance_checks(data["comparison"]["distance_summary"])
    for name, run in data["runs"].items():
        checks += _run_checks(name, run)
    return checks


# ============================================================================ JSON
def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "value"):
        return obj.value
    return str(obj)


def _finite_or_none(obj):
    """Non-finite floats to None (strict JSON), NumPy scalars to Python ones, recursively."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def to_strict_json(data: dict) -> dict:
    """The document as it reads back from metrics.json: JSON types only, non-finite floats None.

    NumPy arrays become lists, NumPy scalars Python numbers and enums their values (the same
    round trip through :func:`json.dumps` that writing the file makes).
    """
    return _finite_or_none(json.loads(json.dumps(data, default=_json_default)))

"""SMC-PD reproduction study: the readings of Sec. IV-A / Appendix A tried against Table 4 and 5.

The paper does not publish the switching gains :math:`K_\\alpha` (Appendix A gives only lower
bounds) and leaves open how the z PD output enters the thrust law (see docs/paper-notes.md,
"SMC-PD unknowns and hiform's calibration", and :mod:`hiform.control.smc_pd`). This module lists every reading tried
(:data:`READINGS`), the search used to calibrate the one free thrust gain of each
(:func:`calibrate_k_t`, bisection of :math:`K_T` on the step run's :math:`KE_{max}`), and
:func:`run_study`, which simulates each reading on the step reference and compares it with
Table 4's step row and Table 5's SMC column.

The calibrated :math:`K_T` factors in :data:`READINGS` are plain numbers: they are our
calibration (target: Table 4's step :math:`KE_{max}` = 54.0619 J), not the paper's. Published
values are only compared with; :func:`calibrate_k_t` takes its target as an argument, and no
simulation reads a published number.

Findings (RK4, 16 substeps at the time of the study, converged): with K_T and c_T calibrated,
the "rate" reading with the lead in series (the default) meets Table 4's step row (54.05 J, 4.020 s)
and Table 7's SMC column
(spiral, worst 0.001 m), Table 6 to 0.12 m worst / 0.018 m mean, Table 5 to 0.40 / 0.098 m. No
reading brings Table 5 or the eight/spiral KE_max (ours 45.6 / 44.5 J, paper 55.4 / 55.5 J) close:
in the paper the step's horizontal move adds nothing to KE_max (its step value is below its
eight/spiral values), in ours it adds about 10 J at the climb's peak.

Convergence: a figure counts only where halving the integration step (twice the default substeps
per 0.01 s output step) moves :math:`t_{PE}` by less than
:data:`~hiform.paper.convergence.CONVERGENCE_TOL_S` (``converged``, :mod:`hiform.paper.convergence`).
"""

from __future__ import annotations

import math
from typing import Callable, Iterable

import numpy as np

from hiform import metrics
from hiform.control.smc_pd import SmcPd
from hiform.paper import published
from hiform.paper.convergence import CONVERGENCE_TOL_S, halved_step_substeps, t_pe_converged

__all__ = ["READINGS", "DEFAULT_READING", "reading", "calibrate_k_t", "distance_deviations", "evaluate",
           "run_study", "table_residuals",
           "CONVERGENCE_TOL_S"]

_APPENDIX_C = (0.25, 4.0, 8.0, 0.5)

# K_T factors below (first entry of k_factors) are OUR calibration by calibrate_k_t (target
# KE_max = 54.0619 J on the step run, RK4 with 4 substeps), rounded to 4 significant digits;
# K_M factors 3 x Appendix A's bounds (1 x the bounds diverges in every reading, see
# "appendix-bounds"). None of these gains is published.
READINGS: list[dict] = [
    {"label": "appendix-bounds",
     "description": "Appendix A as printed: c = (0.25, 4, 8, 0.5), every K_alpha at its lower bound "
                    "(eta = 1 in Eq. 27); PD_z as climb-rate demand",
     "settings": dict(c=_APPENDIX_C, k_factors=(1.0, 1.0, 1.0, 1.0), thrust_mode="rate",
                      lead_mode="p-path", d_mode="error")},
    {"label": "appendix-c-rate-ppath",
     "description": "Appendix A's c, s_T = zdot - PD_z, lead on the P path, K_T calibrated",
     "settings": dict(c=_APPENDIX_C, k_factors=(1.269, 3.0, 3.0, 3.0), thrust_mode="rate",
                      lead_mode="p-path", d_mode="error")},
    {"label": "appendix-c-rate-series",
     "description": "Appendix A's c, s_T = zdot - PD_z, lead in series with the PD (Eq. 19's "
                    "text), K_T calibrated",
     "settings": dict(c=_APPENDIX_C, k_factors=(1.439, 3.0, 3.0, 3.0), thrust_mode="rate",
                      lead_mode="series", d_mode="error")},
    {"label": "appendix-c-pd-error-linear",
     "description": "Appendix A's c, e_T = -PD_z, saturation never clipped (linear boundary "
                    "layer), K_T calibrated",
     "settings": dict(c=_APPENDIX_C, k_factors=(1.469, 3.0, 3.0, 3.0), thrust_mode="pd-error",
                      lead_mode="p-path", d_mode="error", sat_mode="linear")},
    {"label": "error-cT4",
     "description": "s_T = c_T (z - z_s) + (zdot - zdot_s), PD_z unused, c_T = 4, K_T calibrated",
     "settings": dict(c=(4.0, 4.0, 8.0, 0.5), k_factors=(11.14, 3.0, 3.0, 3.0),
                      thrust_mode="error", lead_mode="p-path", d_mode="error")},
    {"label": "pd-error-cT4",
     "description": "e_T = -PD_z (s_T = -c_T PD_z + zdot), c_T = 4, K_T calibrated",
     "settings": dict(c=(4.0, 4.0, 8.0, 0.5), k_factors=(11.15, 3.0, 3.0, 3.0),
                      thrust_mode="pd-error", lead_mode="p-path", d_mode="error")},
    {"label": "rate-cT4-series",
     "description": "s_T = zdot - PD_z, c_T = 4 only in u_hat_T, lead in series, K_T calibrated",
     "settings": dict(c=(4.0, 4.0, 8.0, 0.5), k_factors=(13.15, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="series", d_mode="error")},
    {"label": "rate-cT8-ppath",
     "description": "s_T = zdot - PD_z, c_T = 8, lead on the P path, K_T calibrated",
     "settings": dict(c=(8.0, 4.0, 8.0, 0.5), k_factors=(23.33, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="p-path", d_mode="error")},
    {"label": "rate-cT8-ppath-k26.57",
     "description": "the previous default: rate, c_T = 8, lead on the P path, K_T = 26.57 x bound "
                    "(calibrated for the series lead, not re-calibrated)",
     "settings": dict(c=(8.0, 4.0, 8.0, 0.5), k_factors=(26.57, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="p-path", d_mode="error")},
    {"label": "rate-cT8-series",
     "description": "s_T = zdot - PD_z (PD_z as desired climb rate), c_T = 8 only in u_hat_T, "
                    "lead in series with the PD, K_T calibrated (docs/paper-notes.md, SMC-PD)",
     "settings": dict(c=(8.0, 4.0, 8.0, 0.5), k_factors=(26.56, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="series", d_mode="error")},
    {"label": "rate-cT13.72-series",
     "description": "as rate-cT8-series with c_T and K_T both calibrated (c_T bisected for the "
                    "step t_PE, K_T for the step KE_max)",
     "settings": dict(c=(13.72, 4.0, 8.0, 0.5), k_factors=(45.8, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="series", d_mode="error")},
    {"label": "rate-cT8-series-printed",
     "description": "as rate-cT8-series with Eq. 23's u_hat_T as printed (gravity term not "
                    "divided by cos theta cos phi)",
     "settings": dict(c=(8.0, 4.0, 8.0, 0.5), k_factors=(26.57, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="series", d_mode="error",
                      uhat_t_form="printed")},
    {"label": "rate-cT8-series-dmeas",
     "description": "as rate-cT8-series with the D terms on the measured velocity only",
     "settings": dict(c=(8.0, 4.0, 8.0, 0.5), k_factors=(29.05, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="series", d_mode="measurement")},
    {"label": "rate-cT8-ppath-mixed",
     "description": "rate, c_T = 8, lead on the P path, x D on the error, y D on the measurement "
                    "(the best x/y reading of docs/paper-notes.md, SMC-PD), K_T calibrated",
     "settings": dict(c=(8.0, 4.0, 8.0, 0.5), k_factors=(29.08, 3.0, 3.0, 3.0),
                      thrust_mode="rate", lead_mode="p-path", d_mode="mixed")},
]
"""Every reading tried: label, description, SmcPd keyword arguments."""

DEFAULT_READING = "rate-cT13.72-series"
"""Label of the reading whose settings are :class:`SmcPd`'s defaults."""


def reading(label: str) -> dict:
    """The entry of :data:`READINGS` with ``label``."""
    for r in READINGS:
        if r["label"] == label:
            return r
    raise KeyError(f"no SMC-PD reading {label!r}; known: {', '.join(r['label'] for r in READINGS)}")


def _run(settings: dict, reference: str = "step", substeps: int | None = None):
    from hiform.simulation import simulate
    return simulate(controller=SmcPd(**settings), reference=reference, substeps=substeps)


def calibrate_k_t(settings: dict, target_ke_j: float, *, k_start: float = 1.0,
                  rel_tol: float = 1e-4, max_iter: int = 40, substeps: int | None = None) -> float:
    """K_T factor (multiple of Appendix A's bound m/(cos theta cos phi)) giving ``target_ke_j``.

    Bisection on log K_T of the step run's KE_max, which grows with K_T: the bracket is grown
    by doubling/halving from ``k_start`` until KE_max straddles the target (a diverged run counts
    as "too high"). Raises ``ValueError`` if no bracket is found.
    """
    def ke(k):
        s = dict(settings)
        kf = list(s.get("k_factors", SmcPd().k_factors))
        kf[0] = k
        s["k_factors"] = tuple(kf)
        r = _run(s, "step", substeps)
        return metrics.ke_max(r) if r.status.value == "success" else math.inf

    lo = hi = k_start
    f = ke(k_start)
    for _ in range(12):
        if f < target_ke_j:
            lo, hi = hi, hi * 2.0
            f = ke(hi)
            if f >= target_ke_j:
                break
        else:
            hi, lo = lo, lo / 2.0
            f = ke(lo)
            if f < target_ke_j:
                break
    else:
        raise ValueError("no K_T bracket found for the target KE_max")
    for _ in range(max_iter):
        mid = math.sqrt(lo * hi)
        fm = ke(mid)
        if fm < target_ke_j:
            lo = mid
        else:
            hi = mid
        if hi / lo - 1.0 < rel_tol:
            break
    return math.sqrt(lo * hi)


def distance_deviations(d_min: dict, reference: str) -> dict:
    """Ours minus the paper's SMC-PD distance per pair of ``reference``'s table (5, 6 or 7),
    without :data:`published.UNRELIABLE_PAIRS`."""
    pub = published.distance_table(reference, "smc-pd")
    bad = set(published.UNRELIABLE_PAIRS.get((reference, "smc-pd"), ()))
    return {k: d_min[k] - v for k, v in pub.items() if k not in bad and k in d_min}


def evaluate(settings: dict, reference: str = "step", *, check_convergence: bool = True,
             substeps: int | None = None) -> dict:
    """KE_max, t_PE, d_min deviation vs the SMC column of Tables 5-7, and the step-halving check.

    ``substeps``: integration steps per 0.01 s output step (default: :func:`hiform.simulation.simulate`'s);
    the check repeats the run with twice as many.
    """
    r = _run(settings, reference, substeps)
    row = {"reference": reference, "status": r.outcome.value, "outcome_reason": r.outcome_reason,
           "substeps": r.settings["substeps"], "KE_max_J": math.nan,
           "t_PE_s": math.nan, "d_min_worst_dev_m": math.nan, "d_min_mean_dev_m": math.nan,
           "worst_pair": None, "t_PE_halved_s": math.nan, "converged": False}
    if r.status.value != "success":
        row["message"] = r.message
        return row
    row["KE_max_J"] = metrics.ke_max(r)
    row["t_PE_s"] = metrics.t_pe(r)
    dev = distance_deviations(metrics.min_distances(r), reference)
    a = {k: abs(v) for k, v in dev.items()}
    row["worst_pair"] = max(a, key=a.get)
    row["d_min_worst_dev_m"] = float(max(a.values()))
    row["d_min_mean_dev_m"] = float(np.mean(list(a.values())))
    if check_convergence:
        sub = r.settings["substeps"]
        r2 = _run(settings, reference, halved_step_substeps(sub))
        if r2.status.value == "success":
            row["t_PE_halved_s"] = metrics.t_pe(r2)
            row["converged"] = t_pe_converged(row["t_PE_s"], row["t_PE_halved_s"])
    return row


def run_study(readings: Iterable[dict] = READINGS, *,
              progress: Callable[[dict], None] | None = None,
              substeps: int | None = None) -> list[dict]:
    """Simulate each reading on the step reference; one row per reading (see :func:`evaluate`).

    Rows: ``label``, ``KE_max_J``, ``t_PE_s``, ``d_min_worst_dev_m``, ``d_min_mean_dev_m``
    (absolute deviations from Table 5's SMC column, without :data:`published.UNRELIABLE_PAIRS`),
    ``worst_pair``, ``t_PE_halved_s``, ``converged``, ``status``, ``substeps``. ``progress`` is
    called with each row as it is done; ``substeps`` as in :func:`evaluate`.
    """
    rows = []
    for rd in readings:
        row = {"label": rd["label"], **evaluate(rd["settings"], "step", substeps=substeps)}
        rows.append(row)
        if progress is not None:
            progress(row)
    return rows


def table_residuals(settings: dict, *, substeps: int | None = None) -> dict:
    """Residuals of SMC-PD with ``settings`` (:class:`SmcPd` keywords) against every SMC-PD
    number of the paper: Table 4's six entries and Tables 5-7's reliable distances.

    Returns ``{"table4": {"rms_rel": ..., "entries": {"step.KE_max_J": (ours, paper), ...}},
    "table5": {"mean_abs_m": ..., "rms_m": ..., "worst_m": ...}, "table6": ..., "table7": ...}``:
    ``rms_rel`` is the root mean square of the relative deviations of Table 4's entries, the
    distance residuals are over the pairs :data:`published.UNRELIABLE_PAIRS` leaves. Each
    reference flies at its default duration (``hiform run``'s).
    """
    out: dict = {"table4": {"entries": {}}}
    rel = []
    for ref in published.PAPER_REFERENCES:
        r = _run(settings, ref, substeps)
        row = published.table4(ref)
        for metric, key, ours in (("KE_max_J", "KE_max_smc_pd_J", metrics.ke_max(r)),
                                  ("t_PE_s", "t_PE_smc_pd_s", metrics.t_pe(r))):
            out["table4"]["entries"][f"{ref}.{metric}"] = (float(ours), float(row[key]))
            rel.append((ours - row[key]) / row[key])
        dev = np.abs(list(distance_deviations(metrics.min_distances(r), ref).values()))
        out[f"table{published.DISTANCE_TABLE_NUMBER[ref]}"] = {
            "mean_abs_m": float(dev.mean()), "rms_m": float(np.sqrt(np.mean(dev ** 2))),
            "worst_m": float(dev.max()), "pairs": int(dev.size)}
    out["table4"]["rms_rel"] = float(np.sqrt(np.mean(np.square(rel))))
    return out

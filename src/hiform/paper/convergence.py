"""The step-halving check of an SMC-PD figure: rerun with twice the substeps, compare t_PE.

SMC-PD's thrust loop is stiff inside its boundary layer (docs/paper-notes.md, "SMC-PD unknowns
and hiform's calibration"), so a figure of a fixed-step SMC-PD run counts only if halving the
integration step (twice the substeps per 0.01 s output step) moves the settling time of the
potential energy, :math:`t_{PE}`, by less than :data:`CONVERGENCE_TOL_S`. The same check runs in
``hiform reproduce`` (:mod:`hiform.paper.jobs`, :mod:`hiform.paper.aggregate`), in the
calibration study (:func:`hiform.paper.smc_study.evaluate`) and is quoted in the report.

**Horizontal convergence.** t_PE and the settling judgement (:func:`hiform.metrics.settling`)
look at the altitude: the potential energy. How far each drone ends from its horizontal setpoint
is :func:`final_horizontal_error`; :func:`slow_mode` reads a step run flown for
:data:`LONG_STEP_S` instead of the paper's 25 s and fits the time constant of what is left after
25 s. SMC-PD's followers end the 25 s step about 0.16 m off horizontally and close the gap with
:math:`\tau \approx 99` s, the time constant 1/z of the lead compensator's zero z = 0.01 1/s
(Table 9; 49 s with the zero at 0.02), which the reproduction flies and reports; LQR-I's end
within 0.01 m.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONVERGENCE_TOL_S", "halved_step_substeps", "t_pe_converged", "HORIZONTAL_TOL_M",
           "LONG_STEP_S", "HORIZONTAL_CHECKPOINTS_S", "horizontal_error", "final_horizontal_error",
           "decay_time_constant", "slow_mode"]

CONVERGENCE_TOL_S = 0.01
"""Largest change of t_PE [s] when the integration step is halved, for an SMC-PD figure to count."""


def halved_step_substeps(substeps: int) -> int:
    """Substeps per output step of the rerun with the integration step halved (twice ``substeps``).

    Examples
    --------
    >>> halved_step_substeps(1)
    2
    """
    return 2 * int(substeps)


def t_pe_converged(t_pe_s: float, t_pe_halved_s: float) -> bool:
    """Whether t_PE moved by less than :data:`CONVERGENCE_TOL_S` when the step was halved.

    Parameters
    ----------
    t_pe_s : float
        t_PE of the run at its own step [s].
    t_pe_halved_s : float
        t_PE of the rerun with the step halved [s].

    Examples
    --------
    >>> t_pe_converged(4.0203, 4.0204), t_pe_converged(4.02, 4.10)
    (True, False)
    """
    return bool(abs(t_pe_halved_s - t_pe_s) < CONVERGENCE_TOL_S)


# ============================================================================ horizontal convergence
HORIZONTAL_TOL_M = 0.05
"""A drone counts as horizontally converged within this distance of its horizontal setpoint [m]
(:data:`hiform.metrics.SETTLED_TOL_M`: a tenth of the paper's 0.5 m safety distance)."""

LONG_STEP_S = 300.0
"""Length of the step run flown again to see the slow horizontal mode decay [s] (the paper's
step is 25 s)."""

HORIZONTAL_CHECKPOINTS_S = (25.0, 50.0, 100.0, 200.0, 300.0)
"""Times at which the long run's horizontal errors are reported [s]."""


def horizontal_error(res) -> np.ndarray:
    """Distance of each drone from its horizontal setpoint, ``|(x, y) - (x_s, y_s)|``, shape (T, N) [m]."""
    return np.linalg.norm(np.asarray(res.pos_w)[..., :2] - np.asarray(res.setpoint)[..., :2], axis=-1)


def final_horizontal_error(res) -> dict:
    """Each drone's horizontal error at the last sample, and the followers' worst and mean.

    Returns
    -------
    dict
        ``per_drone`` (name -> m), ``worst_follower`` (None without a follower),
        ``worst_follower_final_m``, ``mean_follower_final_m`` (NaN where a drone had failed is
        left out of both).
    """
    e = horizontal_error(res)[-1]
    per = {str(n): float(v) for n, v in zip(res.names, e)}
    fol = [i for i in np.flatnonzero(np.asarray(res.leader) >= 0) if np.isfinite(e[i])]
    out = {"per_drone": per, "worst_follower": None, "worst_follower_final_m": None,
           "mean_follower_final_m": None}
    if fol:
        k = max(fol, key=lambda i: e[i])
        out.update(worst_follower=str(res.names[k]), worst_follower_final_m=float(e[k]),
                   mean_follower_final_m=float(np.mean(e[fol])))
    return out


def decay_time_constant(t: np.ndarray, e: np.ndarray) -> float | None:
    r"""Time constant :math:`\tau` of :math:`e(t) \approx A e^{-t/\tau}` by least squares on
    :math:`\ln e` [s]; None with fewer than two positive samples or no decay.

    Examples
    --------
    >>> t = np.linspace(25.0, 300.0, 276)
    >>> round(decay_time_constant(t, 0.15 * np.exp(-(t - 25.0) / 99.0)), 6)
    99.0
    """
    t, e = np.asarray(t, dtype=float), np.asarray(e, dtype=float)
    ok = np.isfinite(e) & (e > 0.0)
    if ok.sum() < 2:
        return None
    slope = np.polyfit(t[ok], np.log(e[ok]), 1)[0]
    return float(-1.0 / slope) if slope < 0 else None


def _within_from_s(t: np.ndarray, e: np.ndarray, tol_m: float) -> float | None:
    """The first time from which ``e`` stays below ``tol_m`` to the end (None if it ends above)."""
    above = np.flatnonzero(e >= tol_m)
    if above.size == 0:
        return float(t[0])
    k = int(above[-1])
    return None if k == len(t) - 1 else float(t[k + 1])


def slow_mode(res, paper_duration_s: float, *, tol_m: float = HORIZONTAL_TOL_M) -> dict:
    """The horizontal convergence of a long step run after the paper's ``paper_duration_s``.

    The worst drone is the one farthest from its horizontal setpoint at ``paper_duration_s``;
    when it is beyond ``tol_m`` there (a *slow mode*), :math:`\\tau` is fitted
    (:func:`decay_time_constant`) to its error from ``paper_duration_s`` to the end, and on each
    half of that span (equal halves: one exponential).

    Returns
    -------
    dict
        ``duration_s``, ``status``, ``paper_duration_s``, ``tolerance_m``, ``checkpoints_s`` (of
        :data:`HORIZONTAL_CHECKPOINTS_S` within the run), ``error_at_m`` (drone -> error at each
        checkpoint), ``worst_drone``, ``worst_at_paper_end_m``, ``slow_mode`` (bool),
        ``tau_s``, ``tau_first_half_s``, ``tau_second_half_s`` (None without a slow mode),
        ``fit_from_s``, ``fit_to_s`` and ``within_tol_from_s`` (the worst drone's error stays
        below ``tol_m`` from then on; None if it ends above).
    """
    t = np.asarray(res.t, dtype=float)
    e = horizontal_error(res)
    k_paper = min(int(np.searchsorted(t, paper_duration_s - 1e-9)), len(t) - 1)
    worst = int(np.argmax(e[k_paper]))
    cps = [c for c in HORIZONTAL_CHECKPOINTS_S if c <= t[-1] + 1e-9]
    idx = [min(int(np.searchsorted(t, c - 1e-9)), len(t) - 1) for c in cps]
    out = {"duration_s": float(t[-1] - t[0]), "status": res.status.value,
           "paper_duration_s": float(paper_duration_s), "tolerance_m": float(tol_m),
           "checkpoints_s": cps,
           "error_at_m": {str(n): [float(e[i, j]) for i in idx] for j, n in enumerate(res.names)},
           "worst_drone": str(res.names[worst]), "worst_at_paper_end_m": float(e[k_paper, worst]),
           "slow_mode": bool(e[k_paper, worst] > tol_m), "tau_s": None,
           "tau_first_half_s": None, "tau_second_half_s": None,
           "fit_from_s": float(t[k_paper]), "fit_to_s": float(t[-1]),
           "within_tol_from_s": _within_from_s(t, e[:, worst], tol_m)}
    if out["slow_mode"]:
        span = t >= t[k_paper]
        mid = 0.5 * (t[k_paper] + t[-1])
        out["tau_s"] = decay_time_constant(t[span], e[span, worst])
        out["tau_first_half_s"] = decay_time_constant(t[span & (t <= mid)], e[span & (t <= mid), worst])
        out["tau_second_half_s"] = decay_time_constant(t[t >= mid], e[t >= mid, worst])
    return out

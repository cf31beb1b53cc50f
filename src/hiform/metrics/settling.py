r"""Whether a run has settled by its end, by a stated criterion (and why not).

A settling time read from the last sample (MATLAB's ``stepinfo`` on data takes the last sample
as the final value) exists for any run, even one cut off mid-climb: a 0.5 s flight "settles" at
0.498 s. hiform therefore reports a settling time only when the run ends settled:

1. **The potential energy** has been inside its 2 % band (:func:`hiform.metrics.stepinfo`) for
   the whole *final window*, the last :math:`w = \max(1\,\mathrm{s},\ 0.2\,T)` of a run of
   length :math:`T` (5 s of the paper's 25 s step; its :math:`t_{PE}` = 7.6 s leaves 17 s).
2. **Every drone's tracking error** (its distance from its setpoint) changes by less than
   ``tol_m`` = 5 cm (a tenth of the paper's 0.5 m safety distance) over the final window --
   checked when the roots' setpoints are at rest in that window (the step); on a moving
   reference (the 8 curve, the spiral) followers lag by an amount that changes with the curve,
   and only the first criterion applies.
3. **Every drone has arrived at its altitude** (checked when criterion 2 is): its final altitude
   is within ``ALTITUDE_BAND`` = 2 % (the band of criterion 1) of the climb its setpoint asked
   for, :math:`|z(T) - z_{sp}(T)| \le 0.02\,|z_{sp}(T) - z(0)|` (at least 1 cm). A formation
   that cannot leave the ground (rotors too weak), or a controller that stops short of its
   altitude, keeps a constant potential energy and an unchanging error: criteria 1 and 2 hold, yet
   it has not settled where it was told to.

On the paper's 16 runs (both controllers, three references, three robustness cases) the
largest change over the final window is 0.028 m (LQR-I, f8, step); a 30-drone vee (16 levels)
with LQR-I changes by 1.8 m over the last 5 s of 25 s, by 0.35 m at 60 s and by 0.008 m at
85 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiform.metrics.energy import potential_energy
from hiform.metrics.stepinfo import final_window_s, stepinfo
from hiform.metrics.tracking import tracking_error
from hiform.result import SimResult

__all__ = ["Settling", "settling", "SETTLED_TOL_M", "ALTITUDE_BAND"]

SETTLED_TOL_M = 0.05
"""Largest change of a drone's tracking error over the final window of a settled run [m]."""

ALTITUDE_BAND = 0.02
"""Largest final altitude error of a settled run, as a fraction of the climb asked for."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Settling:
    """The verdict of :func:`settling`.

    Attributes
    ----------
    settled : bool
        Both criteria hold.
    reason : str or None
        Why not, in one sentence (None when settled).
    pe_settled : bool
        The potential energy stayed in its band over the final window.
    t_pe_s : float
        The potential energy's stepinfo settling time [s] (NaN if it never entered its band).
    window_s : float
        The final window [s].
    tracking_checked : bool
        Whether the roots' setpoints were at rest over the window (criterion 2 applied).
    max_error_change_m : float
        Largest change of a drone's tracking error over the window [m] (NaN if not checked).
    worst_drone : str or None
        The drone with that change.
    """

    settled: bool
    reason: str | None
    pe_settled: bool
    t_pe_s: float
    window_s: float
    tracking_checked: bool
    max_error_change_m: float
    worst_drone: str | None


def settling(result: SimResult, *, tol_m: float = SETTLED_TOL_M) -> Settling:
    """Whether ``result`` ended settled (module docstring), and if not, why.

    Examples
    --------
    >>> from hiform import simulate, metrics
    >>> metrics.settling(simulate(duration_s=0.5)).reason
    'the potential energy left its 2 % band 0.00172 s before the end (needs 1.00 s inside)'
    """
    t = np.asarray(result.t)
    if t.size < 2:
        return Settling(settled=False, reason="fewer than two samples were recorded",
                        pe_settled=False, t_pe_s=float("nan"), window_s=0.0,
                        tracking_checked=False, max_error_change_m=float("nan"), worst_drone=None)
    duration = float(t[-1] - t[0])
    window = final_window_s(duration)
    t_s = stepinfo(t, potential_energy(result)).settling_time
    inside_s = float(t[-1] - t_s) if np.isfinite(t_s) else 0.0
    pe_ok = bool(np.isfinite(t_s) and inside_s >= window - 1e-9)
    final = t >= t[-1] - window - 1e-9
    roots = np.flatnonzero(np.asarray(result.leader) < 0)
    sp = np.asarray(result.setpoint)[final][:, roots]
    at_rest = bool(np.ptp(sp, axis=0).max() < 1e-3) if sp.size else False
    change, worst = float("nan"), None
    short = None  # (drone, final altitude error, allowed) of criterion 3
    if at_rest:
        err = tracking_error(result)[final]  # NaN where a drone had failed: left out
        live = ~np.any(np.isnan(err), axis=0)
        change_by_drone = np.full(err.shape[1], -np.inf)
        if live.any():
            change_by_drone[live] = err[:, live].max(axis=0) - err[:, live].min(axis=0)
        k = int(np.argmax(change_by_drone))
        change, worst = float(change_by_drone[k]), str(result.names[k])
        z, zsp = np.asarray(result.pos_w)[..., 2], np.asarray(result.setpoint)[..., 2]
        gap = np.abs(z[-1] - zsp[-1])
        allowed = np.maximum(ALTITUDE_BAND * np.abs(zsp[-1] - z[0]), 0.01)
        over = np.where(live, gap - allowed, -np.inf)
        j = int(np.argmax(over))
        if over[j] > 0:
            short = (j, float(z[-1, j] - zsp[-1, j]), float(allowed[j]))
    reason = None
    if not pe_ok:
        reason = (f"the potential energy left its 2 % band {inside_s:.3g} s before the end "
                  f"(needs {window:.2f} s inside)" if np.isfinite(t_s)
                  else "the potential energy never entered its 2 % band")
    elif at_rest and not change < tol_m:
        level = int(np.asarray(result.level)[k])
        reason = (f"drone {worst!r} (level {level}) is still moving: its distance from its "
                  f"setpoint changed by {change:.3f} m over the last {window:.2f} s "
                  f"(settled: < {tol_m:g} m)")
    elif short is not None:
        j, err, allowed = short
        reason = (f"drone {result.names[j]!r} (level {int(np.asarray(result.level)[j])}) ended "
                  f"{abs(err):.3g} m {'below' if err < 0 else 'above'} its altitude setpoint "
                  f"(settled: within {allowed:.3g} m, {ALTITUDE_BAND:.0%} of its climb)")
    return Settling(settled=reason is None, reason=reason, pe_settled=pe_ok, t_pe_s=float(t_s),
                    window_s=window, tracking_checked=at_rest, max_error_change_m=change,
                    worst_drone=worst)

r"""The outcome of a run: one judgement, the same in every front door.

Every run ends with one :class:`~hiform.result.Outcome`, judged by :func:`judge` in this order:

1. ``interrupted``: the loop was stopped before its end (Ctrl-C, SIGTERM, the runtime's
   coordinator gone);
2. ``diverged``: a live drone's state became non-finite or left the compiled loop's range (the
   loop stops there), or left the plausible :data:`ENVELOPE` (faster than 50 m/s; a drone of the
   paper flies its step at under 5 m/s): a run whose figures are numbers of nothing physical;
3. ``crashed``: a drone that no requested fault brought down hit the ground (:mod:`hiform.ground`;
   a drone whose motors a ``motor-off`` fault switched off falls and may crash: that is the fault
   asked for, not a crash of the run);
4. ``unsettled``: the run completed but no drone is left in the formation (every one failed), or
   it had not settled by its end (:func:`hiform.metrics.settling`, judged on the formation that is
   left after the last failure);
5. ``settled``: otherwise.

``error`` is a study's run that could not be set up or raised (it has no samples).

Beside the outcome, :func:`judge` gives two flags:

* ``converged``: every live drone ended within :data:`CONVERGED_TOL_M` of its setpoint (judged
  where the roots' setpoints are at rest over the final window: the step and its robustness cases;
  None on a moving reference, where followers lag by design). A run can settle by the paper's
  criterion (its potential energy, altitude only) and still not converge horizontally: the flag
  says so, with the drone and its error.
* the **potential-energy settling time** of the formation left after the last event, and the
  event it is measured from: the paper's :math:`t_{PE}` (Eq. 33) from the start of the run when
  no failure or re-attachment came after it; else the time after the last such event that the
  energy settled again (a drone leaving the formation is not a step in the sum: the energies count
  the drones still in the formation at the end, over the whole run).

The command line's exit status is :data:`~hiform.result.EXIT_STATUS` of the outcome: 0 only for
``settled``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from hiform.dynamics import VX, VZ
from hiform.result import EXIT_STATUS, ExitStatus, Outcome, SimResult

__all__ = ["Outcome", "EXIT_STATUS", "ENVELOPE", "CONVERGED_TOL_M", "Verdict", "judge", "with_outcome",
           "outcome_json", "last_event"]

ENVELOPE = {"speed_mps": 50.0}
"""The plausible envelope of a live drone: its speed [m/s]. The paper's drones fly their step at
under 5 m/s, a drone falling 100 m reaches 44 m/s; the compiled loop itself stops at 1,000 m/s, a
tilt of 1.5 rad and 10,000 rad/s (:mod:`hiform.engine.rhs`)."""

CONVERGED_TOL_M = 0.05
"""Largest distance of a live drone from its setpoint at the end of a converged run [m]: a tenth
of the paper's 0.5 m safety distance."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Verdict:
    """What :func:`judge` found.

    Attributes
    ----------
    outcome : Outcome
    reason : str
        One line: why (the drone, the time and the figure that decided it; for ``settled`` the
        settling time).
    converged : bool or None
        The flag of the module docstring (None: not judged, a moving reference or no live drone).
    converged_reason : str or None
        Why not (the drone farthest from its setpoint and its distance); None when converged.
    final_error_m : float or None
        The largest distance of a live drone from its setpoint at the end [m].
    final_horizontal_error_m : float or None
        The largest horizontal distance of a live drone from its setpoint at the end [m].
    t_pe_s : float or None
        The potential energy's settling time of the formation left at the end [s], from the
        start; None when it had not settled (``t_pe_reason`` says why).
    t_pe_from : str
        What ``t_pe_s`` is measured after: ``"start"``, or the last event (a failure or a
        re-attachment) it came after.
    t_pe_after_event_s : float or None
        ``t_pe_s`` minus the time of that event [s] (None when measured from the start).
    t_pe_reason : str or None
        Why ``t_pe_s`` is None.
    """

    outcome: Outcome
    reason: str
    converged: bool | None
    converged_reason: str | None
    final_error_m: float | None
    final_horizontal_error_m: float | None
    t_pe_s: float | None
    t_pe_from: str
    t_pe_after_event_s: float | None
    t_pe_reason: str | None


def last_event(result: SimResult) -> tuple[float, str] | None:
    """The last failure or re-attachment within the run, ``(time [s], what)``; None without."""
    found: list[tuple[float, str]] = []
    t_end = float(result.t[-1]) if result.t.size else 0.0
    if result.failed_at_s is not None:
        status = result.drone_status or ("failed",) * result.n_drones
        for i, tf in enumerate(np.asarray(result.failed_at_s, dtype=float)):
            if math.isfinite(tf) and tf <= t_end + 1e-9:
                found.append((float(tf), f"{result.names[i]} {status[i]} at {tf:.2f} s"))
    for e in result.events:
        te = float(e.get("time_s", math.nan))
        if math.isfinite(te) and te <= t_end + 1e-9:
            new = e.get("new_leader") or "the reference"
            found.append((te, f"{e.get('drone')} re-attached to {new} at {te:.2f} s"))
    return max(found, key=lambda p: p[0]) if found else None


def _envelope_breach(result: SimResult) -> str | None:
    """The first sample where a live drone left :data:`ENVELOPE`, as a message; None if none."""
    v = np.linalg.norm(np.asarray(result.x)[..., VX:VZ + 1], axis=-1)  # (T, N): the speed
    live = result.live_mask()
    if live is not None:
        v = np.where(live, v, 0.0)
    v = np.where(np.isfinite(v), v, 0.0)
    bad = v > ENVELOPE["speed_mps"]
    if not bad.any():
        return None
    k, i = np.unravel_index(int(np.argmax(bad.reshape(-1))), bad.shape)
    return (f"drone {result.names[i]!r} left the plausible envelope at t = {result.t[k]:.2f} s: speed "
            f"{v[k, i]:.3g} m/s (> {ENVELOPE['speed_mps']:g} m/s)")


def _unrequested_crash(result: SimResult) -> str | None:
    if result.crashed_at_s is None:
        return None
    status = result.drone_status or ("crashed",) * result.n_drones
    first = None
    for i, tc in enumerate(np.asarray(result.crashed_at_s, dtype=float)):
        if math.isfinite(tc) and status[i] == "crashed" and (first is None or tc < first[0]):
            first = (tc, i)
    if first is None:
        return None
    tc, i = first
    speed = float(result.impact_mps[i]) if result.impact_mps is not None else math.nan
    n = sum(1 for j, c in enumerate(np.asarray(result.crashed_at_s)) if math.isfinite(c) and status[j] == "crashed")
    more = f" ({n} drones crashed)" if n > 1 else ""
    return f"drone {result.names[i]!r} crashed into the ground at t = {tc:.2f} s at {speed:.2f} m/s{more}"


def _convergence(result: SimResult, at_rest: bool):
    """``(converged, reason, final_error_m, final_horizontal_error_m)``; ``at_rest``: the roots'
    setpoints were at rest over the final window (:attr:`hiform.metrics.settling.Settling.tracking_checked`,
    judged once there)."""
    if np.asarray(result.t).size < 2:
        return None, None, None, None
    live = result.final_formation_mask()
    alive = np.ones(result.n_drones, bool) if live is None else live[0]
    if not alive.any():
        return None, None, None, None
    pos, sp = np.asarray(result.pos_w)[-1], np.asarray(result.setpoint)[-1]
    err = np.linalg.norm(pos - sp, axis=-1)
    herr = np.linalg.norm((pos - sp)[:, :2], axis=-1)
    err_live, herr_live = np.where(alive, err, -np.inf), np.where(alive, herr, -np.inf)
    worst = int(np.argmax(err_live))
    final_err, final_h = float(err_live[worst]), float(np.max(herr_live))
    if not at_rest:
        return None, None, final_err, final_h
    if not np.isfinite(final_err):
        return False, "a live drone's final state is not finite", final_err, final_h
    if final_err < CONVERGED_TOL_M:
        return True, None, final_err, final_h
    hz = float(herr[worst])
    return (False, f"drone {result.names[worst]!r} (level {int(result.level[worst])}) ended {final_err:.3f} m "
            f"from its setpoint ({hz:.3f} m of it horizontal; converged: < {CONVERGED_TOL_M:g} m)",
            final_err, final_h)


def judge(result: SimResult) -> Verdict:
    """The outcome of ``result`` and its flags (module docstring).

    Examples
    --------
    >>> from hiform import simulate
    >>> from hiform.outcome import judge
    >>> v = judge(simulate(duration_s=1.0))
    >>> v.outcome.value, v.reason[:40]
    ('unsettled', 'the potential energy left its 2 % band 0')
    """
    from hiform.metrics.settling import settling

    ev = last_event(result)
    t_pe, t_from, after, t_reason = None, "start", None, None
    settle = settling(result) if result.t.size >= 2 else None
    converged, conv_reason, final_err, final_h = _convergence(result, settle is not None and settle.tracking_checked)
    live = result.final_formation_mask()
    nobody = live is not None and not live.any()
    if settle is not None and not nobody:
        if settle.pe_settled:
            t_pe = float(settle.t_pe_s)
            if ev is not None and t_pe > ev[0] + 1e-9:
                t_from, after = ev[1], t_pe - ev[0]
        else:
            t_reason = settle.reason
    elif nobody:
        t_reason = "no drone is left in the formation"
    else:
        t_reason = "fewer than two samples were recorded"

    def verdict(outcome, reason):
        return Verdict(outcome=outcome, reason=reason, converged=converged, converged_reason=conv_reason,
                       final_error_m=final_err, final_horizontal_error_m=final_h, t_pe_s=t_pe, t_pe_from=t_from,
                       t_pe_after_event_s=after, t_pe_reason=t_reason)

    if result.status is ExitStatus.INTERRUPTED:
        return verdict(Outcome.INTERRUPTED, result.message or "interrupted")
    if result.status is ExitStatus.DIVERGED:
        return verdict(Outcome.DIVERGED, result.message)
    breach = _envelope_breach(result)
    if breach is not None:
        return verdict(Outcome.DIVERGED, breach)
    crash = _unrequested_crash(result)
    if crash is not None:
        return verdict(Outcome.CRASHED, crash)
    if nobody:
        last = f" after {ev[1]}" if ev is not None else ""
        return verdict(Outcome.UNSETTLED, f"no drone is left in the formation{last}: nothing to judge")
    if settle is None:
        return verdict(Outcome.UNSETTLED, "fewer than two samples were recorded")
    if not settle.settled:
        return verdict(Outcome.UNSETTLED, settle.reason)
    when = f"t_PE = {t_pe:.4g} s" + ("" if t_from == "start" else f", {after:.4g} s after {t_from}")
    return verdict(Outcome.SETTLED, f"settled ({when})")


def with_outcome(result: SimResult) -> SimResult:
    """``result`` with its :attr:`~hiform.result.SimResult.outcome`, ``outcome_reason`` and
    ``converged`` set by :func:`judge`."""
    v = judge(result)
    return dataclasses.replace(result, outcome=v.outcome, outcome_reason=v.reason, converged=v.converged)


def outcome_json(result: SimResult, verdict: Verdict | None = None) -> dict:
    """The outcome's keys of ``hiform run --json`` and the studies' rows: ``outcome``,
    ``outcome_reason``, ``exit_status``, ``converged`` (and why not), the final errors and the
    potential-energy settling time with the event it is measured from."""
    v = judge(result) if verdict is None else verdict
    return {"outcome": v.outcome.value, "outcome_reason": v.reason, "exit_status": EXIT_STATUS[v.outcome],
            "converged": v.converged, "converged_reason": v.converged_reason,
            "final_error_m": v.final_error_m, "final_horizontal_error_m": v.final_horizontal_error_m,
            "t_PE_from": v.t_pe_from, "t_PE_after_event_s": v.t_pe_after_event_s, "t_PE_reason": v.t_pe_reason}

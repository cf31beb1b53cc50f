"""Simulation of a formation flight: :func:`simulate`, the public entry to the engine.

:func:`simulate` converts the public objects (formation, controller, reference, case) into the
engine's arrays once (:func:`hiform.engine.closed_loop_problem`), and runs the compiled loop
that its method needs (:func:`hiform.engine.dispatch.integrate`). The result is sampled on the output
grid ``dt_s``.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

import hiform
from hiform.cases import Case, get_case
from hiform.control import CONTROLLERS
from hiform.control.base import Controller
from hiform.dynamics import STATE_NAMES
from hiform.engine import (STATUS_NONFINITE, STATUS_OK, ClosedLoopProblem, closed_loop_problem,
                           get_controller, integrate)
from hiform.engine.loop import METHOD_CODES
from hiform.errors import ConfigError, HiformWarning, shown
from hiform.params import PAPER_PARAMS, QuadParams
from hiform.references import Reference
from hiform.result import ExitStatus, SimResult

__all__ = ["simulate", "CONTROLLERS", "get_controller", "METHODS", "DEFAULT_INTEGRATION",
           "closed_loop_problem", "ClosedLoopProblem", "resolve_timing", "default_duration_s",
           "SECONDS_PER_EXTRA_LEVEL", "COARSE_DT_S"]

METHODS = METHOD_CODES
"""Fixed-step integrators of the compiled loop (see :mod:`hiform.engine`)."""

DEFAULT_INTEGRATION = {"lqr-i": ("etd2", 1), "smc-pd": ("rosw", 1)}
"""(method, substeps per output step) by controller name; others default to ("rk4", 4).

LQR-I is stiff (poles near -2.2e4 1/s): ETD2 at h = 10 ms, one step per output sample (KE_max
within 8e-4 J of h = 1.25 ms on the paper's runs). SMC-PD switches between its boundary
layer and saturation, where a frozen linear part is a poor guide (ETD2: 0.34 m off at one step
per sample); inside the layer its altitude surface of levels 3-4 is fast (about 2.7e3 1/s with
the default gains), which pins explicit RK4 at 12 steps per sample. ROS34PW2, linearly implicit
on that one loop, takes one step per sample and redoes the few steps where a mode changes with
RK4 substeps: 5.1e-5 m from RK4 at 48 substeps on the paper's step (2 steps: 5.9e-6 m)."""


PAPER_DEPTH = 4
"""Levels of the paper's formation, for which the references' run lengths were chosen."""

SECONDS_PER_EXTRA_LEVEL = 5.0
"""Seconds a default run grows by for every level beyond :data:`PAPER_DEPTH`: each level
follows its leader with a lag (a 30-drone vee of 16 levels with LQR-I settles by about 85 s;
:func:`hiform.metrics.settling`)."""

MAX_OUTPUT_STEPS = 1e10
"""Output steps beyond this are refused before anything is allocated (the memory check of
:func:`hiform.engine.dispatch.check_memory` refuses most runs far earlier)."""

COARSE_DT_S = 0.05
"""Output steps above this (5x the paper's 0.01 s) draw a :class:`~hiform.errors.HiformWarning`:
the integration step is ``dt_s / substeps``, and the metrics are read from the output samples."""


def default_duration_s(reference, case, depth: int) -> float:
    """Length of a run when none is given [s]: the case's (disturbance: 40 s) or the
    reference's (step 25 s, 8 curve 150 s, spiral 250 s, the paper's), plus
    :data:`SECONDS_PER_EXTRA_LEVEL` for every level beyond the paper's four."""
    base = case.default_duration_s or reference.default_duration_s
    return float(base) + SECONDS_PER_EXTRA_LEVEL * max(0, int(depth) - PAPER_DEPTH)


def resolve_timing(ctrl, duration_s, dt_s, method, substeps, record_every):
    """Validate the timing arguments of :func:`simulate`; returns
    ``(duration_s, n_out, method, substeps, h)`` with the controller's integration defaults."""
    if not (isinstance(dt_s, (int, float, np.floating)) and np.isfinite(dt_s) and dt_s > 0):
        raise ConfigError(f"dt_s must be a positive number of seconds, got {shown(dt_s)}")
    if not (isinstance(record_every, (int, np.integer)) and record_every >= 1):
        raise ConfigError(f"record_every must be an integer >= 1, got {shown(record_every)}")
    if not (isinstance(duration_s, (int, float, np.floating)) and np.isfinite(duration_s)
            and duration_s > 0):
        raise ConfigError(f"duration_s must be a positive number of seconds, got {shown(duration_s)}")
    if dt_s > duration_s:
        raise ConfigError(f"dt_s ({dt_s:g} s) is longer than the run (duration_s = {duration_s:g} s)")
    ratio = float(duration_s) / float(dt_s)
    if not ratio < MAX_OUTPUT_STEPS:
        raise ConfigError(f"duration_s / dt_s = {ratio:.3g} output steps is more than hiform "
                          f"takes ({MAX_OUTPUT_STEPS:.0e}): shorten the run or take a coarser dt_s")
    n_out = int(round(ratio))  # >= 1: dt_s <= duration_s
    if abs(n_out * dt_s - duration_s) > 1e-9 * duration_s:
        warnings.warn(f"duration_s = {duration_s:g} s is not a multiple of dt_s = {dt_s:g} s: the run "
                      f"ends at {n_out * dt_s:g} s", HiformWarning, stacklevel=3)
    if dt_s > COARSE_DT_S:
        warnings.warn(f"dt_s = {dt_s:g} s is coarse: more than {COARSE_DT_S / 0.01:g} times the "
                      f"paper's 0.01 s, {n_out} output steps over {duration_s:g} s, each integrated "
                      f"in steps of dt_s / substeps (dt_s is in seconds)", HiformWarning, stacklevel=3)
    default_method, default_substeps = DEFAULT_INTEGRATION.get(ctrl.name, ("rk4", 4))
    method = default_method if method is None else method
    substeps = default_substeps if substeps is None else substeps
    if method not in METHODS:
        raise ConfigError(f"unknown method {shown(method)}; valid: {', '.join(METHODS)}")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise ConfigError(f"substeps must be an integer >= 1, got {shown(substeps)}")
    if record_every > n_out:
        raise ConfigError(f"record_every ({record_every}) is more than the run's {n_out} output "
                          f"steps: its metrics would come from its first sample alone")
    return float(duration_s), n_out, method, int(substeps), dt_s / substeps


def _divergence_message(prob, status, drone, step, comp, z, dt_s) -> str:
    label = STATE_NAMES[comp] if comp < 12 else f"controller state {comp - 12}"
    why = "became non-finite" if status == STATUS_NONFINITE else "left the valid range"
    return (f"drone {shown(prob.names[drone])} diverged at t = {step * dt_s:.2f} s: "
            f"{label} {why} ({z[drone, comp]:.3g})")


def simulate(formation=None, controller: str | Controller = "lqr-i",
             reference: str | Reference = "step", duration_s: float | None = None, *,
             dt_s: float = 0.01, case: str | Case = "nominal", substeps: int | None = None,
             method: str | None = None, record_every: int = 1, model: QuadParams = PAPER_PARAMS,
             plant_mass_kg: np.ndarray | None = None, threads: int | None = None) -> SimResult:
    """Fly a formation: the continuous-time closed loop of every drone, sampled every ``dt_s``.

    A follower's setpoint is its leader's current position plus its offset, and its setpoint
    velocity the leader's current world velocity; every drone reads the states of the same
    instant. The root follows ``reference``.

    Parameters
    ----------
    formation : Formation, path or None
        The formation (default: the paper's 10 drones, :func:`hiform.formation.paper_formation`);
        a path is loaded as a TOML formation file.
    controller : {"lqr-i", "smc-pd"} or Controller
        Control law and gains (see :mod:`hiform.control.base` for user-defined ones).
    reference : {"step", "eight", "spiral", "eight-printed", "spiral-printed"}, Reference or callable
        The root's setpoint.
    duration_s : float, optional
        Run length [s]; default :func:`default_duration_s`: the case's (disturbance: 40 s) or the
        reference's (25, 150, 250 s), plus 5 s for every level beyond the paper's four.
    dt_s : float
        Output step [s] (the paper's 0.01 s).
    case : {"nominal", "mass-mismatch", "thrust-gain", "disturbance"} or Case
        Plant case (the controllers keep the nominal model).
    substeps : int, optional
        Integration steps per output step (default from :data:`DEFAULT_INTEGRATION`).
    method : {"etd2", "rk4", "rosw"}, optional
        Fixed-step integrator (see :mod:`hiform.engine`; default from
        :data:`DEFAULT_INTEGRATION`). ETD2 is stable for the stiff LQR-I, ROS34PW2 ("rosw")
        for the stiff thrust loop of SMC-PD.
    record_every : int
        Keep every k-th output sample (large formations).
    model : QuadParams
        Nominal drone (design model, and the plant unless the case changes it).
    plant_mass_kg : array_like, shape (N,), optional
        Per-drone plant masses overriding the case's (Monte Carlo).
    threads : int, optional
        Threads to split the drones over (default 1; see :func:`hiform.engine.thread_chunks`
        for when more pay). Results do not depend on it. More than one runs a kernel compiled in the session
        (not cached on disk), which costs about half a minute on the first such call.

    Returns
    -------
    SimResult
        With ``status`` SUCCESS, or DIVERGED and the samples up to the last good one, with a
        message naming the drone, the time and the state.

    Examples
    --------
    >>> from hiform import simulate
    >>> res = simulate(controller="lqr-i", reference="step", duration_s=1.0)
    >>> res.x.shape, res.status.value
    ((101, 10, 12), 'success')
    """
    wall0 = time.perf_counter()
    case_obj = get_case(case)
    prob = closed_loop_problem(formation, controller, reference, case=case_obj, model=model,
                               plant_mass_kg=plant_mass_kg)
    ctrl = prob.controller
    duration_s, n_out, method, substeps, h = resolve_timing(
        ctrl, duration_s if duration_s is not None
        else default_duration_s(prob.reference, case_obj, int(np.max(prob.level))),
        dt_s, method, substeps, record_every)
    status, rec, drone, step, comp, z, outs = integrate(prob, n_out, h, substeps, method,
                                                         int(record_every), model, threads)
    out_z, out_u, out_sp, out_aux = outs
    p = prob.plant
    na = len(ctrl.aux_names)
    if status == STATUS_OK:
        exit_status = ExitStatus.SUCCESS
        message = f"reached t = {n_out * dt_s:g} s"
    else:
        exit_status = ExitStatus.DIVERGED
        message = _divergence_message(prob, status, drone, step, comp, z, dt_s)
    t = np.arange(rec) * (dt_s * record_every)
    settings = {
        "controller": ctrl.name,
        "controller_settings": ctrl.settings(),
        "reference": prob.reference.name, "case": case_obj.name, "duration_s": float(duration_s),
        "dt_s": float(dt_s), "substeps": int(substeps), "method": method,
        "record_every": int(record_every), "hiform_version": hiform.__version__,
        "wall_time_s": time.perf_counter() - wall0,
        "compiled": prob.kernel != "python",
    }
    return SimResult(
        t=t, x=out_z[:rec, :, :12], u=out_u[:rec], setpoint=out_sp[:rec], names=prob.names,
        leader=prob.leader, level=prob.level, offset_m=prob.offset, mass_kg=p.mass_kg.copy(),
        g=float(model.g), status=exit_status, message=message, settings=settings,
        aux={name: out_aux[:rec, :, k] for k, name in enumerate(ctrl.aux_names)} if na else {},
    )

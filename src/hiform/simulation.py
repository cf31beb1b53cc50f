"""Simulation of a formation flight: :func:`simulate` (and the ``solve_ivp`` reference path).

:func:`simulate` converts the public objects (formation, controller, reference, case) into plain
arrays once, builds the integrator's linear parts, and calls the compiled loop in
:mod:`hiform._kernel`. The result is sampled on the output grid ``dt_s``.
"""

from __future__ import annotations

import importlib.util
import time
import types
from dataclasses import dataclass
from typing import Any

import numpy as np

import hiform
from hiform import _kernel
from hiform._laws import law_argument
from hiform.cases import Case, PlantArrays, get_case
from hiform.control import CONTROLLERS
from hiform.control.base import Controller
from hiform.dynamics import STATE_NAMES
from hiform.errors import ConfigError
from hiform.params import PAPER_PARAMS, QuadParams
from hiform.references import Reference, get_reference
from hiform.result import ExitStatus, SimResult

__all__ = ["simulate", "CONTROLLERS", "get_controller", "METHODS", "DEFAULT_INTEGRATION",
           "closed_loop_problem", "ClosedLoopProblem", "resolve_timing"]

METHODS = {"etd2": 0, "rk4": 1, "rosw": 2}
"""Fixed-step integrators of the compiled loop (see :mod:`hiform._kernel`)."""

ROSW_RK4_STABILITY = 2.4
"""h * rate kept by the RK4 substeps that redo a ROS34PW2 step at a mode change (RK4 is stable
up to 2.78 on the real axis)."""

DEFAULT_INTEGRATION = {"lqr-i": ("etd2", 1), "smc-pd": ("rosw", 1)}
"""(method, substeps per output step) by controller name; others default to ("rk4", 4).

LQR-I is stiff (poles near -2.2e4 1/s): ETD2 at h = 10 ms, one step per output sample (KE_max
within 8e-4 J of h = 1.25 ms on the paper's runs). SMC-PD switches between its boundary
layer and saturation, where a frozen linear part is a poor guide (ETD2: 0.34 m off at one step
per sample); inside the layer its altitude surface of levels 3-4 is fast (about 2.7e3 1/s with
the default gains), which pins explicit RK4 at 12 steps per sample. ROS34PW2, linearly implicit
on that one loop, takes one step per sample and redoes the few steps where a mode changes with
RK4 substeps: 5.1e-5 m from RK4 at 48 substeps on the paper's step (2 steps: 5.9e-6 m)."""

_CONTROLLER_CACHE: dict[str, Controller] = {}


def get_controller(controller: str | Controller) -> Controller:
    """A controller from a name of :data:`CONTROLLERS` (designed once per process) or an object."""
    if isinstance(controller, str):
        if controller not in CONTROLLERS:
            raise ConfigError(
                f"unknown controller {controller!r}; valid: {', '.join(CONTROLLERS)}")
        if controller not in _CONTROLLER_CACHE:
            _CONTROLLER_CACHE[controller] = CONTROLLERS[controller]()
        return _CONTROLLER_CACHE[controller]
    if not callable(getattr(controller, "law", None)) or not hasattr(controller, "parameters"):
        raise ConfigError(
            f"controller must be one of {', '.join(CONTROLLERS)} or follow the protocol of "
            f"hiform.control.base (law, parameters, n_ctrl_states); got {controller!r}")
    return controller


def _is_compiled(fn) -> bool:
    return hasattr(fn, "py_func") and hasattr(fn, "signatures")


_KERNEL_VARIANTS: dict[str, types.ModuleType] = {}


def _kernel_variant(compiled: bool) -> types.ModuleType:
    """The kernel module's very source, re-executed: compiled in the session without the on-disk
    cache, with the threaded stage functions (for user laws: a kernel specialised on a user
    function cannot be cached, numba issue #6264; and for one formation split over threads),
    or as plain Python for laws that are not Numba functions."""
    key = "compiled" if compiled else "python"
    if key not in _KERNEL_VARIANTS:
        import numba

        spec = importlib.util.find_spec("hiform._kernel")
        src = spec.loader.get_source("hiform._kernel")
        mod = types.ModuleType(f"hiform._kernel_{key}")
        if compiled:
            mod.__dict__["njit"] = lambda fn=None, **kw: numba.njit(fn) if fn is not None else numba.njit
        else:
            mod.__dict__["njit"] = lambda fn=None, **kw: fn if fn is not None else (lambda f: f)
        src = src.replace("from hiform._jit import njit\n", "")
        exec(compile(src, spec.origin, "exec"), mod.__dict__)
        if compiled:
            # parallel=True must reach numba for the chunked functions
            for name in ("_eval_chunks", "_etd_predict_par", "_etd_correct_par"):
                mod.__dict__[name] = numba.njit(parallel=True)(mod.__dict__[name].py_func)
            mod._EVAL = mod._eval_threaded
            mod._ETD_PREDICT = mod._etd_predict_threaded
            mod._ETD_CORRECT = mod._etd_correct_threaded
        _KERNEL_VARIANTS[key] = mod
    return _KERNEL_VARIANTS[key]


def _select_kernel(law) -> types.ModuleType:
    if isinstance(law_argument(law), np.integer):
        return _kernel
    return _kernel_variant(compiled=_is_compiled(law))


@dataclass(frozen=True)
class ClosedLoopProblem:
    """Everything the kernel needs, as plain arrays (built once by :func:`closed_loop_problem`)."""

    names: tuple
    leader: np.ndarray
    order: np.ndarray
    level: np.ndarray
    offset: np.ndarray
    x0_pos: np.ndarray
    z0: np.ndarray
    cp: np.ndarray
    plant: PlantArrays
    root_id: np.ndarray
    roots: np.ndarray
    controller: Controller
    references: tuple
    kernel: Any

    @property
    def reference(self) -> Reference:
        """The reference of the first root (all roots share it in a plain simulation)."""
        return self.references[0]

    @property
    def n_states(self) -> int:
        return self.z0.shape[1]

    def reference_rows(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The distinct references at times ``t`` and which one each root follows.

        Returns ``(r, rd, ref_id)``: setpoints and their derivatives, two (K, M, 3) arrays for
        the K distinct references (equal reference objects are evaluated once: a batch of 1,000
        samples on the same curve stores it once), and ``ref_id`` (N,): the row of each root's
        reference, -1 for followers.
        """
        rows: dict = {}
        ref_row = np.empty(len(self.references), dtype=np.int64)
        evaluated = []
        for k, ref in enumerate(self.references):
            try:
                key = ("eq", ref)
                hash(key)
            except TypeError:
                key = ("id", id(ref))
            if key not in rows:
                rows[key] = len(evaluated)
                evaluated.append(ref.evaluate(t))
            ref_row[k] = rows[key]
        ref_id = np.full(self.z0.shape[0], -1, dtype=np.int64)
        ref_id[self.roots] = ref_row[self.root_id[self.roots]]
        return (np.ascontiguousarray(np.stack([e[0] for e in evaluated])),
                np.ascontiguousarray(np.stack([e[1] for e in evaluated])), ref_id)

    def rhs(self, t: float, zflat: np.ndarray) -> np.ndarray:
        """Closed-loop derivative of the whole formation (for :func:`scipy.integrate.solve_ivp`)."""
        n, ns = self.z0.shape
        z = np.ascontiguousarray(zflat.reshape(n, ns))
        ref_r, ref_rd, ref_id = self.reference_rows(np.array([t]))
        F = np.zeros((n, ns))
        U = np.zeros((n, 4))
        AUX = np.zeros((n, _aux_size(self.controller)))
        p = self.plant
        self.kernel._eval_all(law_argument(self.controller.law), t, 0, z, self.order, self.leader,
                              ref_id, self.offset, self.x0_pos, self.cp, p.params,
                              p.thrust_gain, p.disturbance_N, p.disturbance_onset_s, ref_r, ref_rd,
                              F, U, AUX, np.zeros((n, 3)),
                              self.kernel.make_scratch(ns, AUX.shape[1]))
        return F.reshape(-1)

    def jacobian_sparsity(self) -> np.ndarray:
        """Sparsity of the closed-loop Jacobian: each drone's own block and its leader's block."""
        n, ns = self.z0.shape
        S = np.zeros((n * ns, n * ns), dtype=bool)
        for i in range(n):
            S[i * ns:(i + 1) * ns, i * ns:(i + 1) * ns] = True
            ld = self.leader[i]
            if ld >= 0:
                S[i * ns:(i + 1) * ns, ld * ns:(ld + 1) * ns] = True
        return S

    def own_jacobian(self, cp_row, plant_row, gain=1.0) -> np.ndarray:
        """Jacobian of one drone's closed loop w.r.t. its own augmented state, at hover at the origin.

        Central differences of :func:`hiform._kernel.drone_rhs` with the setpoint held fixed; the
        laws are translation invariant, so the origin stands for every position.
        """
        ns = self.n_states
        nc = ns - 12
        J = np.zeros((ns, ns))
        z = np.zeros(ns)
        zero3 = np.zeros(3)
        fp, fm = np.zeros(ns), np.zeros(ns)
        u, aux, ubuf = np.zeros(4), np.zeros(max(_aux_size(self.controller), 1)), np.zeros(4)
        law = law_argument(self.controller.law)
        cp_row = np.ascontiguousarray(cp_row, dtype=float)
        plant_row = np.ascontiguousarray(plant_row, dtype=float)
        eps = 1e-6
        for k in range(ns):
            for sign, f in ((1.0, fp), (-1.0, fm)):
                z[k] = sign * eps
                fx, fc = np.zeros(12), np.zeros(nc)
                self.kernel.drone_rhs(law, 0.0, z[:12].copy(), z[12:].copy(), zero3, zero3, zero3,
                                      cp_row, plant_row, float(gain), 0.0, np.inf, u, fx, fc, aux,
                                      ubuf)
                f[:12], f[12:] = fx, fc
            z[k] = 0.0
            J[:, k] = (fp - fm) / (2 * eps)
        return J


def _aux_size(ctrl) -> int:
    """Slots the law writes: its diagnostics, plus one for its mode when it has several."""
    return len(ctrl.aux_names) + (1 if getattr(ctrl, "n_modes", 1) > 1 else 0)


def closed_loop_problem(formation=None, controller: str | Controller = "lqr-i",
                        reference: str | Reference = "step", *, case: str | Case = "nominal",
                        model: QuadParams = PAPER_PARAMS,
                        plant_mass_kg: np.ndarray | None = None) -> ClosedLoopProblem:
    """Convert the public objects into the plain arrays of the closed loop (see :func:`simulate`)."""
    from hiform.formation import Formation, paper_formation, load_formation

    if formation is None:
        formation = paper_formation()
    elif not isinstance(formation, Formation):
        formation = load_formation(formation)
    ctrl = get_controller(controller)
    ref = get_reference(reference)
    plant = get_case(case).plant(formation, model)
    if plant_mass_kg is not None:
        masses = np.broadcast_to(np.asarray(plant_mass_kg, dtype=float), (formation.n_drones,))
        if not np.all(np.isfinite(masses)) or np.any(masses <= 0):
            raise ConfigError(f"plant_mass_kg must be finite and positive, got {plant_mass_kg!r}")
        params = plant.params.copy()
        params[:, 0] = masses
        plant = PlantArrays(params=params, thrust_gain=plant.thrust_gain,
                            disturbance_N=plant.disturbance_N,
                            disturbance_onset_s=plant.disturbance_onset_s)
    n = formation.n_drones
    nc = int(ctrl.n_ctrl_states)
    cp = np.ascontiguousarray(np.atleast_2d(np.asarray(ctrl.parameters(formation, model), dtype=float)))
    if cp.shape[0] != n:
        raise ConfigError(f"controller {ctrl.name!r} returned parameters for {cp.shape[0]} drones, "
                          f"the formation has {n}")
    c0 = np.asarray(ctrl.initial_state(formation, model), dtype=float).reshape(n, nc)
    x0_pos = np.ascontiguousarray(np.asarray(formation.initial_position_m, dtype=float))
    z0 = np.zeros((n, 12 + nc))
    z0[:, 9:12] = x0_pos
    z0[:, 12:] = c0
    leader = np.ascontiguousarray(np.asarray(formation.leader, dtype=np.int64))
    roots = np.flatnonzero(leader < 0)
    root_id = np.full(n, -1, dtype=np.int64)
    root_id[roots] = np.arange(len(roots))
    kernel = _select_kernel(ctrl.law)
    return ClosedLoopProblem(
        names=tuple(formation.names), leader=leader,
        order=np.ascontiguousarray(np.asarray(formation.order, dtype=np.int64)), level=np.asarray(formation.level),
        offset=np.ascontiguousarray(np.asarray(formation.offset_m, dtype=float)), x0_pos=x0_pos,
        z0=z0, cp=cp, plant=plant, root_id=root_id, roots=roots, controller=ctrl,
        references=(ref,) * len(roots), kernel=kernel)


def _phi_matrices(L: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``h phi1(hL)`` and ``h phi2(hL)`` from one matrix exponential of an augmented block."""
    ns = L.shape[0]
    M = np.zeros((3 * ns, 3 * ns))
    M[:ns, :ns] = h * L
    M[:ns, ns:2 * ns] = np.eye(ns)
    M[ns:2 * ns, 2 * ns:] = np.eye(ns)
    import scipy.linalg  # lazy: keeps `hiform run` start-up short

    E = scipy.linalg.expm(M)
    return h * E[:ns, ns:2 * ns], h * E[:ns, 2 * ns:]


_LINEAR_CACHE: dict[tuple, tuple] = {}


def _class_matrices(prob: ClosedLoopProblem, cp_row: np.ndarray, h: float, model_row: np.ndarray):
    """Jacobian and phi matrices of one parameter row, for each of the controller's modes."""
    ctrl = prob.controller
    n_modes = int(getattr(ctrl, "n_modes", 1))
    key = (id(prob.kernel), getattr(ctrl, "name", ""), cp_row.tobytes(), model_row.tobytes(), h)
    if key not in _LINEAR_CACHE:
        out = []
        for mode in range(n_modes):
            row = ctrl.mode_parameters(cp_row, mode) if n_modes > 1 else cp_row
            L = prob.own_jacobian(row, model_row)
            out.append((L,) + _phi_matrices(L, h))
        if len(_LINEAR_CACHE) > 4096:
            _LINEAR_CACHE.clear()
        _LINEAR_CACHE[key] = tuple(out)
    return _LINEAR_CACHE[key]


def _row_classes(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows (in order of first appearance) and each row's class, like
    ``np.unique(rows, axis=0, return_inverse=True)`` without its sort (1.9 s at 100,000 drones):
    runs of equal neighbours are found at once, and only the runs' first rows are hashed."""
    n = rows.shape[0]
    starts = np.flatnonzero(np.r_[True, np.any(rows[1:] != rows[:-1], axis=1)])
    index: dict[bytes, int] = {}
    firsts = []
    run_cls = np.empty(len(starts), dtype=np.int64)
    for k, i in enumerate(starts):
        key = rows[i].tobytes()
        if key not in index:
            index[key] = len(firsts)
            firsts.append(i)
        run_cls[k] = index[key]
    cls = np.repeat(run_cls, np.diff(np.r_[starts, n]))
    return rows[firsts], cls


def _linear_parts(prob: ClosedLoopProblem, h: float, model: QuadParams):
    """Linear parts of ETD2: one class per distinct controller parameter row, times its modes.

    The linear part is the closed-loop Jacobian of the *nominal* drone (the design model) at hover;
    what a robustness case changes in the plant stays in the explicit remainder, which is not
    stiff (the mass and thrust gain only scale the altitude loop).
    """
    uniq, cls = _row_classes(prob.cp)
    model_row = model.as_array()
    mats = [m for row in uniq for m in _class_matrices(prob, np.ascontiguousarray(row), h, model_row)]
    # Stored transposed, (K, column, row): the kernel multiplies column by column.
    return (np.ascontiguousarray(cls.reshape(-1).astype(np.int64)),
            tuple(np.ascontiguousarray(np.stack([m[k] for m in mats]).transpose(0, 2, 1))
                  for k in range(3)))


def _thread_chunks(n: int, threads: int | None) -> np.ndarray:
    """Chunk bounds ``[0, ..., n]`` of the drones for ``threads`` threads (one chunk: serial).

    One formation is split over threads only on request: its drones are coupled at every step,
    so the threads meet at several barriers per step, which pays on an idle machine (1.6x on 2
    cores at 1,000 drones) and costs up to 50x when another process holds a core. Batches of
    independent samples are split by sample instead, without barriers (:mod:`hiform.batch`).
    """
    threads = 1 if threads is None else max(1, min(int(threads), n))
    return np.linspace(0, n, threads + 1).round().astype(np.int64)


def resolve_timing(ctrl, duration_s, dt_s, method, substeps, record_every):
    """Validate the timing arguments of :func:`simulate`; returns
    ``(duration_s, n_out, method, substeps, h)`` with the controller's integration defaults."""
    if not (isinstance(dt_s, (int, float, np.floating)) and np.isfinite(dt_s) and dt_s > 0):
        raise ConfigError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
    if not (isinstance(record_every, (int, np.integer)) and record_every >= 1):
        raise ConfigError(f"record_every must be an integer >= 1, got {record_every!r}")
    if not (isinstance(duration_s, (int, float, np.floating)) and np.isfinite(duration_s)
            and duration_s > 0):
        raise ConfigError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
    n_out = int(round(duration_s / dt_s))
    if n_out < 1:
        raise ConfigError(f"duration_s ({duration_s}) is shorter than one output step ({dt_s})")
    default_method, default_substeps = DEFAULT_INTEGRATION.get(getattr(ctrl, "name", ""), ("rk4", 4))
    method = default_method if method is None else method
    substeps = default_substeps if substeps is None else substeps
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise ConfigError(f"substeps must be an integer >= 1, got {substeps!r}")
    return float(duration_s), n_out, method, int(substeps), dt_s / substeps


def _integrate(prob: ClosedLoopProblem, n_out: int, h: float, substeps: int, method: str,
               record_every: int, model: QuadParams, threads: int | None, outs=None):
    """Run the compiled loop on ``prob``; returns the kernel's status tuple, the final state and
    the recorded arrays ``(z, u, setpoint, aux)`` (``outs``, when given, is written in place)."""
    n, ns = prob.z0.shape
    ctrl = prob.controller
    na = len(ctrl.aux_names)
    n_modes = int(getattr(ctrl, "n_modes", 1))
    p = prob.plant
    law = law_argument(ctrl.law)
    n_steps = n_out * substeps
    # mtree[drone]: RK4 substeps when ROS34PW2 redoes a step of the drone's tree at a mode change.
    mtree = np.ones(n, dtype=np.int64)
    if METHODS[method] == 2:
        # The smallest power of two that keeps RK4 stable on the tree's fastest thrust loop
        # (16 for the paper's drones at h = 10 ms).
        rates = prob.kernel.stiff_rates(law, prob.cp, p.params, p.thrust_gain, ns, _aux_size(ctrl))
        tree = prob.kernel.tree_ids(prob.order, prob.leader)
        tree_rate = np.zeros(n)
        np.maximum.at(tree_rate, tree, rates)
        need = np.maximum(1.0, h * tree_rate / ROSW_RK4_STABILITY)
        mtree = (2 ** np.ceil(np.log2(need) - 1e-12)).astype(np.int64)[tree]
        stage_t = (np.arange(n_steps)[:, None] + np.array([_kernel.ROSW_C2, _kernel.ROSW_C3])) * h
        ref_sr, ref_srd, _ = prob.reference_rows(stage_t.reshape(-1))
    else:
        ref_sr = ref_srd = np.zeros((1, 1, 3))
    mfb = int(mtree.max())
    # i / (2 mfb) * h: the same times, bit for bit, whatever power of two mfb is (batch = single).
    t_fine = np.arange(2 * mfb * n_steps + 2 * mfb + 1) / (2 * mfb) * h
    ref_r, ref_rd, ref_id = prob.reference_rows(t_fine)
    n_rec = n_out // record_every + 1
    if METHODS[method] == 0:
        cls, lin = _linear_parts(prob, h, model)
    else:
        cls = np.zeros(n, dtype=np.int64)
        lin = (np.zeros((1, ns, ns)),) * 3
    if outs is None:
        outs = (np.zeros((n_rec, n, ns)), np.zeros((n_rec, n, 4)), np.zeros((n_rec, n, 3)),
                np.zeros((n_rec, n, na)))
    out_z, out_u, out_sp, out_aux = outs
    z = prob.z0.copy()
    bounds = _thread_chunks(n, threads)
    kernel = prob.kernel
    if len(bounds) > 2 and kernel is _kernel:
        kernel = _kernel_variant(compiled=True)  # threaded stages: compiled in the session
    status, rec, drone, step, comp = kernel.run_kernel(
        law, METHODS[method], h, substeps, mfb, mtree, n_out, record_every, z,
        prob.order, bounds, prob.leader, ref_id, prob.offset,
        prob.x0_pos, prob.cp, p.params, p.thrust_gain, p.disturbance_N, p.disturbance_onset_s,
        ref_r, ref_rd, ref_sr, ref_srd, cls, n_modes, na, *lin, out_z, out_u, out_sp, out_aux)
    return status, rec, drone, step, comp, z, (out_z, out_u, out_sp, out_aux)


def _divergence_message(prob, status, drone, step, comp, z, dt_s) -> str:
    label = STATE_NAMES[comp] if comp < 12 else f"controller state {comp - 12}"
    why = "became non-finite" if status == _kernel.STATUS_NONFINITE else "left the valid range"
    return (f"drone {prob.names[drone]!r} diverged at t = {step * dt_s:.2f} s: "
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
        Run length [s]; default: the case's (disturbance: 40 s) or the reference's (25, 150, 250 s).
    dt_s : float
        Output step [s] (the paper's 0.01 s).
    case : {"nominal", "mass-mismatch", "thrust-gain", "disturbance"} or Case
        Plant case (the controllers keep the nominal model).
    substeps : int, optional
        Integration steps per output step (default from :data:`DEFAULT_INTEGRATION`).
    method : {"etd2", "rk4", "rosw"}, optional
        Fixed-step integrator (see :mod:`hiform._kernel`; default from
        :data:`DEFAULT_INTEGRATION`). ETD2 is stable for the stiff LQR-I, ROS34PW2 ("rosw")
        for the stiff thrust loop of SMC-PD.
    record_every : int
        Keep every k-th output sample (large formations).
    model : QuadParams
        Nominal drone (design model, and the plant unless the case changes it).
    plant_mass_kg : array_like, shape (N,), optional
        Per-drone plant masses overriding the case's (Monte Carlo).
    threads : int, optional
        Threads to split the drones over (default 1; see :func:`_thread_chunks` for when more
        pay). Results do not depend on it. More than one runs a kernel compiled in the session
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
        else (case_obj.default_duration_s or prob.reference.default_duration_s),
        dt_s, method, substeps, record_every)
    status, rec, drone, step, comp, z, outs = _integrate(prob, n_out, h, substeps, method,
                                                          int(record_every), model, threads)
    out_z, out_u, out_sp, out_aux = outs
    p = prob.plant
    na = len(ctrl.aux_names)
    if status == _kernel.STATUS_OK:
        exit_status = ExitStatus.SUCCESS
        message = f"reached t = {n_out * dt_s:g} s"
    else:
        exit_status = ExitStatus.DIVERGED
        message = _divergence_message(prob, status, drone, step, comp, z, dt_s)
    t = np.arange(rec) * (dt_s * record_every)
    settings = {
        "controller": getattr(ctrl, "name", "custom"),
        "controller_settings": ctrl.settings() if hasattr(ctrl, "settings") else {},
        "reference": prob.reference.name, "case": case_obj.name, "duration_s": float(duration_s),
        "dt_s": float(dt_s), "substeps": int(substeps), "method": method,
        "record_every": int(record_every), "hiform_version": hiform.__version__,
        "wall_time_s": time.perf_counter() - wall0,
        "compiled": prob.kernel is not _KERNEL_VARIANTS.get("python"),
    }
    return SimResult(
        t=t, x=out_z[:rec, :, :12], u=out_u[:rec], setpoint=out_sp[:rec], names=prob.names,
        leader=prob.leader, level=prob.level, offset_m=prob.offset, mass_kg=p.mass_kg.copy(),
        g=float(model.g), status=exit_status, message=message, settings=settings,
        aux={name: out_aux[:rec, :, k] for k, name in enumerate(ctrl.aux_names)} if na else {},
    )

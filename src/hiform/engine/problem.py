"""The closed loop as plain arrays: built once from the public objects, at the engine's edge.

:func:`closed_loop_problem` converts a formation, a controller, a reference and a case into a
:class:`ClosedLoopProblem`; :meth:`ClosedLoopProblem.drones` and
:meth:`ClosedLoopProblem.reference_rows` give the kernel's bundles
(:mod:`hiform.engine.bundles`). :func:`linear_parts` builds ETD2's matrices.
"""

from __future__ import annotations

import sys

from dataclasses import dataclass
from typing import Any

import numpy as np

from hiform._laws import is_cacheable, law_argument
from hiform.cases import Case, PlantArrays, get_case
from hiform.control.base import Controller, aux_size, validate_controller
from hiform.engine.bundles import Disturbance, Drones, Plant, Tree, make_eval, make_scratch
from hiform.errors import ConfigError, shown
from hiform.params import PAPER_PARAMS, QuadParams
from hiform.references import Reference, get_reference

__all__ = ["ClosedLoopProblem", "closed_loop_problem", "get_controller", "controller_from_reference",
           "linear_parts",
           "kernel_kind"]

_CONTROLLER_CACHE: dict[str, Controller] = {}


def get_controller(controller):
    """A controller from a name of :data:`hiform.control.CONTROLLERS` (designed once per
    process) or an object following :class:`hiform.control.base.ControllerProtocol`."""
    from hiform.control import CONTROLLERS

    if isinstance(controller, str):
        if controller in CONTROLLERS:
            if controller not in _CONTROLLER_CACHE:
                _CONTROLLER_CACHE[controller] = CONTROLLERS[controller]()
            return _CONTROLLER_CACHE[controller]
        if ":" in controller:
            return validate_controller(controller_from_reference(controller))
        raise ConfigError(f"unknown controller {shown(controller)}; valid: {', '.join(CONTROLLERS)}, "
                          f"or MODULE:FACTORY or path/to/file.py:FACTORY")
    return validate_controller(controller)


def _brief(exc: BaseException) -> str:
    """``Type: message`` of an exception from user code, cut to one short line."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= 160 else text[:140] + "..."


def controller_from_reference(ref: str):
    """The controller that ``MODULE:FACTORY`` or ``path/to/file.py:FACTORY`` makes: the factory
    is called without arguments and must return an object following
    :class:`hiform.control.base.ControllerProtocol` (checked by :func:`get_controller`).

    Examples
    --------
    >>> controller_from_reference("hiform.examples.custom_pd:make_controller").name
    'custom-pd'
    """
    import importlib
    import importlib.util
    from pathlib import Path

    where, _, attr = ref.rpartition(":")
    if not where or not attr:
        raise ConfigError(f"controller {shown(ref, 120)}: expected MODULE:FACTORY or path/to/file.py:FACTORY")
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise ConfigError(f"controller {shown(ref, 120)}: no file {shown(where)}")
        # Registered in sys.modules (importlib's recipe for a file import): a compiled law of
        # the module is found again by name when its cached kernel is loaded (hiform._laws).
        name = f"hiform_user_{path.stem}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:  # the user's code: any error, reported in one line
            del sys.modules[name]
            raise ConfigError(f"controller {shown(ref, 120)}: {where} failed to load: "
                              f"{_brief(exc)}") from None
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ConfigError(f"controller {shown(ref, 120)}: cannot import module {shown(where)}: "
                              f"{_brief(exc)}") from None
        except Exception as exc:  # the user's code: any error, reported in one line
            raise ConfigError(f"controller {shown(ref, 120)}: module {shown(where)} failed to load: "
                              f"{_brief(exc)}") from None
    factory = getattr(module, attr, None)
    if factory is None:
        raise ConfigError(f"controller {shown(ref, 120)}: {shown(where)} has no attribute {shown(attr)}")
    if not callable(factory):
        raise ConfigError(f"controller {shown(ref, 120)}: {shown(attr)} is not callable")
    try:
        return factory()
    except Exception as exc:  # the user's code: any error, reported in one line
        raise ConfigError(f"controller {shown(ref, 120)}: the factory raised "
                          f"{_brief(exc)}") from None


def _is_compiled(fn) -> bool:
    return hasattr(fn, "py_func") and hasattr(fn, "signatures")


def kernel_kind(law) -> str:
    """Which kernel variant runs ``law`` (:func:`hiform.engine.threads.kernel_variant`): the
    cached one for the built-in laws and keyed user laws (:func:`hiform._laws.law_argument`),
    else one compiled in the session, or plain Python."""
    if is_cacheable(law):
        return "cached"
    return "threaded" if _is_compiled(law) else "python"


@dataclass(frozen=True)
class ClosedLoopProblem:
    """Everything the kernel needs, as plain arrays (built once by :func:`closed_loop_problem`).

    Attributes
    ----------
    names : tuple of str
        Drone names.
    leader, order, level : ndarray, shape (N,)
        Leader index (-1: a root), leaders-first order, hierarchy level (root = 1).
    offset, x0_pos : ndarray, shape (N, 3)
        Offsets from the leader and initial positions [m].
    z0 : ndarray, shape (N, 12 + nc)
        Initial plant states and controller memories.
    cp : ndarray, shape (N, n_params)
        The controller's parameter rows.
    plant : PlantArrays
        The plant of each drone (the case applied).
    root_id, roots : ndarray
        The root number of each root (-1 for followers), and the roots' indices.
    controller : Controller
    references : tuple of Reference
        The reference of each root.
    kernel : str
        The kernel variant (:func:`kernel_kind`).
    """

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
    controller: Any
    references: tuple
    kernel: str

    @property
    def reference(self) -> Reference:
        """The reference of the first root (all roots share it in a plain simulation)."""
        return self.references[0]

    @property
    def n_states(self) -> int:
        return self.z0.shape[1]

    def drones(self, ref_id: np.ndarray) -> Drones:
        """The kernel's per-drone bundle, with ``ref_id`` from :meth:`reference_rows`."""
        p = self.plant
        # order as a writable array: the RK4 redo passes its own (writable) selections of drones
        # in its place, and one array type compiles the evaluation once.
        order = np.array(self.order, dtype=np.int64)
        return Drones(Tree(order, self.leader, ref_id, self.offset, self.x0_pos), self.cp,
                      Plant(p.params, p.thrust_gain),
                      Disturbance(p.disturbance_N, p.disturbance_onset_s))

    def distinct_references(self) -> tuple[list, np.ndarray]:
        """The distinct references (equal objects once, in order of first appearance) and the
        row of each root's reference among them."""
        rows: dict = {}
        distinct = []
        ref_row = np.empty(len(self.references), dtype=np.int64)
        for k, ref in enumerate(self.references):
            try:
                key = ("eq", ref)
                hash(key)
            except TypeError:
                key = ("id", id(ref))
            if key not in rows:
                rows[key] = len(distinct)
                distinct.append(ref)
            ref_row[k] = rows[key]
        return distinct, ref_row

    def reference_rows(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The distinct references at times ``t`` and which one each root follows.

        Returns ``(r, rd, ref_id)``: setpoints and their derivatives, two (K, M, 3) arrays for
        the K distinct references (equal reference objects are evaluated once: a batch of 1,000
        samples on the same curve stores it once), and ``ref_id`` (N,): the row of each root's
        reference, -1 for followers.
        """
        distinct, ref_row = self.distinct_references()
        evaluated = [ref.evaluate(t) for ref in distinct]
        ref_id = np.full(self.z0.shape[0], -1, dtype=np.int64)
        ref_id[self.roots] = ref_row[self.root_id[self.roots]]
        return (np.ascontiguousarray(np.stack([e[0] for e in evaluated])),
                np.ascontiguousarray(np.stack([e[1] for e in evaluated])), ref_id)

    def rhs(self, t: float, zflat: np.ndarray) -> np.ndarray:
        """Closed-loop derivative of the whole formation (for :func:`scipy.integrate.solve_ivp`)."""
        from hiform.engine.bundles import Grid
        from hiform.engine.threads import kernel_variant

        n, ns = self.z0.shape
        z = np.ascontiguousarray(zflat.reshape(n, ns))
        ref_r, ref_rd, ref_id = self.reference_rows(np.array([t]))
        na = aux_size(self.controller)
        ev = make_eval(n, ns, na)
        kernel_variant(self.kernel).rhs.eval_all(
            law_argument(self.controller.law), t, 0, z, self.drones(ref_id), Grid(ref_r, ref_rd, 2),
            ev, make_scratch(ns, na))
        return ev.F.reshape(-1)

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

        Central differences of :func:`hiform.engine.rhs.drone_rhs` with the setpoint held fixed;
        the laws are translation invariant, so the origin stands for every position.
        """
        from hiform.engine.threads import kernel_variant

        ns = self.n_states
        nc = ns - 12
        J = np.zeros((ns, ns))
        z = np.zeros(ns)
        fp, fm = np.zeros(ns), np.zeros(ns)
        law = law_argument(self.controller.law)
        zero3 = np.zeros(3)
        u, aux, ubuf = np.zeros(4), np.zeros(max(aux_size(self.controller), 1)), np.zeros(4)
        cp_row = np.ascontiguousarray(cp_row, dtype=float)
        plant_row = np.ascontiguousarray(plant_row, dtype=float)
        drone_rhs = kernel_variant(self.kernel).rhs.drone_rhs
        eps = 1e-6
        for k in range(ns):
            for sign, f in ((1.0, fp), (-1.0, fm)):
                z[k] = sign * eps
                fx, fc = np.zeros(12), np.zeros(nc)
                drone_rhs(law, 0.0, z[:12].copy(), z[12:].copy(), zero3, zero3, zero3, cp_row,
                          plant_row, float(gain), 0.0, np.inf, u, fx, fc, aux, ubuf)
                f[:12], f[12:] = fx, fc
            z[k] = 0.0
            J[:, k] = (fp - fm) / (2 * eps)
        return J


def closed_loop_problem(formation=None, controller="lqr-i", reference: str | Reference = "step",
                        *, case: str | Case = "nominal", model: QuadParams = PAPER_PARAMS,
                        plant_mass_kg: np.ndarray | None = None) -> ClosedLoopProblem:
    """Convert the public objects into the plain arrays of the closed loop (see
    :func:`hiform.simulate`)."""
    from hiform.formation import Formation, load_formation, paper_formation

    if formation is None:
        formation = paper_formation()
    elif not isinstance(formation, Formation):
        formation = load_formation(formation)
    ctrl = get_controller(controller)
    ref = get_reference(reference)
    plant = get_case(case).plant(formation, model)
    if plant_mass_kg is not None:
        masses = plant_masses(plant_mass_kg, formation.n_drones)
        params = plant.params.copy()
        params[:, 0] = masses
        plant = PlantArrays(params=params, thrust_gain=plant.thrust_gain,
                            disturbance_N=plant.disturbance_N,
                            disturbance_onset_s=plant.disturbance_onset_s)
    n = formation.n_drones
    nc = int(ctrl.n_ctrl_states)
    cp = np.ascontiguousarray(np.atleast_2d(np.asarray(ctrl.parameters(formation, model),
                                                       dtype=float)))
    if cp.shape[0] != n:
        raise ConfigError(f"controller {shown(ctrl.name)} returned parameters for {cp.shape[0]} "
                          f"drones, the formation has {n}")
    c0 = np.asarray(ctrl.initial_state(formation, model), dtype=float).reshape(n, nc)
    x0_pos = np.ascontiguousarray(np.asarray(formation.initial_position_m, dtype=float))
    z0 = np.zeros((n, 12 + nc))
    z0[:, 9:12] = x0_pos
    z0[:, 12:] = c0
    leader = np.ascontiguousarray(np.asarray(formation.leader, dtype=np.int64))
    roots = np.flatnonzero(leader < 0)
    root_id = np.full(n, -1, dtype=np.int64)
    root_id[roots] = np.arange(len(roots))
    return ClosedLoopProblem(
        names=tuple(formation.names), leader=leader,
        order=np.ascontiguousarray(np.asarray(formation.order, dtype=np.int64)),
        level=np.asarray(formation.level),
        offset=np.ascontiguousarray(np.asarray(formation.offset_m, dtype=float)), x0_pos=x0_pos,
        z0=z0, cp=cp, plant=plant, root_id=root_id, roots=roots, controller=ctrl,
        references=(ref,) * len(roots), kernel=kernel_kind(ctrl.law))


PLAUSIBLE_MASS_KG = (0.02, 50.0)
"""Plant masses outside this range draw a :class:`~hiform.errors.HiformWarning` (grams given
for kilograms?); the paper's drone weighs 0.8 kg (Table 1)."""


def plant_masses(plant_mass_kg, n: int) -> np.ndarray:
    """``plant_mass_kg`` as ``n`` per-drone masses [kg]: a scalar, or one mass per drone.

    Raises :class:`~hiform.errors.ConfigError` (one line: the parameter, the shape expected and
    the one given) for a wrong shape or a non-finite or non-positive mass; warns when a mass is
    outside :data:`PLAUSIBLE_MASS_KG`.
    """
    import warnings

    from hiform.errors import HiformWarning

    try:
        arr = np.asarray(plant_mass_kg, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"plant_mass_kg must be numbers [kg], got {str(plant_mass_kg)[:80]}") from None
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
        raise ConfigError(f"plant_mass_kg must be one mass per drone, shape ({n},), or a scalar; "
                          f"got shape {arr.shape}")
    masses = np.broadcast_to(arr, (n,))
    if not np.all(np.isfinite(masses)) or np.any(masses <= 0):
        raise ConfigError(f"plant_mass_kg must be finite and positive [kg], got "
                          f"{np.array2string(masses, threshold=6)[:80]}")
    lo, hi = PLAUSIBLE_MASS_KG
    if np.any(masses < lo) or np.any(masses > hi):
        span = (f"{masses.min():g} kg" if masses.min() == masses.max()
                else f"from {masses.min():g} to {masses.max():g} kg")
        warnings.warn(f"plant_mass_kg {span} lies outside "
                      f"{lo:g}-{hi:g} kg (masses are in kilograms; the paper's drone is 0.8 kg)",
                      HiformWarning, stacklevel=4)
    return masses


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
    n_modes = int(ctrl.n_modes)
    key = (prob.kernel, ctrl.name, cp_row.tobytes(), model_row.tobytes(), h)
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


def row_classes(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def linear_parts(prob: ClosedLoopProblem, h: float, model: QuadParams):
    """Linear parts of ETD2: one class per distinct controller parameter row, times its modes.

    The linear part is the closed-loop Jacobian of the *nominal* drone (the design model) at
    hover; what a robustness case changes in the plant stays in the explicit remainder, which is
    not stiff (the mass and thrust gain only scale the altitude loop). Returns ``(cls, (LT,
    E1T, E2T))``, the matrices stored transposed, (K, column, row): the kernel multiplies column
    by column.
    """
    uniq, cls = row_classes(prob.cp)
    model_row = model.as_array()
    mats = [m for row in uniq for m in _class_matrices(prob, np.ascontiguousarray(row), h, model_row)]
    return (np.ascontiguousarray(cls.reshape(-1).astype(np.int64)),
            tuple(np.ascontiguousarray(np.stack([m[k] for m in mats]).transpose(0, 2, 1))
                  for k in range(3)))

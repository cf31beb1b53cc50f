"""The controller protocol: everything the simulator relies on in a controller.

A controller is designed once and applied per drone. :class:`ControllerProtocol` states its parts;
:class:`Controller` is a base class that gives the optional ones their defaults, and
:class:`FunctionController` turns a bare law into a controller. :func:`validate_controller` checks
an object against the protocol with a one-line message, and :func:`aux_size` is the number of
``aux`` slots its law writes.

Parts of a controller
---------------------
name : str
    Name recorded in results (``SimResult.settings["controller"]``).
n_ctrl_states : int
    Size of the controller memory ``c`` (integrators, filter states); 0 for a memoryless law.
aux_names : tuple of str
    Names of the diagnostics the law writes into ``aux[0 : len(aux_names)]``, recorded in
    ``SimResult.aux`` under these names.
law : callable
    ``law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)``, the control law of one drone, held as a
    plain function (a ``staticmethod`` or an instance attribute, not a bound method). Inputs: time
    ``t`` [s]; the drone's state ``x`` (12,) in Eq. 7 order (index names in :mod:`hiform.dynamics`);
    its controller memory ``c`` (``n_ctrl_states``,); its position setpoint ``sp`` (3,) [m] and
    setpoint velocity ``spdot`` (3,) [m/s] (for a follower: its leader's position plus offset, and
    its leader's world velocity); its initial position ``x0`` (3,) [m]; its parameter row ``cp``
    (``n_params``,). Outputs, written in place: the commanded input ``u`` (4,) ``[T, Mx, My, Mz]``
    [N, N m], the memory derivative ``cdot`` (``n_ctrl_states``,), and ``aux`` (:func:`aux_size`,).
    The law must be pure: no I/O, no randomness, no state kept anywhere but ``c``. Decorate it with
    :func:`hiform._jit.njit` (or ``numba.njit``) and it is compiled into the simulation kernel,
    which is cached on disk for the next process (:mod:`hiform._laws`); a plain Python function
    also works, on a slower path.
parameters(formation, model) -> ndarray, shape (N, n_params)
    The designed gains of every drone of ``formation`` (a :class:`~hiform.formation.Formation`), as
    plain numbers for the kernel; ``model`` is the nominal :class:`~hiform.params.QuadParams`.
initial_state(formation, model) -> ndarray, shape (N, n_ctrl_states)
    The controller memory at t = 0 (default: zeros).
settings() -> dict
    The resolved settings, JSON-serialisable, recorded in ``SimResult.settings``
    (default: ``{"name": name}``).
n_modes : int
    Number of linearisation modes of the law (default 1). A law whose local linear part changes
    with its state (SMC-PD: each channel saturated or not, 16 modes) tells the integrator which
    mode it is in, so that the linear part used for the stiff step is that mode's.
mode_parameters(cp_row, mode) -> ndarray, shape (n_params,)
    The parameter row whose Jacobian at hover is the closed loop in ``mode`` (0 <= mode <
    n_modes); default: ``cp_row`` unchanged.

memory_matrix(cp_row) -> ndarray, shape (n_ctrl_states, n_ctrl_states), or None
    For the sampled-data mode: the Jacobian of ``cdot`` with respect to ``c`` when the memory is
    linear in itself with the law's inputs held (integrators, LTI filters); the loop then advances
    the memory over a period by its exact zero-order hold, ``c += (int_0^T exp(A s) ds) cdot``.
    Default None: the memory is integrated over the period from ``cdot`` by RK4, with the state,
    setpoint and time of the sample held.
sampled(period_s) -> controller
    For the sampled-data mode: the controller to run at sample period ``period_s`` (LQR-I: gains
    from ``control.dlqr``); default: the controller itself.

The mode slot: when ``n_modes > 1`` the law writes its current mode, as a float, into
``aux[len(aux_names)]``, the slot after its diagnostics. The simulator allocates
``len(aux_names) + (1 if n_modes > 1 else 0)`` slots (:func:`aux_size`) and does not record the
mode slot in results.

The memory is explicit, so the very same law runs in :func:`hiform.simulate`, in a batch, and
inside one drone's process. ``hiform/examples/custom_pd.py`` (``hiform examples --copy DIR``) shows a user-defined
controller.
"""

from __future__ import annotations

from collections.abc import Mapping

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Protocol, runtime_checkable

import numpy as np

from hiform.errors import ConfigError

if TYPE_CHECKING:
    from hiform.formation import Formation
    from hiform.params import QuadParams

__all__ = ["ControllerProtocol", "Controller", "FunctionController", "validate_controller",
           "aux_size"]


@runtime_checkable
class ControllerProtocol(Protocol):
    """What the simulator relies on in a controller (the module docstring details every part).

    ``isinstance(obj, ControllerProtocol)`` checks that every part is present;
    :func:`validate_controller` also checks their types and says which one is wrong.
    """

    name: str
    n_ctrl_states: int
    aux_names: tuple[str, ...]
    n_modes: int
    law: Callable[..., None]

    def parameters(self, formation: Formation, model: QuadParams) -> np.ndarray:
        """Parameter rows of every drone, shape (N, n_params)."""
        ...

    def initial_state(self, formation: Formation, model: QuadParams) -> np.ndarray:
        """Controller memory at t = 0, shape (N, n_ctrl_states)."""
        ...

    def settings(self) -> dict[str, Any]:
        """Resolved settings, JSON-serialisable."""
        ...

    def mode_parameters(self, cp_row: np.ndarray, mode: int) -> np.ndarray:
        """Parameter row whose hover Jacobian is the closed loop in ``mode``."""
        ...


class Controller:
    """Base class of controllers, with the defaults of the protocol's optional parts.

    Subclasses set :attr:`name`, :attr:`n_ctrl_states`, :attr:`aux_names` and :attr:`law`
    (``law = staticmethod(my_law)``) and implement :meth:`parameters`; a law with several
    linearisation modes also sets :attr:`n_modes` and overrides :meth:`mode_parameters`.
    """

    name: str = "controller"
    n_ctrl_states: int = 0
    aux_names: tuple[str, ...] = ()
    n_modes: int = 1
    law: Callable[..., None]

    def parameters(self, formation: Formation, model: QuadParams) -> np.ndarray:  # pragma: no cover
        """Parameter rows of every drone, shape (N, n_params); subclasses implement it."""
        raise NotImplementedError

    def initial_state(self, formation: Formation, model: QuadParams) -> np.ndarray:
        """Controller memory at t = 0: zeros, shape (N, n_ctrl_states)."""
        return np.zeros((formation.n_drones, self.n_ctrl_states))

    def settings(self) -> dict[str, Any]:
        """The resolved settings of this controller, JSON-serialisable, for SimResult.settings."""
        return {"name": self.name}

    def mode_parameters(self, cp_row: np.ndarray, mode: int) -> np.ndarray:
        """The parameter row of ``mode``: ``cp_row`` unchanged (one mode, the law's own)."""
        return cp_row

    def memory_matrix(self, cp_row: np.ndarray) -> np.ndarray | None:
        """The memory's own Jacobian for the sampled-data mode; None: integrate it by RK4."""
        return None

    def sampled(self, period_s: float):
        """The controller to run at sample period ``period_s``: this one."""
        return self


@dataclass(frozen=True, eq=False)
class FunctionController(Controller):
    """A controller made of a user law and a fixed parameter row shared by all drones.

    Parameters
    ----------
    law : callable
        ``law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)`` as in the module docstring.
    params : array_like, mapping or dataclass
        The parameter row ``cp`` every drone receives (one zero when empty). A mapping
        (``{"kp": 0.3, ...}``) or a dataclass instance gives the row in its order and its
        names, which :meth:`settings` records (with the values) in ``SimResult.settings``.
    n_ctrl_states : int
        Size of the controller memory.
    name : str
        Name recorded in results.
    aux_names : tuple of str
        Names of the diagnostics the law writes into ``aux``.

    Examples
    --------
    >>> def hover(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    ...     u[0] = cp[0]
    >>> ctrl = validate_controller(FunctionController(law=hover, params=[7.848]))
    >>> ctrl.n_modes, aux_size(ctrl)
    (1, 0)
    """

    law: Callable[..., None] = None  # type: ignore[assignment]
    params: Any = ()
    n_ctrl_states: int = 0
    name: str = "custom"
    aux_names: tuple[str, ...] = ()

    def named_params(self) -> dict[str, float] | None:
        """The parameters by name when :attr:`params` is a mapping or a dataclass, else None."""
        import dataclasses

        if dataclasses.is_dataclass(self.params) and not isinstance(self.params, type):
            return {f.name: float(getattr(self.params, f.name)) for f in dataclasses.fields(self.params)}
        if isinstance(self.params, Mapping):
            return {str(k): float(v) for k, v in self.params.items()}
        return None

    def parameters(self, formation: Formation, model: QuadParams | None = None) -> np.ndarray:
        """:attr:`params` as the row of every drone, shape (N, n_params)."""
        named = self.named_params()
        values = list(named.values()) if named is not None else self.params
        row = np.atleast_1d(np.asarray(values, dtype=np.float64))
        if row.size == 0:
            row = np.zeros(1)
        return np.tile(row, (formation.n_drones, 1))

    def settings(self) -> dict[str, Any]:
        """Name, parameters (by name when given so) and memory size, JSON-serialisable."""
        named = self.named_params()
        params = named if named is not None else [float(v) for v in np.atleast_1d(
            np.asarray(self.params, dtype=np.float64))]
        compiled = hasattr(self.law, "py_func")
        return {"name": self.name, "params": params, "n_ctrl_states": int(self.n_ctrl_states),
                "aux_names": list(self.aux_names), "law": getattr(self.law, "__name__", repr(self.law)),
                "compiled": compiled}


_PROTOCOL_METHODS = ("parameters", "initial_state", "settings", "mode_parameters")


def _is_count(value: Any, lowest: int) -> bool:
    return (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
            and value >= lowest)


def validate_controller(obj: Any) -> Any:
    """Check that ``obj`` follows the controller protocol, and return it.

    Parameters
    ----------
    obj : object
        A controller (a :class:`Controller` or any object with the parts of
        :class:`ControllerProtocol`).

    Returns
    -------
    object
        ``obj`` itself.

    Raises
    ------
    ConfigError
        With one line naming the first part that is missing or wrong, e.g. ``controller <...> does
        not follow hiform's controller protocol: missing 'parameters'``.

    Examples
    --------
    >>> validate_controller(object())  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    hiform.errors.ConfigError: controller <object ...> does not follow ... protocol: missing 'name' ...
    """
    def fail(what: str) -> ConfigError:
        shown = repr(obj)
        if len(shown) > 120 or "\n" in shown:
            shown = f"<{type(obj).__module__}.{type(obj).__qualname__} object>"
        return ConfigError(f"controller {shown} does not follow hiform's controller protocol: {what} "
                           "(see hiform.control.base)")

    for part in ("name", "n_ctrl_states", "aux_names", "n_modes", "law", *_PROTOCOL_METHODS):
        if not hasattr(obj, part):
            raise fail(f"missing {part!r}")
    if not isinstance(obj.name, str):
        raise fail(f"'name' must be a str, got {obj.name!r}")
    if not _is_count(obj.n_ctrl_states, 0):
        raise fail(f"'n_ctrl_states' must be an integer >= 0, got {obj.n_ctrl_states!r}")
    names = obj.aux_names
    if not isinstance(names, (tuple, list)) or not all(isinstance(a, str) for a in names):
        raise fail(f"'aux_names' must be a tuple of str, got {names!r}")
    if not _is_count(obj.n_modes, 1):
        raise fail(f"'n_modes' must be an integer >= 1, got {obj.n_modes!r}")
    for part in ("law", *_PROTOCOL_METHODS):
        if not callable(getattr(obj, part)):
            raise fail(f"{part!r} is not callable, got {getattr(obj, part)!r}")
    return obj


def aux_size(ctrl: ControllerProtocol) -> int:
    """Number of ``aux`` slots the law of ``ctrl`` writes: its diagnostics, plus the mode slot.

    Parameters
    ----------
    ctrl : ControllerProtocol
        A controller.

    Returns
    -------
    int
        ``len(ctrl.aux_names) + (1 if ctrl.n_modes > 1 else 0)``.
    """
    return len(ctrl.aux_names) + (1 if ctrl.n_modes > 1 else 0)

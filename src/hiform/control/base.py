"""The controller protocol shared by every control law in hiform.

A controller is designed once and applied per drone. It has three parts:

* ``law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)`` -- the control law of one drone. Inputs:
  time ``t`` [s]; the drone's state ``x`` (12,) in Eq. 7 order; its controller memory ``c``
  (``n_ctrl_states``,); its position setpoint ``sp`` (3,) [m] and setpoint velocity ``spdot``
  (3,) [m/s] (for a follower: its leader's position plus offset, and its leader's world velocity);
  its initial position ``x0`` (3,) [m]; its parameter row ``cp`` (``n_params``,). Outputs, written
  in place: the commanded input ``u`` (4,) ``[T, Mx, My, Mz]``, the controller memory derivative
  ``cdot`` (``n_ctrl_states``,), and diagnostics ``aux`` (``len(aux_names)``,). The law must be
  pure: no I/O, no randomness, no state kept anywhere but ``c``.
  Decorate it with :func:`hiform._jit.njit` (or ``numba.njit``) and it is compiled into the
  simulation kernel; a plain Python function also works, on a slower path.
* ``parameters(formation, model)`` -> ``(N, n_params)`` float array: the designed gains of every
  drone, as plain numbers for the kernel.
* ``initial_state(formation, model)`` -> ``(N, n_ctrl_states)``: the controller memory at t = 0.

The memory is explicit, so the very same law runs in :func:`hiform.simulate`, in a batch, and
inside one drone's process. ``examples/custom_pd.py`` shows a user-defined controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

__all__ = ["Controller", "FunctionController"]


class Controller:
    """Base class documenting the protocol (see the module docstring)."""

    name: str = "controller"
    n_ctrl_states: int = 0
    aux_names: tuple[str, ...] = ()
    n_modes: int = 1
    law: Callable

    def mode_parameters(self, cp_row: np.ndarray, mode: int) -> np.ndarray:
        return cp_row

    def parameters(self, formation, model) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def initial_state(self, formation, model) -> np.ndarray:
        return np.zeros((formation.n_drones, self.n_ctrl_states))

    def settings(self) -> dict[str, Any]:
        """The resolved settings of this controller, JSON-serialisable, for SimResult.settings."""
        return {"name": self.name}


@dataclass(frozen=True, eq=False)
class FunctionController(Controller):
    """A controller made of a user law and a fixed parameter row shared by all drones.

    Parameters
    ----------
    law : callable
        ``law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)`` as in the module docstring.
    params : array_like
        The parameter row ``cp`` every drone receives.
    n_ctrl_states : int
        Size of the controller memory.
    name : str
        Name recorded in results.
    """

    law: Callable = None  # type: ignore[assignment]
    params: Any = ()
    n_ctrl_states: int = 0
    name: str = "custom"
    aux_names: tuple[str, ...] = ()

    def parameters(self, formation, model):
        row = np.atleast_1d(np.asarray(self.params, dtype=np.float64))
        if row.size == 0:
            row = np.zeros(1)
        return np.tile(row, (formation.n_drones, 1))


def aux_size(ctrl) -> int:
    """Slots the law writes: its diagnostics, plus one for its mode when it has several."""
    return len(ctrl.aux_names) + (1 if ctrl.n_modes > 1 else 0)


def validate_controller(ctrl):
    """``ctrl`` if it follows the protocol (temporary; see the formation branch)."""
    from hiform.errors import ConfigError
    for part in ("law", "parameters", "n_ctrl_states", "aux_names", "n_modes", "mode_parameters",
                 "initial_state", "settings", "name"):
        if not hasattr(ctrl, part):
            raise ConfigError(f"controller {ctrl!r} does not follow hiform's controller protocol: "
                              f"missing {part!r}")
    return ctrl

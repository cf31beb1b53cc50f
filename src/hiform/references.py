"""Leader references (Table 3 of the paper) and user-defined ones.

A reference gives the root drone's world position setpoint ``r(t)`` and its time derivative
``r'(t)``, both shape ``(len(t), 3)`` [m, m/s], as absolute setpoints in the paper's world frame
(x, y, z up; left-handed, see :mod:`hiform.dynamics`).

Table 3 writes the trig argument as ``2*pi*0.05*T``; the paper's results come from an angular
frequency of 0.05 rad/s (docs/paper-notes.md). ``"eight"`` and ``"spiral"`` are what the paper flew;
``"eight-printed"`` and ``"spiral-printed"`` are Table 3 as printed (2*pi*0.05 rad/s).
In all of them z steps from 0 to 10 m at t = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from hiform.errors import ConfigError, shown

__all__ = [
    "Reference", "StepReference", "EightReference", "SpiralReference", "CallableReference",
    "REFERENCES", "PAPER_DURATIONS_S", "get_reference",
]


class Reference:
    """Base class of leader references: subclasses implement :meth:`evaluate`."""

    name: str = "reference"
    default_duration_s: float = 25.0

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Setpoint and its derivative at times ``t`` (M,): two arrays of shape (M, 3)."""
        raise NotImplementedError

    def __call__(self, t):
        return self.evaluate(np.atleast_1d(np.asarray(t, dtype=np.float64)))


@dataclass(frozen=True)
class StepReference(Reference):
    """Step change at ``t_step_s`` from the origin to ``target_m`` (Table 3: (2, 4, 10) m at 0 s).

    The step's derivative (a Dirac impulse) is not passed on: ``r'(t) = 0``.
    """

    target_m: tuple[float, float, float] = (2.0, 4.0, 10.0)
    t_step_s: float = 0.0
    name: str = "step"
    default_duration_s: float = 25.0

    def evaluate(self, t):
        t = np.asarray(t, dtype=np.float64)
        r = np.zeros((t.size, 3))
        r[t >= self.t_step_s] = np.asarray(self.target_m, dtype=np.float64)
        return r, np.zeros((t.size, 3))


@dataclass(frozen=True)
class EightReference(Reference):
    r"""The 8 curve (lemniscate of Gerono) of Table 3.

    .. math:: x = -a_x\cos\omega t,\quad y = a_y \sin\omega t\cos\omega t,\quad z = z_r

    with :math:`a_x = 0.25` m, :math:`a_y = 10` m, and :math:`\omega` = 0.05 rad/s as the paper
    flew it (``omega_rad_s=2*pi*0.05`` is Table 3 as printed).
    """

    omega_rad_s: float = 0.05
    amplitude_x_m: float = 0.25
    amplitude_y_m: float = 10.0
    altitude_m: float = 10.0
    name: str = "eight"
    default_duration_s: float = 150.0

    def evaluate(self, t):
        t = np.asarray(t, dtype=np.float64)
        w = self.omega_rad_s
        c, s = np.cos(w * t), np.sin(w * t)
        r = np.stack([-self.amplitude_x_m * c, self.amplitude_y_m * s * c,
                      np.full_like(t, self.altitude_m)], axis=-1)
        rdot = np.stack([self.amplitude_x_m * w * s, self.amplitude_y_m * w * np.cos(2 * w * t),
                         np.zeros_like(t)], axis=-1)
        return r, rdot


@dataclass(frozen=True)
class SpiralReference(Reference):
    r"""The arithmetic (Archimedean) spiral of Table 3.

    .. math:: x = a t\cos\omega t,\quad y = a t\sin\omega t,\quad z = z_r

    with :math:`a = 0.05` m/s and :math:`\omega` = 0.05 rad/s as flown (2*pi*0.05 as printed).
    """

    omega_rad_s: float = 0.05
    rate_m_s: float = 0.05
    altitude_m: float = 10.0
    name: str = "spiral"
    default_duration_s: float = 250.0

    def evaluate(self, t):
        t = np.asarray(t, dtype=np.float64)
        w, a = self.omega_rad_s, self.rate_m_s
        c, s = np.cos(w * t), np.sin(w * t)
        r = np.stack([a * t * c, a * t * s, np.full_like(t, self.altitude_m)], axis=-1)
        rdot = np.stack([a * c - a * t * w * s, a * s + a * t * w * c, np.zeros_like(t)], axis=-1)
        return r, rdot


@dataclass(frozen=True)
class CallableReference(Reference):
    """A user-defined reference from a function of time.

    ``fn(t)`` takes an array of times (M,) and returns either positions (M, 3), or a pair
    ``(positions, velocities)``. Without velocities the derivative is taken by central
    differences with step ``fd_step_s``.
    """

    fn: Callable = None  # type: ignore[assignment]
    name: str = "custom"
    default_duration_s: float = 25.0
    fd_step_s: float = 1e-6

    def __post_init__(self):
        if not callable(self.fn):
            raise ConfigError(f"CallableReference needs a callable, got {shown(self.fn)}")

    def _positions(self, t):
        out = self.fn(t)
        if isinstance(out, tuple):
            return out
        return out, None

    def evaluate(self, t):
        t = np.asarray(t, dtype=np.float64)
        r, rdot = self._positions(t)
        r = np.asarray(r, dtype=np.float64).reshape(t.size, 3)
        if rdot is None:
            h = self.fd_step_s
            rp = np.asarray(self._positions(t + h)[0], dtype=np.float64).reshape(t.size, 3)
            rm = np.asarray(self._positions(t - h)[0], dtype=np.float64).reshape(t.size, 3)
            rdot = (rp - rm) / (2 * h)
        rdot = np.asarray(rdot, dtype=np.float64).reshape(t.size, 3)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(rdot))):
            raise ConfigError(f"reference {shown(self.name)} returned non-finite values")
        return r, rdot


REFERENCES: dict[str, Callable[[], Reference]] = {
    "step": StepReference,
    "eight": EightReference,
    "spiral": SpiralReference,
    "eight-printed": lambda: EightReference(omega_rad_s=2 * math.pi * 0.05, name="eight-printed"),
    "spiral-printed": lambda: SpiralReference(omega_rad_s=2 * math.pi * 0.05, name="spiral-printed"),
}
"""References by the names users type."""

PAPER_DURATIONS_S = {"step": 25.0, "eight": 150.0, "spiral": 250.0,
                     "eight-printed": 150.0, "spiral-printed": 250.0}


def get_reference(reference: str | Reference | Callable) -> Reference:
    """A :class:`Reference` from a name of :data:`REFERENCES`, a Reference, or a callable."""
    if isinstance(reference, Reference):
        return reference
    if isinstance(reference, str):
        try:
            return REFERENCES[reference]()
        except KeyError:
            raise ConfigError(
                f"unknown reference {shown(reference)}; valid: {', '.join(REFERENCES)}") from None
    if callable(reference):
        return CallableReference(fn=reference)
    raise ConfigError(f"reference must be a name, a Reference or a callable, got {shown(reference)}")

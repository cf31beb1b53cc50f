r"""Rotors: what the four motors deliver of the input a law commands.

The paper's plant takes the commanded input :math:`u = [T, M_x, M_y, M_z]` as it is. A real
quadcopter makes it with four rotors, each pushing between zero and its maximum thrust, each
spinning up and down with a lag. With :class:`Rotors` (sampled-data runs) the plant receives what
the rotors deliver:

1. **Allocation.** At each control sample the commanded input is turned into four rotor thrusts
   by the inverse of the mixer (Eq. 3, plus, or Eq. 4, cross;
   :func:`hiform.dynamics.unmix`), :math:`f_{cmd} = M^{-1} u`.
2. **Noise** (optional). Each rotor's command is multiplied by :math:`1 + \sigma n`, :math:`n` a
   standard normal keyed by (seed, drone, rotor, sample index): the same seed, the same draws,
   in a batch and in the runtime alike.
3. **Saturation.** Each rotor's command is clipped to :math:`[0, T_{max}]` on its own, with
   :math:`T_{max} = (T/W)\, m g / 4` from the thrust-to-weight ratio :math:`T/W` of the whole
   drone. *No priority* between the collective thrust and the moments: when a rotor saturates,
   both are deformed as the clipped rotor thrusts make them (a simple rule, and the one a mixer
   without an allocation layer has; autopilots' "air mode" or attitude-first allocations keep the
   moments at the expense of thrust).
4. **Lag.** Each rotor follows its clipped command as a first-order lag with time constant
   :math:`\tau`: :math:`\dot f = (f_{cmd} - f)/\tau`, integrated exactly over each plant step
   (the command is held), :math:`f(t_0 + s) = f_{cmd} + (f(t_0) - f_{cmd}) e^{-s/\tau}`. The
   rotors start at rest (zero thrust).

The plant then receives :math:`u_{plant} = M f` (the thrust-gain and disturbance cases act on its
thrust as before). ``thrust_to_weight = inf`` with ``tau_s = 0`` and ``noise = 0`` is the ideal
plant itself (no allocation at all: negative rotor thrust allowed, as in the paper), bit for bit.

Typical values, as a guide and not a measurement of the paper's drone (which the paper does not
give): small quadcopters are built with a thrust-to-weight ratio of about 2 to 4, and their motors
and propellers respond with time constants of a few to a few tens of milliseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hiform.errors import ConfigError, shown

__all__ = ["Rotors", "as_rotors"]

_MIXERS = ("plus", "cross")


@dataclass(frozen=True, slots=True, kw_only=True)
class Rotors:
    """The actuator model (module docstring).

    Attributes
    ----------
    thrust_to_weight : float
        :math:`T/W`, all four rotors at full thrust over the drone's weight (inf: unbounded rotors,
        negative thrust allowed: no allocation).
    tau_s : float
        Rotor time constant :math:`\\tau` [s] (0: the rotors follow at once).
    noise : float
        Relative standard deviation :math:`\\sigma` of each rotor's thrust per control sample.
    mixer : {"plus", "cross"}
        Eq. 3 or Eq. 4.
    """

    thrust_to_weight: float = math.inf
    tau_s: float = 0.0
    noise: float = 0.0
    mixer: str = "plus"

    def __post_init__(self):
        for name, low in (("thrust_to_weight", 0.0), ("tau_s", 0.0), ("noise", 0.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or math.isnan(v):
                raise ConfigError(f"rotors {name} must be a number, got {shown(v)}")
            if v < low or (name == "thrust_to_weight" and v <= 0):
                raise ConfigError(f"rotors {name} must be {'positive' if name == 'thrust_to_weight' else '>= 0'}, "
                                  f"got {shown(v)}")
            if name != "thrust_to_weight" and not math.isfinite(v):
                raise ConfigError(f"rotors {name} must be finite, got {shown(v)}")
        if self.mixer not in _MIXERS:
            raise ConfigError(f"rotors mixer must be one of {', '.join(_MIXERS)}, got {shown(self.mixer)}")

    @property
    def ideal(self) -> bool:
        """Unbounded, instant and noiseless: the paper's plant."""
        return math.isinf(self.thrust_to_weight) and self.tau_s == 0.0 and self.noise == 0.0

    def as_dict(self) -> dict:
        return {"thrust_to_weight": float(self.thrust_to_weight), "tau_s": float(self.tau_s),
                "noise": float(self.noise), "mixer": self.mixer}


def as_rotors(rotors) -> Rotors | None:
    """``rotors`` as :class:`Rotors`, or None for the ideal plant (None, or an ideal Rotors)."""
    if rotors is None:
        return None
    if isinstance(rotors, dict):
        rotors = Rotors(**rotors)
    if not isinstance(rotors, Rotors):
        raise ConfigError(f"rotors must be a hiform.conditions.Rotors, got {shown(rotors)}")
    return None if rotors.ideal else rotors

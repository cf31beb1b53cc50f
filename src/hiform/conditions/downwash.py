r"""Downwash: the jet below a drone pushes down the drones inside it (sampled-data runs).

A hovering rotor drives a jet of air downwards. The model, from momentum theory and the round
turbulent jet:

1. **The jet at the rotor.** The upper drone's four rotors (radius :math:`r` each) are taken as
   one disc of the same area, :math:`A = 4 \pi r^2`, radius :math:`R = 2 r`. Momentum theory
   (Leishman, *Principles of Helicopter Aerodynamics*, 2nd ed., 2006, ch. 2) gives the induced
   velocity :math:`v_i = \sqrt{T / (2 \rho A)}` at the disc and :math:`2 v_i` in the far wake,
   whose momentum flux is the thrust :math:`T`.
2. **The jet below.** Below the disc the wake is a round turbulent jet (Pope, *Turbulent Flows*,
   2000, §5.1): self-similar, its momentum flux :math:`\int \rho u^2 dA = T` conserved, a
   Gaussian profile :math:`u(d, \Delta z) = u_c e^{-d^2/b^2}` (:math:`d` the horizontal distance
   from the jet's axis), its width growing linearly, :math:`b = R + c\,\Delta z`. Pope's
   spreading rate :math:`S = r_{1/2}/z \approx 0.094` gives :math:`c = S / \sqrt{\ln 2} \approx
   0.113`; conserving the momentum flux, :math:`u_c = \sqrt{2 T / (\rho \pi)} / b`, which is
   :math:`2 v_i` at the disc (:math:`b = R`) and decays as :math:`1 / \Delta z` far below, with
   the constant 6.3 against the measured 5.8 of round jets (the Gaussian's approximation).
3. **The force on the lower drone.** The lower drone (its rotors again a disc of radius
   :math:`R`) is taken to absorb the momentum of the jet through its disc, as a plate normal to a
   jet does (:math:`F = \int \rho u^2 dA`, the textbook jet-impingement force): integrating the
   Gaussian over the disc when coaxial, and keeping the Gaussian's fall-off away from the axis,

   .. math:: F = T \left(1 - e^{-2 R^2 / b^2}\right) e^{-2 d^2 / b^2},

   downwards (world frame), exact on the axis and, far below (:math:`b \gg R`), the point value
   :math:`\rho u^2 \pi R^2`. It is an *upper bound* of the thrust a rotor loses in a descending
   inflow (a rotor ingests the jet, it does not stop it), which suits a safety check.
4. **Range.** Zero unless the upper drone is above (:math:`0 < \Delta z \le` ``range_m``) and
   within :math:`d \le 3 b` (where the Gaussian has fallen to :math:`e^{-18}`). At the default
   10 m range the force on the axis is still 6.5 % of the upper drone's thrust: the cut is where
   the model stops, not where the jet does. The wind does not carry the jet in this model.

The thrust :math:`T` is what the upper drone's plant receives at the start of the plant step
(its rotors' with :class:`~hiform.conditions.Rotors`), clipped at zero; the force is computed
once per plant step from the positions at its start and held over it. The paper gives no rotor
radius: ``rotor_radius_m`` defaults to 0.127 m (10-inch propellers), the size a 0.8 kg drone with
0.2 m arms carries (450-size frames fly 10-inch propellers on 0.225 m arms; two adjacent rotors of
the plus frame, 0.28 m apart, fit 0.14 m at most). With it, a hovering paper drone's jet has
:math:`v_i = 4.0` m/s.

The loop finds the pairs by sorting the drones by x once per plant step and scanning, for each
drone, those within the largest horizontal reach :math:`3 (R + c\,` ``range_m``:math:`)` in x: the
cost is :math:`O(N \log N)` plus the pairs within that reach (:math:`O(N^2)` only when every
drone is within reach of every other, as in a dense column).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hiform.errors import ConfigError, shown

__all__ = ["Downwash", "as_downwash", "SPREAD", "AIR_DENSITY", "downwash_force", "induced_velocity"]

AIR_DENSITY = 1.225
"""Sea-level air density [kg/m³] (ISA)."""
SPREAD = 0.094 / math.sqrt(math.log(2.0))
"""Growth of the Gaussian jet width per metre below the disc, :math:`c = S/\\sqrt{\\ln 2}`."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Downwash:
    """The downwash model (module docstring).

    Attributes
    ----------
    rotor_radius_m : float
        Each rotor's radius :math:`r` [m] (the equivalent disc's radius is :math:`2r`).
    range_m : float
        Largest height below a drone its jet acts [m].
    spread : float
        Jet width growth :math:`c` per metre.
    """

    rotor_radius_m: float = 0.127
    range_m: float = 10.0
    spread: float = SPREAD

    def __post_init__(self):
        for name in ("rotor_radius_m", "range_m", "spread"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"downwash {name} must be a positive number, got {shown(v)}")

    @property
    def disc_radius_m(self) -> float:
        return 2.0 * self.rotor_radius_m

    def reach_m(self) -> float:
        """The largest horizontal distance at which the jet acts [m]."""
        return 3.0 * (self.disc_radius_m + self.spread * self.range_m)

    def as_dict(self) -> dict:
        return {"rotor_radius_m": float(self.rotor_radius_m), "range_m": float(self.range_m),
                "spread": float(self.spread)}


def as_downwash(downwash) -> Downwash | None:
    """``downwash`` as :class:`Downwash` (True: the defaults), or None (None, False: off)."""
    if downwash is None or downwash is False:
        return None
    if downwash is True:
        return Downwash()
    if isinstance(downwash, dict):
        downwash = Downwash(**downwash)
    if not isinstance(downwash, Downwash):
        raise ConfigError(f"downwash must be a hiform.conditions.Downwash, got {shown(downwash)}")
    return downwash


def induced_velocity(thrust_n: float, model: Downwash = Downwash(), rho: float = AIR_DENSITY) -> float:
    """Momentum theory's induced velocity at the disc, :math:`\\sqrt{T / (2 \\rho A)}` [m/s]."""
    return math.sqrt(max(thrust_n, 0.0) / (2.0 * rho * math.pi * model.disc_radius_m**2))


def downwash_force(thrust_n, dz_m, d_m, model: Downwash = Downwash()) -> np.ndarray:
    """The downward force [N] on a drone ``dz_m`` below and ``d_m`` beside one of thrust
    ``thrust_n`` [N] (broadcast; the formula of the module docstring, zero out of range)."""
    T = np.maximum(np.asarray(thrust_n, dtype=float), 0.0)
    dz = np.asarray(dz_m, dtype=float)
    d = np.asarray(d_m, dtype=float)
    R = model.disc_radius_m
    b = R + model.spread * np.maximum(dz, 0.0)
    f = T * (1.0 - np.exp(-2.0 * R * R / (b * b))) * np.exp(-2.0 * d * d / (b * b))
    inside = (dz > 0.0) & (dz <= model.range_m) & (d <= 3.0 * b)
    return np.where(inside, f, 0.0)

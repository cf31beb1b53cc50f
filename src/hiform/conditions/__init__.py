"""Flight conditions beyond the paper's ideal plant (sampled-data runs).

* :mod:`hiform.conditions.rotors` -- actuators: rotor thrusts from the mixer's inverse, clipped to
  what a rotor can give, first-order rotor lag, thrust noise.
* :mod:`hiform.conditions.air` -- steady wind (optional power-law profile), Dryden turbulence per
  drone (MIL-F-8785C), linear + quadratic drag against the air.
* :mod:`hiform.conditions.downwash` -- the jet below each drone pushing down the drones inside it.

:class:`Conditions` holds the three (each None: off) and is what :func:`hiform.simulate` takes
(``conditions=``); :data:`PRESETS` names three sets (see :data:`PRESETS`). With no conditions (the
default) the plant is the paper's: the inputs the laws command act at once, exactly, negative
thrust included, in still air.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from hiform.conditions.air import Air, as_air
from hiform.conditions.downwash import Downwash, as_downwash
from hiform.conditions.rotors import Rotors, as_rotors
from hiform.errors import ConfigError, shown

__all__ = ["Rotors", "as_rotors", "Air", "as_air", "Downwash", "as_downwash", "Conditions", "as_conditions",
           "PRESETS"]


@dataclass(frozen=True, slots=True, kw_only=True)
class Conditions:
    """The plant's conditions: ``rotors`` (:class:`Rotors`), ``air`` (:class:`Air`) and
    ``downwash`` (:class:`Downwash`); None (each's default): off, the paper's plant."""

    rotors: Rotors | None = None
    air: Air | None = None
    downwash: Downwash | None = None

    def __post_init__(self):
        object.__setattr__(self, "rotors", as_rotors(self.rotors))
        object.__setattr__(self, "air", as_air(self.air))
        object.__setattr__(self, "downwash", as_downwash(self.downwash))

    @property
    def ideal(self) -> bool:
        """Everything off: the paper's plant."""
        return self.rotors is None and self.air is None and self.downwash is None

    def replace(self, **changes) -> Conditions:
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return {"rotors": None if self.rotors is None else self.rotors.as_dict(),
                "air": None if self.air is None else self.air.as_dict(),
                "downwash": None if self.downwash is None else self.downwash.as_dict()}


PRESETS = {
    "ideal": Conditions(),
    "indoor": Conditions(rotors=Rotors(thrust_to_weight=3.0, tau_s=0.02), air=Air(), downwash=Downwash()),
    "outdoor": Conditions(rotors=Rotors(thrust_to_weight=2.5, tau_s=0.03, noise=0.02),
                          air=Air(wind_mps=(5.0, 0.0, 0.0), wind_exponent=1.0 / 7.0, turbulence="moderate"),
                          downwash=Downwash()),
}
"""Named conditions (docs/conditions.md gives the reasons):

* ``ideal`` -- the paper's plant: nothing on.
* ``indoor`` -- a flight hall: good rotors (thrust-to-weight 3, 20 ms time constant, no thrust
  noise), still air with the default drag (k1 = 0.2 N s/m, k2 = 0.015 N s^2/m^2), downwash with
  10-inch propellers.
* ``outdoor`` -- an open field: rotors of thrust-to-weight 2.5, 30 ms, 2 % thrust noise; a 5 m/s
  wind along x at 6 m with the 1/7 power-law profile, moderate Dryden turbulence (W20 = 30 kt)
  evaluated at 6 m, the default drag; downwash.
"""


def as_conditions(conditions) -> Conditions | None:
    """``conditions`` (a :class:`Conditions`, a preset's name, a dict of its fields, or None) as
    :class:`Conditions`, or None when everything is off."""
    if conditions is None:
        return None
    if isinstance(conditions, str):
        if conditions not in PRESETS:
            raise ConfigError(f"conditions preset must be one of {', '.join(PRESETS)}, got {shown(conditions)}")
        conditions = PRESETS[conditions]
    elif isinstance(conditions, dict):
        unknown = sorted(set(conditions) - {"rotors", "air", "downwash"})
        if unknown:
            raise ConfigError(f"conditions: unknown field {shown(unknown[0])} (rotors, air, downwash)")
        conditions = Conditions(**conditions)
    if not isinstance(conditions, Conditions):
        raise ConfigError(f"conditions must be a hiform.conditions.Conditions or a preset name, got "
                          f"{shown(conditions)}")
    return None if conditions.ideal else conditions

r"""The ground plane at z = 0: a contact, not a trap (sampled-data runs, ``ground=True``).

The paper flies without a ground: its drones start at z = 0 and LQR-I, which has no hover trim,
sinks below it first while its integrator builds up the weight. With a ground:

* **Resting.** A drone at z = 0 whose net vertical force points down (its thrust's vertical
  component :math:`T \cos\theta \cos\phi` at most its weight :math:`m g`) rests there: it does not
  sink, its velocities and rates are zero, it is held level (its legs stand on the plane) and it
  keeps its heading and its horizontal position (friction). Its controller keeps running: an
  integrator winds up on the ground exactly as it would on a real drone. When its thrust lifts it,
  it takes off from rest.
* **Touching down.** A drone that reaches z = 0 from above touches down. It **crashes** (stops
  there, its status ``crashed``, out of the formation from then on) when it comes down faster than
  :attr:`Ground.crash_speed_mps` or more tilted than :attr:`Ground.crash_tilt_deg`; otherwise it
  rests.

A drone whose motors were switched off (a ``motor-off`` fault) falls under gravity until it lands,
crashes, or the run ends (with or without a ground); its crash is the consequence of the requested
fault, not a failure of the run (:mod:`hiform.outcome`).

The defaults are a judgement, not a measurement: 2 m/s is about three times the landing speed
autopilots command (PX4's ``MPC_LAND_SPEED`` defaults to 0.7 m/s), a touchdown a small drone's
landing gear takes without damage; 30 degrees of tilt at touchdown puts a rotor tip into the
ground. Both are settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hiform.errors import ConfigError, shown

__all__ = ["Ground", "as_ground", "GROUND_CRASH_SPEED_MPS", "GROUND_CRASH_TILT_DEG"]

GROUND_CRASH_SPEED_MPS = 2.0
"""Default touchdown speed above which a drone crashes [m/s]."""

GROUND_CRASH_TILT_DEG = 30.0
"""Default tilt at touchdown above which a drone crashes [deg]."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Ground:
    """A ground plane at z = 0 (module docstring).

    Attributes
    ----------
    crash_speed_mps : float
        Touchdown speed (downward, world frame) above which a drone crashes [m/s].
    crash_tilt_deg : float
        Tilt :math:`\\arccos(\\cos\\theta\\cos\\phi)` at touchdown above which a drone crashes [deg].
    """

    crash_speed_mps: float = GROUND_CRASH_SPEED_MPS
    crash_tilt_deg: float = GROUND_CRASH_TILT_DEG

    def __post_init__(self):
        for name in ("crash_speed_mps", "crash_tilt_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"ground {name} must be a positive number, got {shown(v)}")
        if self.crash_tilt_deg > 90:
            raise ConfigError(f"ground crash_tilt_deg must be at most 90, got {shown(self.crash_tilt_deg)}")

    def limits(self) -> np.ndarray:
        """``[crash speed [m/s], crash tilt [rad]]``, the compiled loop's form."""
        return np.array([float(self.crash_speed_mps), math.radians(float(self.crash_tilt_deg))])

    def as_dict(self) -> dict:
        return {"crash_speed_mps": float(self.crash_speed_mps), "crash_tilt_deg": float(self.crash_tilt_deg)}


def as_ground(ground) -> Ground | None:
    """``ground`` as a :class:`Ground` or None: False/None for none, True for the defaults, a
    :class:`Ground` as it is."""
    if ground is None or ground is False:
        return None
    if ground is True:
        return Ground()
    if isinstance(ground, Ground):
        return ground
    if isinstance(ground, (bool, np.bool_)):
        return Ground() if ground else None
    raise ConfigError(f"ground must be True, False or a hiform.ground.Ground, got {shown(ground)}")

"""Flight conditions beyond the paper's ideal plant (sampled-data runs).

* :mod:`hiform.conditions.rotors` -- actuators: rotor thrusts from the mixer's inverse, clipped to
  what a rotor can give, first-order rotor lag, thrust noise.

With no conditions (the default) the plant is the paper's: the inputs the laws command act at
once, exactly, negative thrust included.
"""

from hiform.conditions.rotors import Rotors, as_rotors

__all__ = ["Rotors", "as_rotors"]

"""The robustness cases of Sec. VI of the paper, as data.

A case changes the *plant* only; the controllers keep the nominal model they were designed on.

* ``nominal``: every drone is the Table 1 drone.
* ``mass-mismatch`` (Eq. 35): plant mass 0.9, 1.0, 1.1, 1.2 kg on levels 1-4.
* ``thrust-gain`` (Eq. 36): the plant receives ``T_real = K T`` with K = 0.9, 0.8, 0.7, 0.6 on levels 1-4.
* ``disturbance`` (Sec. VI-B): ``T_real = T + S``, S stepping from 0 to -1 N at t = 15, 20, 25, 30 s
  on levels 1-4; the paper's run is 40 s.

Levels deeper than 4 take level 4's value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiform.errors import ConfigError, shown
from hiform.params import QuadParams, PAPER_PARAMS

__all__ = ["Case", "CASES", "get_case", "PlantArrays"]


@dataclass(frozen=True)
class PlantArrays:
    """Per-drone plant data for the kernel.

    Attributes
    ----------
    params : ndarray, shape (N, 8)
        Plant parameter vectors (:meth:`QuadParams.as_array` layout).
    thrust_gain : ndarray, shape (N,)
        K in ``T_real = K T + S``.
    disturbance_N : ndarray, shape (N,)
        Amplitude of the thrust step S [N].
    disturbance_onset_s : ndarray, shape (N,)
        Time the step S starts [s] (inf: never).
    """

    params: np.ndarray
    thrust_gain: np.ndarray
    disturbance_N: np.ndarray
    disturbance_onset_s: np.ndarray

    @property
    def mass_kg(self) -> np.ndarray:
        return self.params[:, 0]


def _by_level(values, level: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return values[np.minimum(np.asarray(level), len(values)) - 1]


@dataclass(frozen=True)
class Case:
    """A plant case: per-level mass, thrust gain and thrust disturbance step.

    Parameters
    ----------
    name : str
    mass_by_level_kg : tuple of float or None
        Plant mass per level (1, 2, ...); None keeps the model's mass.
    thrust_gain_by_level : tuple of float or None
        K per level; None means 1.
    disturbance_N : float
        Thrust step S [N] (0: none).
    disturbance_onset_by_level_s : tuple of float or None
        When S starts on each level [s].
    default_duration_s : float or None
        The run length the paper used for this case (None: the reference's).
    """

    name: str
    mass_by_level_kg: tuple | None = None
    thrust_gain_by_level: tuple | None = None
    disturbance_N: float = 0.0
    disturbance_onset_by_level_s: tuple | None = None
    default_duration_s: float | None = None

    def plant(self, formation, model: QuadParams = PAPER_PARAMS) -> PlantArrays:
        """Per-drone plant arrays of this case for ``formation``."""
        n = formation.n_drones
        level = np.asarray(formation.level)
        masses = (np.full(n, model.mass) if self.mass_by_level_kg is None
                  else _by_level(self.mass_by_level_kg, level))
        params = np.tile(model.as_array(), (n, 1))
        params[:, 0] = masses
        gain = (np.ones(n) if self.thrust_gain_by_level is None
                else _by_level(self.thrust_gain_by_level, level))
        dist = np.full(n, float(self.disturbance_N))
        onset = (np.full(n, np.inf) if self.disturbance_onset_by_level_s is None
                 else _by_level(self.disturbance_onset_by_level_s, level))
        return PlantArrays(params=params, thrust_gain=gain, disturbance_N=dist,
                           disturbance_onset_s=onset)


CASES = {
    "nominal": Case("nominal"),
    "mass-mismatch": Case("mass-mismatch", mass_by_level_kg=(0.9, 1.0, 1.1, 1.2)),
    "thrust-gain": Case("thrust-gain", thrust_gain_by_level=(0.9, 0.8, 0.7, 0.6)),
    "disturbance": Case("disturbance", disturbance_N=-1.0,
                        disturbance_onset_by_level_s=(15.0, 20.0, 25.0, 30.0),
                        default_duration_s=40.0),
}
"""The paper's cases by the names users type."""


def get_case(case: str | Case) -> Case:
    """A :class:`Case` from a name of :data:`CASES` or a Case."""
    if isinstance(case, Case):
        return case
    try:
        return CASES[case]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown case {shown(case)}; valid: {', '.join(CASES)}") from None

"""Performance metrics of a formation flight: pure functions of a :class:`~hiform.result.SimResult`.

What the paper reports (Section VI) and where it is computed here (module of the package in
brackets; every name below is importable from ``hiform.metrics`` itself):

* step-response characteristics as MATLAB's ``stepinfo`` on data (:func:`stepinfo`), used for the
  settling time of the potential energy ``t_PE`` (Table 4) [``stepinfo``];
* total kinetic and potential energy (Fig. 10), ``KE_max`` and ``t_PE`` and the indices of
  Eqs. 32-33 (:func:`kinetic_energy`, :func:`potential_energy`, :func:`ke_max`, :func:`t_pe`,
  :func:`energy_indices`) [``energy``];
* nominal and minimum distances between drones, Eq. 34 (Tables 5-7): :func:`nominal_distances`,
  :func:`min_distances`, :func:`close_pairs`, and :func:`min_separation` for large swarms
  [``distances``];
* mean tracking error (Fig. 8): :func:`mean_tracking_error`, :func:`level_error_stats`
  [``tracking``];
* the quadratic cost of Table 8: :func:`control_cost` [``cost``];
* whether a run ended settled, and why not (:func:`settling`) [``settling``];
* beyond the paper, what a network does: spacing errors, string stability, time below the safety
  distance (:func:`spacing_error`, :func:`string_stability`, :func:`time_below_safety`)
  [``spacing``];
* the headline metrics of a run as JSON-ready types: :func:`to_json_metrics` [``summary``].

Axis order follows :mod:`hiform.result`: ``(time, drone, component)``. Nothing here prints or
mutates its input.
"""

from hiform.metrics.cost import CostBreakdown, control_cost
from hiform.metrics.distances import (
    ClosePair,
    SAFETY_DISTANCE_M,
    MinSeparation,
    close_pairs,
    min_distances,
    min_separation,
    neighbour_pairs,
    nominal_distances,
    nominal_positions,
    pair_keys,
)
from hiform.metrics.energy import (
    EnergyIndices,
    energy_indices,
    ke_max,
    kinetic_energy,
    potential_energy,
    t_pe,
)
from hiform.metrics.settling import SETTLED_TOL_M, Settling, settling
from hiform.metrics.stepinfo import SETTLING_BANDS, StepInfo, stepinfo
from hiform.metrics.spacing import StringStability, spacing_error, string_stability, time_below_safety
from hiform.metrics.summary import to_json_metrics
from hiform.metrics.tracking import level_error_stats, mean_tracking_error, tracking_error

# Public names of the former single module that were never in __all__: still importable from here.
from hiform.metrics.cost import trapezoid  # noqa: F401
from hiform.metrics.stepinfo import SettlingBand  # noqa: F401

__all__ = [
    "StepInfo", "stepinfo", "SETTLING_BANDS",
    "kinetic_energy", "potential_energy", "ke_max", "t_pe", "EnergyIndices", "energy_indices",
    "pair_keys", "nominal_positions", "nominal_distances", "min_distances", "ClosePair",
    "close_pairs", "neighbour_pairs", "MinSeparation", "min_separation", "SAFETY_DISTANCE_M",
    "tracking_error", "mean_tracking_error", "level_error_stats",
    "CostBreakdown", "control_cost", "Settling", "settling", "SETTLED_TOL_M", "to_json_metrics",
    "spacing_error", "StringStability", "string_stability", "time_below_safety",
]

"""Headline metrics of a run as plain Python types, for JSON (``hiform run --json``, reports)."""

from __future__ import annotations

from typing import Any

import numpy as np

from hiform.metrics.distances import SAFETY_DISTANCE_M, min_distances, min_separation, neighbour_pairs
from hiform.metrics.spacing import string_stability
from hiform.metrics.energy import ke_max, t_pe
from hiform.metrics.settling import settling
from hiform.metrics.tracking import mean_tracking_error
from hiform.result import SimResult

__all__ = ["to_json_metrics"]


def _json_float(v: float) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def to_json_metrics(result: SimResult, *, max_all_pairs: int = 50) -> dict[str, Any]:
    """Headline metrics as plain Python types, ready for :func:`json.dumps`.

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    max_all_pairs : int, optional
        Up to this many drones ``d_min_m`` lists every pair; above it only neighbouring pairs
        (:func:`neighbour_pairs`: leader-follower edges and siblings).

    Returns
    -------
    dict
        ``KE_max_J``, ``t_PE_s`` (paper's :func:`stepinfo` defaults; None unless the potential
        energy stayed settled over the final window), ``settled`` and ``unsettled_reason``
        (:func:`hiform.metrics.settling`), ``d_min_m`` (``"A-B"`` ->
        m), ``min_separation_m`` (``{"distance_m", "pair", "time_s"}``, absent with one drone),
        ``time_below_safety_s`` and ``string_stability`` (:mod:`hiform.metrics.spacing`; with two
        drones or more),
        ``final_position_m`` (name -> ``[x, y, z]`` at the last sample) and ``mean_error_m``
        (name -> m). Non-finite values (a PE that never settles) become ``None``.
    """
    names = tuple(result.names)
    pairs = None if result.n_drones <= max_all_pairs else neighbour_pairs(result.leader)
    out: dict[str, Any] = {
        "KE_max_J": _json_float(ke_max(result)),
        # stepinfo needs two samples; a run that diverged at once has fewer.
        "t_PE_s": _json_float(t_pe(result)) if len(result.t) >= 2 else None,
        "d_min_m": {k: _json_float(v) for k, v in min_distances(result, pairs).items()},
    }
    verdict = settling(result)
    out["settled"] = verdict.settled
    out["unsettled_reason"] = verdict.reason
    if result.n_drones >= 2:
        sep = min_separation(result)
        out["min_separation_m"] = {"distance_m": _json_float(sep.distance_m), "pair": sep.pair,
                                   "time_s": _json_float(sep.time_s)}
        dt = float(result.t[1] - result.t[0]) if result.t.size >= 2 else 0.0
        out["time_below_safety_s"] = float(np.count_nonzero(sep.per_sample < SAFETY_DISTANCE_M) * dt)
        ss = string_stability(result)
        out["string_stability"] = {"peak_spacing_error_m": {str(k): _json_float(v) for k, v in ss.peak_m.items()},
                                   "ratio": {str(k): _json_float(v) for k, v in ss.ratio.items()},
                                   "stable": ss.stable}
    out["final_position_m"] = {n: [float(c) for c in result.pos_w[-1, i]]
                               for i, n in enumerate(names)}
    out["mean_error_m"] = {n: float(e) for n, e in zip(names, mean_tracking_error(result))}
    return out

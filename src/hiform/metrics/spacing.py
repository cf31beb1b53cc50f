"""What a network does to a formation, beyond the paper's metrics: string stability, the time
spent below the safety distance, the worst separation.

* :func:`spacing_error`: each follower's distance from where the formation puts it relative to
  its own leader, :math:`|p_i - p_{leader(i)} - o_i|` (T, N) [m] (NaN for the root and for
  failed drones);
* :func:`string_stability`: the peak spacing error of each level, and the ratio of level k + 1's
  to level k's down the hierarchy; the formation is *string stable* on this run when no ratio
  exceeds 1 (errors do not grow as they travel down);
* :func:`time_below_safety`: how long the closest pair was closer than the safety distance [s].
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hiform.metrics.distances import SAFETY_DISTANCE_M, min_separation
from hiform.result import SimResult

__all__ = ["spacing_error", "StringStability", "string_stability", "time_below_safety"]


def spacing_error(result: SimResult) -> np.ndarray:
    """Distance of each follower from its leader's position plus its offset (T, N) [m]; NaN for
    the root and where a drone or its leader had failed."""
    leader = np.asarray(result.leader)
    p = result.pos_w
    err = np.full(p.shape[:2], np.nan)
    f = np.flatnonzero(leader >= 0)
    err[:, f] = np.linalg.norm(p[:, f] - p[:, leader[f]] - np.asarray(result.offset_m)[f], axis=-1)
    live = result.live_mask() if hasattr(result, "live_mask") else None
    if live is not None:
        err[:, f] = np.where(live[:, f] & live[:, leader[f]], err[:, f], np.nan)
    return err


class StringStability(NamedTuple):
    """Peak spacing error per level and its growth down the hierarchy."""

    peak_m: dict
    """level (2, 3, ...) -> the largest spacing error of its drones over the run [m]."""
    ratio: dict
    """level k + 1 -> peak of level k + 1 / peak of level k (from level 3 on)."""
    stable: bool
    """No ratio above 1."""


def string_stability(result: SimResult) -> StringStability:
    """Peak spacing error of each follower level and its ratios down the hierarchy."""
    err = spacing_error(result)
    level = np.asarray(result.level, dtype=int)
    peak = {}
    for lv in sorted(set(level[level > 1].tolist())):
        e = err[:, level == lv]
        peak[lv] = float(np.nanmax(e)) if np.any(np.isfinite(e)) else float("nan")
    levels = sorted(peak)
    ratio = {b: peak[b] / peak[a] for a, b in zip(levels, levels[1:]) if peak[a] > 0}
    return StringStability(peak, ratio, all(r <= 1.0 for r in ratio.values()))


def time_below_safety(result: SimResult, distance_m: float = SAFETY_DISTANCE_M) -> float:
    """Time during which the closest pair of live drones was closer than ``distance_m`` [s]
    (sampled: the number of such samples times the sample spacing)."""
    if result.n_drones < 2 or result.t.size < 2:
        return 0.0
    sep = min_separation(result)
    dt = float(result.t[1] - result.t[0])
    return float(np.count_nonzero(sep.per_sample < distance_m) * dt)

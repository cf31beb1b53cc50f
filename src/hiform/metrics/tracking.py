"""Tracking error of each drone against its own setpoint (Fig. 8), and its statistics per level."""

from __future__ import annotations

import numpy as np

from hiform.result import SimResult

__all__ = ["tracking_error", "mean_tracking_error", "level_error_stats"]


def tracking_error(result: SimResult) -> np.ndarray:
    """Euclidean distance of each drone from its own setpoint, shape (T, N) [m]."""
    return np.linalg.norm(result.pos_w - result.setpoint, axis=-1)


def mean_tracking_error(result: SimResult) -> np.ndarray:
    r"""Mean distance of each drone from its setpoint (Fig. 8).

    .. math:: \bar e_i = \frac{1}{T} \sum_{k=1}^{T} |p_i(t_k) - r_i(t_k)|

    The arithmetic mean of the sampled errors ("the average of the error data points"), not a
    time-weighted average: equal for uniform sampling.

    Returns
    -------
    ndarray, shape (N,)
        Mean tracking error [m] in formation order.
    """
    return tracking_error(result).mean(axis=0)


def level_error_stats(result: SimResult) -> dict[int, dict[str, float]]:
    """Tracking-error statistics per hierarchy level.

    Returns
    -------
    dict of int to dict
        ``level -> {"mean_m", "max_m", "final_m", "n_drones"}``: mean over the level's drones
        and samples, maximum over them, mean over the level's drones of the last sample's error
        [m], and the number of drones (as a float, so the record is uniform).
    """
    err = tracking_error(result)
    level = np.asarray(result.level, dtype=int)
    out: dict[int, dict[str, float]] = {}
    for lv in np.unique(level):
        e = err[:, level == lv]
        out[int(lv)] = {"mean_m": float(e.mean()), "max_m": float(e.max()),
                        "final_m": float(e[-1].mean()), "n_drones": float(e.shape[1])}
    return out

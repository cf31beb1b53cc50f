"""Tracking error of each drone against its own setpoint (Fig. 8), and its statistics per level."""

from __future__ import annotations

import numpy as np

from hiform.result import SimResult

__all__ = ["tracking_error", "mean_tracking_error", "level_error_stats"]


def tracking_error(result: SimResult) -> np.ndarray:
    """Euclidean distance of each drone from its own setpoint, shape (T, N) [m]; NaN where the
    drone had failed (sampled runs with faults: :meth:`SimResult.live_mask`)."""
    err = np.linalg.norm(result.pos_w - result.setpoint, axis=-1)
    live = result.live_mask() if hasattr(result, "live_mask") else None
    return err if live is None else np.where(live, err, np.nan)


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
    return _nan_reduce(np.nanmean, tracking_error(result), axis=0)


def level_error_stats(result: SimResult) -> dict[int, dict[str, float]]:
    """Tracking-error statistics per hierarchy level.

    Returns
    -------
    dict of int to dict
        ``level -> {"mean_m", "max_m", "final_m", "n_drones"}``: mean over the level's drones
        and samples, maximum over them, mean over the level's drones of the last sample's error
        [m], and the number of drones (as a float, so the record is uniform); samples where a
        drone had failed are left out.
    """
    err = tracking_error(result)
    level = np.asarray(result.level, dtype=int)
    out: dict[int, dict[str, float]] = {}
    for lv in np.unique(level):
        e = err[:, level == lv]
        out[int(lv)] = {"mean_m": float(_nan_reduce(np.nanmean, e)), "max_m": float(_nan_reduce(np.nanmax, e)),
                        "final_m": float(_nan_reduce(np.nanmean, e[-1])), "n_drones": float(e.shape[1])}
    return out


def _nan_reduce(fn, a, axis=None):
    """``fn`` (a NaN-ignoring reduction) without NumPy's warning for all-NaN slices (drones that
    failed at once): those give NaN."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(a, axis=axis)

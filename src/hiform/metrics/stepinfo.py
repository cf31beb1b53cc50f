"""Step-response characteristics of sampled data, with MATLAB ``stepinfo`` semantics.

:func:`stepinfo` gives rise and settling times, overshoot and peak; the paper reads the settling
time of the potential energy, ``t_PE`` (Table 4, Eq. 33), from it (see :func:`hiform.metrics.t_pe`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["StepInfo", "stepinfo", "SETTLING_BANDS", "SettlingBand", "final_window_s"]

SettlingBand = Literal["step", "final", "peak-error"]
SETTLING_BANDS: tuple[str, ...] = ("step", "final", "peak-error")
"""Valid values of ``stepinfo(..., band=...)``."""


def final_window_s(duration_s: float) -> float:
    """The final window in which a settled run's signals stay in their band:
    ``max(1 s, 0.2 duration_s)`` (see :mod:`hiform.metrics.settling`)."""
    return max(1.0, 0.2 * float(duration_s))


@dataclass(frozen=True, slots=True, kw_only=True)
class StepInfo:
    """Step-response characteristics, as MATLAB's ``stepinfo`` returns them.

    Attributes
    ----------
    rise_time : float
        Time from the lower to the upper rise-time limit of the step [s] (interpolated).
    settling_time : float
        Time, on the axis of ``t``, after which the error stays inside the band [s]
        (interpolated); NaN if the last sample is outside the band.
    settling_min, settling_max : float
        Minimum / maximum of ``y`` once the response has risen (from the first sample at or past
        the upper rise-time limit).
    overshoot : float
        Percentage overshoot beyond ``y_final``, relative to ``|y_final - y_init|`` [%].
    undershoot : float
        Percentage undershoot beyond ``y_init`` against the step direction [%].
    peak : float
        Peak absolute value of ``y``.
    peak_time : float
        Time of ``peak`` [s] (a sample time).
    """

    rise_time: float
    settling_time: float
    settling_min: float
    settling_max: float
    overshoot: float
    undershoot: float
    peak: float
    peak_time: float


def _first_crossing_time(t: np.ndarray, y: np.ndarray, level: float, direction: float) -> float:
    """First time ``direction * (y - level) >= 0``, interpolated linearly with the sample before."""
    reached = np.flatnonzero(direction * (y - level) >= 0.0)
    if reached.size == 0:
        return float("nan")
    k = int(reached[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (level - y0) / (y1 - y0) * (t[k] - t[k - 1]))


def stepinfo(
    t: np.ndarray,
    y: np.ndarray,
    *,
    settling_threshold: float = 0.02,
    rise_time_limits: tuple[float, float] = (0.1, 0.9),
    y_final: float | None = None,
    y_init: float | None = None,
    band: SettlingBand = "step",
) -> StepInfo:
    r"""Rise time, settling time, overshoot and peak of sampled step-response data.

    MATLAB ``stepinfo(y, t, yfinal, yinit)`` data syntax, with linear interpolation between
    samples for the rise and settling times. The response has settled at the last time
    :math:`t_s` where

    .. math::

        |y(t) - y_\mathrm{final}| \le \mathrm{ST}\,\Delta \quad \text{for all } t \ge t_s,

    with ``ST = settling_threshold`` and the band reference :math:`\Delta` chosen by ``band``.
    This is how the paper obtains :math:`t_{PE}` (Table 4, Eq. 33).

    Parameters
    ----------
    t : ndarray, shape (T,)
        Strictly increasing sample times [s].
    y : ndarray, shape (T,)
        Response samples.
    settling_threshold : float, optional
        Fraction ST of :math:`\Delta` that defines the settling band (default 2 %).
    rise_time_limits : tuple of float, optional
        Fractions of the step ``y_final - y_init`` between which the rise time is measured.
    y_final : float, optional
        Steady-state value; defaults to the last sample (MATLAB's data syntax).
    y_init : float, optional
        Value before the step; defaults to the first sample ``y[0]``. MATLAB's data syntax
        uses 0 unless given; the two agree for responses that start at rest at 0, such as the
        potential energy of a formation lifting off from the ground. Pass ``y_init=0.0`` for
        MATLAB's exact default.
    band : {"step", "final", "peak-error"}, optional
        Band reference :math:`\Delta`:

        * ``"step"`` (default): :math:`|y_\mathrm{final} - y_\mathrm{init}|`, the definition
          in MATLAB's ``stepinfo`` reference ("the error stays below 2 % of
          :math:`|y_\mathrm{init} - y_\mathrm{final}|`");
        * ``"final"``: :math:`|y_\mathrm{final}|`, the classic textbook band and
          python-control's ``step_info``;
        * ``"peak-error"``: :math:`\max_t |y(t) - y_\mathrm{final}|`, the wording of some MATLAB
          releases' documentation ("2 % of the peak value of e(t)").

        For a response starting at 0, ``"step"`` and ``"final"`` coincide, and ``"peak-error"``
        coincides with them too unless the response overshoots by more than 100 % or undershoots.

    Returns
    -------
    StepInfo
        Frozen record of the characteristics. Times are on the axis of ``t`` (not shifted by
        ``t[0]``).

    Notes
    -----
    The settling time is interpolated at the last exit from the band: between the last sample
    outside the band and the next sample, the time where the linear interpolant of ``y`` crosses
    the band edge on the side where it left. On the paper's potential energy this gives
    7.6156 s, where python-control's ``step_info`` returns the next sample time (7.62 s). If no
    sample is outside the band the settling time is ``t[0]``; if the last one is, NaN.

    The rise time is the difference between the first crossings of
    ``y_init + rise_time_limits[k] * (y_final - y_init)``, each interpolated linearly.

    Overshoot and undershoot follow MATLAB: with the step direction
    :math:`s = \mathrm{sign}(y_\mathrm{final} - y_\mathrm{init})`,

    .. math::

        \mathrm{OS} = 100\,\frac{\max(0, \max_t s\,(y - y_\mathrm{final}))}
                               {|y_\mathrm{final} - y_\mathrm{init}|}, \qquad
        \mathrm{US} = 100\,\frac{\max(0, \max_t -s\,(y - y_\mathrm{init}))}
                               {|y_\mathrm{final} - y_\mathrm{init}|}.

    A zero step makes rise time, overshoot and undershoot NaN.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    >>> y = np.array([0.0, 1.2, 0.9, 1.05, 1.0, 1.0])
    >>> info = stepinfo(t, y)
    >>> round(info.settling_time, 6), round(info.overshoot, 6)
    (3.6, 20.0)
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or y.shape != t.shape:
        raise ValueError(f"t and y must be 1-D of equal length; got shapes {t.shape} and {y.shape}")
    if t.size < 2:
        raise ValueError("stepinfo needs at least two samples")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing")
    if not 0.0 <= settling_threshold < 1.0:
        raise ValueError(f"settling_threshold must lie in [0, 1); got {settling_threshold}")
    lo, hi = rise_time_limits
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"rise_time_limits must satisfy 0 <= lo < hi <= 1; got {rise_time_limits}")

    yf = float(y[-1]) if y_final is None else float(y_final)
    y0 = float(y[0]) if y_init is None else float(y_init)
    step = yf - y0
    err = np.abs(y - yf)
    if band == "step":
        ref = abs(step)
    elif band == "final":
        ref = abs(yf)
    elif band == "peak-error":
        ref = float(err.max())
    else:
        raise ValueError(f"unknown band {band!r}; valid bands are {', '.join(SETTLING_BANDS)}")
    tol = settling_threshold * ref

    # Settling time: interpolate at the last exit from the band.
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        settling_time = float(t[0])
    elif outside[-1] == t.size - 1:
        settling_time = float("nan")
    else:
        k = int(outside[-1])
        edge = yf + tol if y[k] > yf else yf - tol
        settling_time = float(t[k] + (edge - y[k]) / (y[k + 1] - y[k]) * (t[k + 1] - t[k]))

    ipk = int(np.argmax(np.abs(y)))
    peak, peak_time = float(abs(y[ipk])), float(t[ipk])

    if step == 0.0:
        nan = float("nan")
        return StepInfo(rise_time=nan, settling_time=settling_time, settling_min=nan,
                        settling_max=nan, overshoot=nan, undershoot=nan, peak=peak,
                        peak_time=peak_time)

    s = float(np.sign(step))
    t_lo = _first_crossing_time(t, y, y0 + lo * step, s)
    t_hi = _first_crossing_time(t, y, y0 + hi * step, s)
    risen = np.flatnonzero(s * (y - (y0 + hi * step)) >= 0.0)
    if risen.size:
        after = y[risen[0]:]
        settling_min, settling_max = float(after.min()), float(after.max())
    else:
        settling_min = settling_max = float("nan")
    overshoot = 100.0 * max(0.0, float(np.max(s * (y - yf)))) / abs(step)
    undershoot = 100.0 * max(0.0, float(np.max(-s * (y - y0)))) / abs(step)
    return StepInfo(rise_time=t_hi - t_lo, settling_time=settling_time,
                    settling_min=settling_min, settling_max=settling_max, overshoot=overshoot,
                    undershoot=undershoot, peak=peak, peak_time=peak_time)

"""Performance metrics of a formation flight: pure functions of a :class:`~hiform.result.SimResult`.

What the paper reports (Section VI) and where it is computed here:

* step-response characteristics as MATLAB's ``stepinfo`` on data (:func:`stepinfo`), used for the
  settling time of the potential energy ``t_PE`` (Table 4);
* total kinetic and potential energy (Fig. 10), ``KE_max`` and ``t_PE`` and the indices of
  Eqs. 32-33 (:func:`kinetic_energy`, :func:`potential_energy`, :func:`ke_max`, :func:`t_pe`,
  :func:`energy_indices`);
* nominal and minimum distances between drones, Eq. 34 (Tables 5-7): :func:`nominal_distances`,
  :func:`min_distances`, :func:`close_pairs`, and :func:`min_separation` for large swarms;
* mean tracking error (Fig. 8): :func:`mean_tracking_error`, :func:`level_error_stats`;
* the quadratic cost of Table 8: :func:`control_cost`.

Axis order follows :mod:`hiform.result`: ``(time, drone, component)``. Nothing here prints or
mutates its input.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np

from hiform._jit import njit
from hiform.control.lqr_integral import APPENDIX_B_Q_DIAG, APPENDIX_B_R_DIAG
from hiform.dynamics import POS, VX, VZ
from hiform.result import SimResult

__all__ = [
    "StepInfo", "stepinfo", "SETTLING_BANDS",
    "kinetic_energy", "potential_energy", "ke_max", "t_pe", "EnergyIndices", "energy_indices",
    "pair_keys", "nominal_positions", "nominal_distances", "min_distances", "ClosePair",
    "close_pairs", "neighbour_pairs", "MinSeparation", "min_separation",
    "tracking_error", "mean_tracking_error", "level_error_stats",
    "CostBreakdown", "control_cost", "to_json_metrics",
]

SettlingBand = Literal["step", "final", "peak-error"]
SETTLING_BANDS: tuple[str, ...] = ("step", "final", "peak-error")
"""Valid values of ``stepinfo(..., band=...)``."""

# Pairs are evaluated this many at a time in min_distances, to bound memory at (T, chunk).
_PAIR_CHUNK = 256


# ============================================================================ stepinfo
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


# ============================================================================ energies
def kinetic_energy(result: SimResult, *, per_drone: bool = False) -> np.ndarray:
    r"""Kinetic energy of the swarm, :math:`KE = \sum_i \tfrac12 m_i |v_i|^2` (Section VI).

    Parameters
    ----------
    result : SimResult or BatchResult
        Simulated flight; masses from ``result.mass_kg``. A batch gives a leading sample axis.
    per_drone : bool, optional
        Return each drone's energy instead of the total.

    Returns
    -------
    ndarray, shape (T,) or (T, N) (batch: (B, T) or (B, T, N))
        Translational kinetic energy [J]. The body velocity ``[vx vy vz]`` is the world velocity
        rotated into the body frame, so its norm is the speed.
    """
    v_b = result.x[..., VX:VZ + 1]
    ke = 0.5 * np.asarray(result.mass_kg)[..., np.newaxis, :] * np.einsum("...k,...k->...", v_b, v_b)
    return ke if per_drone else ke.sum(axis=-1)


def potential_energy(result: SimResult, *, per_drone: bool = False) -> np.ndarray:
    r"""Potential energy of the swarm, :math:`PE = \sum_i m_i g Z_i` (Section VI, Z up, 0 at Z = 0).

    Parameters
    ----------
    result : SimResult or BatchResult
        Simulated flight (a batch gives a leading sample axis).
    per_drone : bool, optional
        Return each drone's energy instead of the total.

    Returns
    -------
    ndarray, shape (T,) or (T, N) (batch: (B, T) or (B, T, N))
        Gravitational potential energy [J].
    """
    pe = np.asarray(result.mass_kg)[..., np.newaxis, :] * result.g * result.pos_w[..., 2]
    return pe if per_drone else pe.sum(axis=-1)


def ke_max(result: SimResult) -> float:
    """Peak of the total kinetic energy, :math:`KE_{max}` of Eq. 32 and Table 4 [J]."""
    return float(np.max(kinetic_energy(result)))


def t_pe(result: SimResult, **stepinfo_kwargs: Any) -> float:
    """Settling time of the total potential energy, :math:`t_{PE}` of Eq. 33 and Table 4 [s].

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    **stepinfo_kwargs
        Passed to :func:`stepinfo` (``settling_threshold``, ``band``, ...); the defaults
        reproduce the paper's MATLAB ``stepinfo`` call.
    """
    return stepinfo(result.t, potential_energy(result), **stepinfo_kwargs).settling_time


class EnergyIndices(NamedTuple):
    """Performance indices of Eqs. 32-33 [%]."""

    e_ke_pct: float
    """E_KE, Eq. 32."""
    e_pe_pct: float
    """E_PE, Eq. 33."""


def energy_indices(
    ke_max_lqr: float, ke_max_smc: float, t_pe_lqr: float, t_pe_smc: float
) -> EnergyIndices:
    r"""Kinetic and potential energy indices of Eqs. 32-33.

    .. math::

        E_{KE} = \frac{KE_{max,LQR} - KE_{max,SMC}}{KE_{max,LQR} + KE_{max,SMC}} \times 100\,\%,
        \qquad
        E_{PE} = \frac{t_{PE,LQR} - t_{PE,SMC}}{t_{PE,LQR}} \times 100\,\%.

    Parameters
    ----------
    ke_max_lqr, ke_max_smc : float
        Peak total kinetic energy with LQR-I and SMC-PD [J].
    t_pe_lqr, t_pe_smc : float
        Settling times of the total potential energy [s].

    Returns
    -------
    EnergyIndices
        ``(e_ke_pct, e_pe_pct)``; unpacks as a pair.

    Examples
    --------
    >>> idx = energy_indices(40.3168, 54.0619, 7.6156, 4.0202)  # Table 4, step
    >>> round(idx.e_ke_pct, 4), round(idx.e_pe_pct, 3)
    (-14.5638, 47.211)
    """
    e_ke = 100.0 * (ke_max_lqr - ke_max_smc) / (ke_max_lqr + ke_max_smc)
    e_pe = 100.0 * (t_pe_lqr - t_pe_smc) / t_pe_lqr
    return EnergyIndices(float(e_ke), float(e_pe))


# ============================================================================ distances
class _Tree(Protocol):
    names: Sequence[str]
    leader: Any
    offset_m: Any


def pair_keys(names: Sequence[str]) -> list[str]:
    """Keys ``"A-B"`` of every unordered pair, ``A`` before ``B`` in formation order.

    Examples
    --------
    >>> pair_keys(["L", "f1", "f2"])
    ['L-f1', 'L-f2', 'f1-f2']
    """
    n = len(names)
    return [f"{names[i]}-{names[j]}" for i in range(n) for j in range(i + 1, n)]


def _resolve_pairs(
    names: Sequence[str], pairs: Iterable[tuple[int | str, int | str]] | None
) -> list[tuple[int, int]]:
    n = len(names)
    if pairs is None:
        return [(i, j) for i in range(n) for j in range(i + 1, n)]
    out = []
    for a, b in pairs:
        i = names.index(a) if isinstance(a, str) else int(a)
        j = names.index(b) if isinstance(b, str) else int(b)
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise ValueError(f"invalid pair ({a!r}, {b!r}) for {n} drones")
        out.append((min(i, j), max(i, j)))
    return out


def nominal_positions(tree: _Tree) -> np.ndarray:
    """Nominal positions from the tree offsets: root at 0, follower = leader + offset.

    Parameters
    ----------
    tree : SimResult or formation-like
        Anything with ``leader`` (N,) ints (-1 for the root) and ``offset_m`` (N, 3).

    Returns
    -------
    ndarray, shape (N, 3)
        Positions relative to the root [m].
    """
    leader = np.asarray(tree.leader, dtype=int)
    offset = np.asarray(tree.offset_m, dtype=float)
    n = leader.size
    pos = np.full((n, 3), np.nan)

    def resolve(i: int, depth: int) -> np.ndarray:
        if depth > n:
            raise ValueError("the leader relation has a cycle")
        if np.isnan(pos[i, 0]):
            pos[i] = 0.0 if leader[i] < 0 else resolve(int(leader[i]), depth + 1) + offset[i]
        return pos[i]

    for i in range(n):
        resolve(i, 0)
    return pos


def nominal_distances(
    tree: _Tree, pairs: Iterable[tuple[int | str, int | str]] | None = None
) -> dict[str, float]:
    r"""Nominal distances :math:`d_{nom}` of Tables 5-7, Eq. 34 on the nominal positions.

    Parameters
    ----------
    tree : SimResult or formation-like
        Anything with ``names``, ``leader`` and ``offset_m``.
    pairs : iterable of (int or str, int or str), optional
        Pairs to report (indices or names); all pairs by default.

    Returns
    -------
    dict of str to float
        ``"A-B"`` -> :math:`|p_A - p_B|` [m], A before B in formation order.
    """
    names = tuple(tree.names)
    pos = nominal_positions(tree)
    return {f"{names[i]}-{names[j]}": float(np.linalg.norm(pos[i] - pos[j]))
            for i, j in _resolve_pairs(names, pairs)}


def _pair_minima(
    result: SimResult, pairs: list[tuple[int, int]]
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum distance over time of each pair and the sample index where it occurs."""
    p = result.pos_w
    d_min = np.empty(len(pairs))
    k_min = np.empty(len(pairs), dtype=int)
    for start in range(0, len(pairs), _PAIR_CHUNK):
        chunk = np.asarray(pairs[start:start + _PAIR_CHUNK], dtype=int).reshape(-1, 2)
        d = np.linalg.norm(p[:, chunk[:, 0]] - p[:, chunk[:, 1]], axis=-1)  # (T, chunk)
        k = np.argmin(d, axis=0)
        d_min[start:start + len(chunk)] = d[k, np.arange(len(chunk))]
        k_min[start:start + len(chunk)] = k
    return d_min, k_min


def min_distances(
    result: SimResult, pairs: Iterable[tuple[int | str, int | str]] | None = None
) -> dict[str, float]:
    r"""Minimum distance over the flight of each pair, :math:`d_{min}` of Tables 5-7.

    .. math::

        d_{p,q}(t) = \sqrt{(q_x - p_x)^2 + (q_y - p_y)^2 + (q_z - p_z)^2}, \qquad
        d_{min} = \min_k d_{p,q}(t_k) \quad \text{(Eq. 34)}.

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    pairs : iterable of (int or str, int or str), optional
        Pairs as indices or names; all pairs by default (N(N-1)/2 of them: for large swarms pass
        :func:`neighbour_pairs` or use :func:`min_separation`).

    Returns
    -------
    dict of str to float
        ``"A-B"`` -> minimum over the samples [m], A before B in formation order.
    """
    names = tuple(result.names)
    idx = _resolve_pairs(names, pairs)
    d_min, _ = _pair_minima(result, idx)
    return {f"{names[i]}-{names[j]}": float(d) for (i, j), d in zip(idx, d_min)}


class ClosePair(NamedTuple):
    """A pair that came closer than the safety distance."""

    pair: str
    """``"A-B"``."""
    distance_m: float
    """Minimum distance [m]."""
    time_s: float
    """Time of the minimum [s]."""


def close_pairs(
    result: SimResult,
    safety_distance_m: float = 0.5,
    pairs: Iterable[tuple[int | str, int | str]] | None = None,
) -> list[ClosePair]:
    """Pairs whose minimum distance is below ``safety_distance_m``, closest first.

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    safety_distance_m : float, optional
        Safety distance [m].
    pairs : iterable, optional
        As in :func:`min_distances`; all pairs by default.

    Returns
    -------
    list of ClosePair
        ``(pair, distance_m, time_s)`` sorted by increasing distance.
    """
    names = tuple(result.names)
    idx = _resolve_pairs(names, pairs)
    d_min, k_min = _pair_minima(result, idx)
    out = [ClosePair(f"{names[i]}-{names[j]}", float(d), float(result.t[k]))
           for (i, j), d, k in zip(idx, d_min, k_min) if d < safety_distance_m]
    return sorted(out, key=lambda c: c.distance_m)


def neighbour_pairs(leader: Sequence[int] | np.ndarray) -> list[tuple[int, int]]:
    """Neighbouring pairs of the tree: leader-follower edges and siblings, as ``(i, j)`` with i < j.

    Parameters
    ----------
    leader : array of int, shape (N,)
        Leader index of each drone (-1 for the root).

    Returns
    -------
    list of (int, int)
        Sorted, without duplicates.
    """
    leader = np.asarray(leader, dtype=int)
    out: set[tuple[int, int]] = set()
    for i, li in enumerate(leader):
        if li >= 0:
            out.add((min(i, int(li)), max(i, int(li))))
    for parent in np.unique(leader[leader >= 0]):
        kids = np.flatnonzero(leader == parent)
        out.update((int(a), int(b)) for ai, a in enumerate(kids) for b in kids[ai + 1:])
    return sorted(out)


@dataclass(frozen=True, slots=True, kw_only=True)
class MinSeparation:
    """Closest approach of any two drones.

    Attributes
    ----------
    distance_m : float
        Minimum over all pairs and evaluated samples [m].
    pair : str
        ``"A-B"`` of the closest pair, A before B in formation order.
    time_s : float
        Time of the closest approach [s].
    per_sample : ndarray, shape (K,)
        Minimum pairwise distance at each evaluated sample [m].
    t_s : ndarray, shape (K,)
        Times of the evaluated samples, ``result.t[::every]`` [s] (K = T when ``every == 1``).
    """

    distance_m: float
    pair: str
    time_s: float
    per_sample: np.ndarray
    t_s: np.ndarray


_BRUTE_FORCE_MAX_DRONES = 40


def trapezoid(y: np.ndarray, x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Trapezoid rule along ``axis`` (as :func:`scipy.integrate.trapezoid`, without importing SciPy)."""
    y = np.moveaxis(np.asarray(y, dtype=float), axis, 0)
    dx = np.diff(np.asarray(x, dtype=float)).reshape((-1,) + (1,) * (y.ndim - 1))
    return np.sum(dx * (y[1:] + y[:-1]) / 2.0, axis=0)


@njit
def _closest_pairs(p, dist, pair):
    """Closest pair of drones at every sample of ``p`` (T, N, 3): distance and indices (i < j)."""
    n_t, n = p.shape[0], p.shape[1]
    for s in range(n_t):
        best, bi, bj = np.inf, 0, 1
        for i in range(n):
            for j in range(i + 1, n):
                dx = p[s, i, 0] - p[s, j, 0]
                dy = p[s, i, 1] - p[s, j, 1]
                dz = p[s, i, 2] - p[s, j, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best:
                    best, bi, bj = d2, i, j
        dist[s] = math.sqrt(best)
        pair[s, 0] = bi
        pair[s, 1] = bj


def min_separation(result: SimResult, *, every: int = 1) -> MinSeparation:
    """Minimum distance between any two drones, with a k-d tree per sample.

    Each evaluated sample builds a :class:`scipy.spatial.cKDTree` of the positions and queries the
    nearest neighbour of every drone (``k=2``: itself and the nearest other), so the cost is
    O(N log N) per sample instead of the O(N^2) of all pairs; it scales to 10 000+ drones.
    Formations of at most 40 drones take all pairs of every sample in a compiled loop.

    Parameters
    ----------
    result : SimResult
        Simulated flight with at least two drones.
    every : int, optional
        Evaluate every ``every``-th sample (``result.t[::every]``).

    Returns
    -------
    MinSeparation
        Overall minimum, its pair and time, and the per-sample minima.
    """
    n = result.n_drones
    if n < 2:
        raise ValueError("min_separation needs at least two drones")
    if every < 1:
        raise ValueError(f"every must be >= 1; got {every}")
    samples = np.arange(0, result.t.size, every)
    per_sample = np.empty(samples.size)
    pair_at = np.empty((samples.size, 2), dtype=int)
    self_idx = np.arange(n)
    if n <= _BRUTE_FORCE_MAX_DRONES:
        # Small formations: all pairs of all samples at once is cheaper than a tree per sample.
        _closest_pairs(result.pos_w[::every], per_sample, pair_at)
    else:
        from scipy.spatial import cKDTree  # lazy: keeps `hiform run` start-up short

        for s, k in enumerate(samples):
            p = result.pos_w[k]
            dist, nbr = cKDTree(p).query(p, k=2)
            # With coincident points the query may list the other point first: take the other one.
            other = np.where(nbr[:, 0] != self_idx, nbr[:, 0], nbr[:, 1])
            d_other = np.where(nbr[:, 0] != self_idx, dist[:, 0], dist[:, 1])
            i = int(np.argmin(d_other))
            per_sample[s] = d_other[i]
            pair_at[s] = sorted((i, int(other[i])))
    s_min = int(np.argmin(per_sample))
    i, j = pair_at[s_min]
    return MinSeparation(distance_m=float(per_sample[s_min]),
                         pair=f"{result.names[i]}-{result.names[j]}",
                         time_s=float(result.t[samples[s_min]]), per_sample=per_sample,
                         t_s=result.t[samples].copy())


# ============================================================================ tracking error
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


# ============================================================================ Table 8 cost
@dataclass(frozen=True, slots=True, kw_only=True)
class CostBreakdown:
    """Quadratic cost of each drone, split as in Table 8.

    Attributes
    ----------
    from_e : ndarray, shape (N,)
        :math:`\\int e^T Q_e e\\,dt`, position error term.
    from_x : ndarray, shape (N,)
        :math:`\\int x^T Q_x x\\,dt`, state term (absolute position).
    from_u : ndarray, shape (N,)
        :math:`\\int u^T R u\\,dt`, input term (absolute thrust, not the deviation from hover).
    level : ndarray of int, shape (N,)
        Hierarchy level of each drone (for :meth:`per_level`).
    """

    from_e: np.ndarray
    from_x: np.ndarray
    from_u: np.ndarray
    level: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """Per-drone total, shape (N,)."""
        return self.from_e + self.from_x + self.from_u

    def per_level(self) -> dict[int, dict[str, float]]:
        """Mean per drone over the drones of each level, as Table 8 prints one value per group.

        Returns
        -------
        dict of int to dict
            ``level -> {"from_e", "from_x", "from_u", "total", "n_drones"}``.
        """
        out: dict[int, dict[str, float]] = {}
        for lv in np.unique(self.level):
            m = self.level == lv
            out[int(lv)] = {"from_e": float(self.from_e[m].mean()),
                            "from_x": float(self.from_x[m].mean()),
                            "from_u": float(self.from_u[m].mean()),
                            "total": float(self.total[m].mean()), "n_drones": float(m.sum())}
        return out

    def swarm_total(self) -> float:
        """Sum of the totals over all drones: the paper's quoted totals (NOTES.md, Table 8)."""
        return float(self.total.sum())


def control_cost(
    result: SimResult,
    q_diag: np.ndarray = APPENDIX_B_Q_DIAG,
    r_diag: np.ndarray = APPENDIX_B_R_DIAG,
) -> CostBreakdown:
    r"""Quadratic cost of each drone, as Table 8 is computed (NOTES.md, Errata).

    .. math::

        J_i = \int e_i^T Q_e e_i \,dt + \int x_i^T Q_x x_i \,dt + \int u_i^T R u_i \,dt,

    with :math:`e_i = r_i - p_i`, the error the controller integrates: setpoint minus position,
    except that where the result records the controller's own z reference (``aux["r_z"]``, LQR-I:
    the root's z setpoint after the prefilter :math:`1/(0.57 s + 1)`) that is used. Measured
    against the raw step instead, the leader's term is 2.6 times Table 8's. :math:`Q_x = \mathrm{diag}(q_{1..12})`,
    :math:`Q_e = \mathrm{diag}(q_{13..15})` and :math:`R = \mathrm{diag}(r)`. The caption of
    Table 8 writes derivatives of the signals, but its values are the integrals of the signals
    themselves (NOTES.md): the leader at Z = 10 m for 25 s gives :math:`10^3 \cdot 10^2 \cdot 25
    = 2.5 \times 10^6` (Table 8: 2.55E+06) and hover thrust gives :math:`(mg)^2 \cdot 25 \approx
    1540`. So ``x`` is the state with the absolute world position (not the error) and ``u`` the
    absolute input (not the deviation from hover). Integrals use the trapezoid rule over
    ``result.t``.

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    q_diag : ndarray, shape (15,), optional
        State weights in Eq. 7 order, then the weights of the three integral errors
        (Appendix B by default).
    r_diag : ndarray, shape (4,), optional
        Input weights (Appendix B by default).

    Returns
    -------
    CostBreakdown
        Per-drone terms; :meth:`CostBreakdown.per_level` gives Table 8's per-group values and
        :meth:`CostBreakdown.swarm_total` the quoted totals.
    """
    q_diag = np.asarray(q_diag, dtype=float)
    r_diag = np.asarray(r_diag, dtype=float)
    if q_diag.shape != (15,) or r_diag.shape != (4,):
        raise ValueError(f"q_diag must have shape (15,) and r_diag (4,); got {q_diag.shape}, "
                         f"{r_diag.shape}")
    ref = np.array(result.setpoint, dtype=float, copy=True)
    if "r_z" in result.aux:
        ref[..., 2] = result.aux["r_z"]
    e = ref - result.x[..., POS]
    from_e = trapezoid(np.sum(q_diag[12:15] * e * e, axis=-1), result.t, axis=0)
    from_x = trapezoid(np.sum(q_diag[:12] * result.x * result.x, axis=-1), result.t, axis=0)
    from_u = trapezoid(np.sum(r_diag * result.u * result.u, axis=-1), result.t, axis=0)
    return CostBreakdown(from_e=from_e, from_x=from_x, from_u=from_u,
                         level=np.asarray(result.level, dtype=int).copy())


# ============================================================================ JSON summary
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
        ``KE_max_J``, ``t_PE_s`` (paper's :func:`stepinfo` defaults), ``d_min_m`` (``"A-B"`` ->
        m), ``min_separation_m`` (``{"distance_m", "pair", "time_s"}``, absent with one drone),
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
    if result.n_drones >= 2:
        sep = min_separation(result)
        out["min_separation_m"] = {"distance_m": _json_float(sep.distance_m), "pair": sep.pair,
                                   "time_s": _json_float(sep.time_s)}
    out["final_position_m"] = {n: [float(c) for c in result.pos_w[-1, i]]
                               for i, n in enumerate(names)}
    out["mean_error_m"] = {n: float(e) for n, e in zip(names, mean_tracking_error(result))}
    return out

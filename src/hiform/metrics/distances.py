"""Distances between drones, Eq. 34 (Tables 5-7): nominal and minimum distances of pairs, pairs
closer than a safety distance, the minimum separation of a large swarm (k-d tree per sample), and
the neighbouring pairs of the tree.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from hiform._jit import njit
from hiform.result import SimResult

__all__ = [
    "pair_keys", "nominal_positions", "nominal_distances", "min_distances", "ClosePair",
    "close_pairs", "neighbour_pairs", "MinSeparation", "min_separation", "SAFETY_DISTANCE_M",
]

SAFETY_DISTANCE_M = 0.5
"""The paper's safety distance between two drones [m] (Sec. III: the offsets keep every pair at
least this far apart)."""

# Pairs are evaluated this many at a time in min_distances, to bound memory at (T, chunk).
_PAIR_CHUNK = 256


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
    """Minimum distance over time of each pair and the sample index where it occurs (failed
    drones left out: inf when a pair never had both drones live)."""
    p = live_positions(result)
    d_min = np.empty(len(pairs))
    k_min = np.empty(len(pairs), dtype=int)
    for start in range(0, len(pairs), _PAIR_CHUNK):
        chunk = np.asarray(pairs[start:start + _PAIR_CHUNK], dtype=int).reshape(-1, 2)
        d = np.linalg.norm(p[:, chunk[:, 0]] - p[:, chunk[:, 1]], axis=-1)  # (T, chunk)
        d = np.where(np.isnan(d), np.inf, d)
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


def live_positions(result: SimResult) -> np.ndarray:
    """World positions (T, N, 3), NaN where a drone had failed (:meth:`SimResult.live_mask`):
    separations count the live drones only."""
    live = result.live_mask() if hasattr(result, "live_mask") else None
    p = result.pos_w
    return p if live is None else np.where(live[..., None], p, np.nan)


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
    live = result.live_mask() if hasattr(result, "live_mask") else None
    if n <= _BRUTE_FORCE_MAX_DRONES:
        # Small formations: all pairs of all samples at once is cheaper than a tree per sample;
        # failed drones are NaN, which no comparison takes.
        _closest_pairs(live_positions(result)[::every], per_sample, pair_at)
    else:
        from scipy.spatial import cKDTree  # lazy: keeps `hiform run` start-up short

        for s, k in enumerate(samples):
            p = result.pos_w[k]
            ids = self_idx if live is None else np.flatnonzero(live[k])
            if live is not None:
                if ids.size < 2:
                    per_sample[s], pair_at[s] = np.inf, (0, 1)
                    continue
                p = p[ids]
            dist, nbr = cKDTree(p).query(p, k=2)
            self_idx_k = np.arange(len(ids))
            # With coincident points the query may list the other point first: take the other one.
            other = np.where(nbr[:, 0] != self_idx_k, nbr[:, 0], nbr[:, 1])
            d_other = np.where(nbr[:, 0] != self_idx_k, dist[:, 0], dist[:, 1])
            i = int(np.argmin(d_other))
            per_sample[s] = d_other[i]
            pair_at[s] = sorted((int(ids[i]), int(ids[other[i]])))
    s_min = int(np.argmin(per_sample))
    i, j = pair_at[s_min]
    return MinSeparation(distance_m=float(per_sample[s_min]),
                         pair=f"{result.names[i]}-{result.names[j]}",
                         time_s=float(result.t[samples[s_min]]), per_sample=per_sample,
                         t_s=result.t[samples].copy())



from hiform.formation.tree import neighbour_pairs  # noqa: E402  (one implementation)

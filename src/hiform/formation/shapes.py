"""Formations to start from: the paper's preset and generators of common shapes.

:func:`paper_formation` is the ten-drone tree of the paper (Table 2; the tree is in docs/paper-notes.md);
:func:`tree_formation`, :func:`chain_formation`, :func:`vee_formation`, :func:`line_formation` and
:func:`grid_formation` generate a shape of any size, and :func:`generate_formation` picks one by
the names users type (:data:`FORMATION_SHAPES`). Generated drones are named ``d0`` (the root),
``d1``, ... and start at their nominal positions, root at the origin.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hiform.errors import FormationError, shown
from hiform.formation.tree import Formation, check_n_drones

__all__ = [
    "FORMATION_SHAPES",
    "paper_formation",
    "tree_formation",
    "chain_formation",
    "vee_formation",
    "line_formation",
    "grid_formation",
    "generate_formation",
]


def paper_formation() -> Formation:
    """The formation of the paper: ten drones L, f1..f9 in four levels (Table 2, docs/paper-notes.md).

    ::

        L ── f1 ── f3, f4, f5   (offsets +1, +2, +3 in x)
         │         f4 ── f8     (+2)
         └── f2 ── f6, f7       (-1, -2)
                   f6 ── f9     (-2)

    Returns
    -------
    Formation
        Initial positions of Table 2 with z = 0.

    Examples
    --------
    >>> paper_formation().level.tolist()
    [1, 2, 2, 3, 3, 3, 3, 3, 4, 4]
    """
    tree = [  # name, leader, x offset, initial x (Table 2)
        ("L", None, 0.0, 0.0),
        ("f1", "L", 1.0, 1.0),
        ("f2", "L", -1.0, -1.0),
        ("f3", "f1", 1.0, 2.0),
        ("f4", "f1", 2.0, 3.0),
        ("f5", "f1", 3.0, 4.0),
        ("f6", "f2", -1.0, -2.0),
        ("f7", "f2", -2.0, -3.0),
        ("f8", "f4", 2.0, 5.0),
        ("f9", "f6", -2.0, -4.0),
    ]
    names = tuple(row[0] for row in tree)
    return Formation(
        names=names,
        leader=[-1 if lead is None else names.index(lead) for _, lead, _, _ in tree],
        offset_m=[[dx, 0.0, 0.0] for _, _, dx, _ in tree],
        initial_position_m=[[x0, 0.0, 0.0] for _, _, _, x0 in tree],
        description="Formation of the paper (Table 2): L, f1..f9 in four levels",
    )


# ---------------------------------------------------------------------- generators
def _check_shape_args(n_drones: Any, spacing_m: Any) -> None:
    if isinstance(n_drones, bool) or not isinstance(n_drones, (int, np.integer)) or n_drones < 1:
        raise FormationError(f"n_drones: expected an integer >= 1, got {shown(n_drones)}")
    check_n_drones(int(n_drones), "n_drones")
    if (
        isinstance(spacing_m, bool)
        or not isinstance(spacing_m, (int, float, np.number))
        or not math.isfinite(float(spacing_m))
        or spacing_m <= 0
    ):
        raise FormationError(f"spacing_m: expected a finite number > 0, got {shown(spacing_m)}")
    if not math.isfinite(float(spacing_m) * 2.0 * float(n_drones)):
        raise FormationError(f"spacing_m: {float(spacing_m):g} m for {n_drones} drones puts them beyond the numbers "
                             f"a position can hold")


def _from_offsets(leader: Sequence[int], offsets: np.ndarray, description: str) -> Formation:
    """A generated formation whose initial positions are its nominal positions (root at the origin)."""
    n = len(leader)
    width = len(str(n - 1))
    names = tuple(f"d{i:0{width}d}" if n > 10 else f"d{i}" for i in range(n))
    draft = Formation(
        names=names,
        leader=leader,
        offset_m=offsets,
        initial_position_m=np.arange(3 * n, dtype=float).reshape(n, 3),  # placeholder, unique
    )
    return Formation(
        names=names,
        leader=draft.leader,
        offset_m=draft.offset_m,
        initial_position_m=draft.nominal_position_m(),
        description=description,
    )


def tree_formation(n_drones: int, *, branching: int = 3, spacing_m: float = 1.0) -> Formation:
    """A breadth-first tree: drone ``i`` leads drones ``branching*i + 1 .. branching*i + branching``.

    Each level flies one row (``spacing_m``) further back in x; along y the followers of a drone are
    spread around it, parents centred over their followers, leaves ``spacing_m`` apart (a tidy tree
    layout). Any two drones are at least ``spacing_m`` apart, so no two share a nominal position.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    branching : int, optional
        Followers per leader (>= 1).
    spacing_m : float, optional
        Row and column spacing [m] (> 0).

    Returns
    -------
    Formation
        Drones ``d0`` (root) ... in breadth-first order; initial = nominal positions, root at the origin.

    Examples
    --------
    >>> f = tree_formation(4, branching=3)
    >>> f.offset_m[1:].tolist()
    [[-1.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [-1.0, 1.0, 0.0]]
    """
    _check_shape_args(n_drones, spacing_m)
    if isinstance(branching, bool) or not isinstance(branching, (int, np.integer)) or branching < 1:
        raise FormationError(f"branching: expected an integer >= 1, got {shown(branching)}")
    n, b = int(n_drones), int(branching)
    leader = [-1] + [(i - 1) // b for i in range(1, n)]
    kids = [list(range(b * i + 1, min(b * i + b, n - 1) + 1)) for i in range(n)]
    # Tidy layout in y slots: leaves take consecutive slots in depth-first order; a leader sits at
    # the mid-point of its first and last follower, so it lies inside its subtree's slot interval and
    # two drones of the same level (disjoint subtrees) are at least one slot apart.
    slot = np.zeros(n)
    next_leaf = 0
    stack: list[tuple[int, bool]] = [(0, False)]
    while stack:
        i, done = stack.pop()
        if not kids[i]:
            slot[i] = next_leaf
            next_leaf += 1
        elif done:
            slot[i] = 0.5 * (slot[kids[i][0]] + slot[kids[i][-1]])
        else:
            stack.append((i, True))
            stack.extend((c, False) for c in reversed(kids[i]))
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        offsets[i] = (-spacing_m, (slot[i] - slot[leader[i]]) * spacing_m, 0.0)
    return _from_offsets(leader, offsets, f"tree of {n} drones, branching {b}, spacing {spacing_m} m")


def chain_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A chain: every drone follows the previous one at ``-spacing_m`` in x.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Distance between consecutive drones [m] (> 0).

    Returns
    -------
    Formation
        Root ``d0`` at the origin; ``n_drones`` levels.

    Examples
    --------
    >>> chain_formation(3).initial_position_m[:, 0].tolist()
    [0.0, -1.0, -2.0]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    offsets = np.zeros((n, 3))
    offsets[1:, 0] = -spacing_m
    return _from_offsets([-1] + list(range(n - 1)), offsets,
                         f"chain of {n} drones, spacing {spacing_m} m")


def vee_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A vee: two chains from the root, going back-left (+y) and back-right (-y).

    Drones alternate between the arms: ``d1`` heads the left arm at ``(-s, +s, 0)`` from the root,
    ``d2`` the right arm at ``(-s, -s, 0)``, ``d3`` follows ``d1``, ``d4`` follows ``d2``, ...

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Step back and sideways between consecutive drones of an arm [m] (> 0).

    Returns
    -------
    Formation
        Root ``d0`` at the origin.

    Examples
    --------
    >>> vee_formation(5).initial_position_m[:, :2].tolist()
    [[0.0, 0.0], [-1.0, 1.0], [-1.0, -1.0], [-2.0, 2.0], [-2.0, -2.0]]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    leader = [-1] + [0 if i <= 2 else i - 2 for i in range(1, n)]
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        offsets[i] = (-spacing_m, spacing_m if i % 2 else -spacing_m, 0.0)
    return _from_offsets(leader, offsets, f"vee of {n} drones, spacing {spacing_m} m")


def line_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A line along x: every drone follows the root, at ``+s, -s, +2s, -2s, ...`` in x.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Distance between neighbours on the line [m] (> 0).

    Returns
    -------
    Formation
        Two levels (one if ``n_drones == 1``).

    Examples
    --------
    >>> line_formation(5).offset_m[:, 0].tolist()
    [0.0, 1.0, -1.0, 2.0, -2.0]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        offsets[i, 0] = ((i + 1) // 2) * spacing_m * (1 if i % 2 else -1)
    return _from_offsets([-1] + [0] * (n - 1), offsets, f"line of {n} drones, spacing {spacing_m} m")


def grid_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A grid of ``ceil(sqrt(n))`` columns, root at the front-left corner, rows chained.

    The first drone of each row follows the first drone of the row in front (``-s`` in x); within a
    row each drone follows its left neighbour (``-s`` in y, to the right). The last row may be partial.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Grid spacing [m] (> 0).

    Returns
    -------
    Formation
        Root ``d0`` at the origin.

    Examples
    --------
    >>> grid_formation(4).initial_position_m[:, :2].tolist()
    [[0.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [-1.0, -1.0]]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    cols = math.isqrt(n - 1) + 1 if n > 1 else 1
    leader = [-1]
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        row, col = divmod(i, cols)
        if col == 0:
            leader.append(i - cols)
            offsets[i, 0] = -spacing_m
        else:
            leader.append(i - 1)
            offsets[i, 1] = -spacing_m
    return _from_offsets(leader, offsets,
                         f"grid of {n} drones, {cols} columns, spacing {spacing_m} m")


#: Formation generators by the shape names users type.
FORMATION_SHAPES: dict[str, Callable[..., Formation]] = {
    "tree": tree_formation,
    "chain": chain_formation,
    "vee": vee_formation,
    "line": line_formation,
    "grid": grid_formation,
}


def generate_formation(shape: str, n_drones: int, *, branching: int = 3, spacing_m: float = 1.0) -> Formation:
    """Generate a formation of a named shape (a key of :data:`FORMATION_SHAPES`).

    Parameters
    ----------
    shape : {"tree", "chain", "vee", "line", "grid"}
        Shape name.
    n_drones : int
        Number of drones (>= 1).
    branching : int, optional
        Followers per leader; used by ``"tree"`` only.
    spacing_m : float, optional
        Spacing [m] (> 0).

    Returns
    -------
    Formation
        Initial positions equal to the nominal positions with the root at the origin, z = 0.

    Raises
    ------
    FormationError
        For an unknown shape (the message lists the valid ones), ``n_drones < 1`` or ``spacing_m <= 0``.

    Examples
    --------
    >>> generate_formation("vee", 7).depth
    4
    """
    make = FORMATION_SHAPES.get(shape)
    if make is None:
        raise FormationError(f"shape: unknown formation shape {shown(shape)} (valid: {', '.join(FORMATION_SHAPES)})")
    if shape == "tree":
        return make(n_drones, branching=branching, spacing_m=spacing_m)
    return make(n_drones, spacing_m=spacing_m)

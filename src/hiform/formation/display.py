"""Showing a formation: a text tree (:func:`format_formation`) and a top view (:func:`plot_formation`).

Matplotlib is imported by :func:`plot_formation` only, when it is called, so that the formation
package stays free of plotting at import.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hiform.formation.tree import Formation

__all__ = ["format_formation", "plot_formation"]


def _fmt_vec(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(c):+g}" if c != 0 else "0" for c in v) + ")"


def format_formation(formation: Formation) -> str:
    """A human-readable tree of the formation (levels, leaders, offsets, initial positions, gains).

    Parameters
    ----------
    formation : Formation
        The formation.

    Returns
    -------
    str
        Several lines, one per drone, drawn as a tree.

    Examples
    --------
    >>> from hiform.formation import chain_formation
    >>> print(format_formation(chain_formation(2)))  # doctest: +NORMALIZE_WHITESPACE
    2 drones, 2 levels: chain of 2 drones, spacing 1.0 m
    d0       level 1  root                initial (0, 0, 0)
    └── d1   level 2  offset (-1, 0, 0)   initial (-1, 0, 0)
    """
    f = formation
    lines = []
    rows: list[tuple[str, int]] = []
    stack: list[tuple[int, str, str]] = [(f.root, "", "")]
    while stack:
        i, head, tail = stack.pop()
        rows.append((head + f.names[i], i))
        kids = f.children(i)
        for k in reversed(range(len(kids))):
            last = k == len(kids) - 1
            stack.append((kids[k], tail + ("└── " if last else "├── "), tail + ("    " if last else "│   ")))
    width = max(len(label) for label, _ in rows) + 3
    what = [("root" if f.leader[i] < 0 else f"offset {_fmt_vec(f.offset_m[i])}") for _, i in rows]
    wwidth = max(len(w) for w in what) + 3
    header = f"{f.n_drones} drone{'s' if f.n_drones != 1 else ''}, {f.depth} level{'s' if f.depth != 1 else ''}"
    if f.description:
        header += f": {f.description}"
    lines.append(header)
    lw = len(str(f.depth))  # levels padded to one width, so the columns stay in line
    for (label, i), w in zip(rows, what):
        line = (f"{label:<{width}}level {int(f.level[i]):<{lw}}  {w:<{wwidth}}"
                f"initial {_fmt_vec(f.initial_position_m[i])}")
        if f.gains[i]:
            line += "  gains " + ", ".join(f"{k}={v}" for k, v in f.gains[i].items())
        lines.append(line.rstrip())
    return "\n".join(lines)


def plot_formation(formation: Formation, ax: Any = None, *, nominal: bool = False,
                   max_labels: int = 60) -> Any:
    """Top view (x, y) of the formation: drones coloured by level, leader -> follower links, names.

    The paper's world frame (x, y, z up) is left-handed (docs/paper-notes.md, axes and signs), so
    seen from above y points down the page when x points right: the y axis is drawn inverted, so
    that the picture is not mirrored. Links are one line collection (10 000 drones draw in under 2 s); names are
    written for formations of at most ``max_labels`` drones. Very elongated formations (an extent
    ratio above 10) are drawn with unequal axis scales, and the title says so.

    Parameters
    ----------
    formation : Formation
        The formation.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure is made when None.
    nominal : bool, optional
        Draw the nominal positions (root at the origin) instead of the initial positions.
    max_labels : int, optional
        Largest formation whose drones are named, and whose links are drawn as arrows.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from hiform.formation import paper_formation
    >>> ax = plot_formation(paper_formation())
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 6))
    f = formation
    pos = f.nominal_position_m() if nominal else f.initial_position_m
    small = f.n_drones <= max_labels
    followers = np.flatnonzero(f.leader >= 0)
    if small:
        for i in followers:
            ax.annotate("", xy=pos[i, :2], xytext=pos[f.leader[i], :2],
                        arrowprops={"arrowstyle": "->", "color": "0.4", "shrinkA": 4, "shrinkB": 4})
    elif followers.size:
        segments = np.stack([pos[f.leader[followers], :2], pos[followers, :2]], axis=1)
        ax.add_collection(LineCollection(segments, colors="0.6", linewidths=0.4, zorder=1))
    points = ax.scatter(pos[:, 0], pos[:, 1], c=f.level, cmap="viridis", zorder=3,
                        s=20 if small else max(1.0, 2000.0 / f.n_drones))
    if f.depth > 1:
        ax.figure.colorbar(points, ax=ax, label="level")
    if small:
        for i in range(f.n_drones):
            ax.annotate(f.names[i], pos[i, :2], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (axis inverted: the paper's frame is left-handed)")
    span = np.ptp(pos[:, :2], axis=0)
    elongated = f.n_drones > 1 and max(span) > 10.0 * max(min(span), 1e-9)
    if not elongated:
        ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.invert_yaxis()
    title = f"{'nominal' if nominal else 'initial'} positions of {f.n_drones} drones, leader → follower"
    ax.set_title(title + (" (axes not to scale)" if elongated else ""), fontsize=10)
    return ax

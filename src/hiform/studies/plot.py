"""Maps of a study: ``hiform sweep plot`` (one axis: a line per controller; two axes: a heat map
per controller). Values are means over the runs that share the plotted parameters (the other
axes and the replicates); a line's band spans their minimum to maximum."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hiform.errors import ConfigError
from hiform.studies.sweep import param_columns, read_results, read_spec

__all__ = ["plot_study"]


def plot_study(out_dir: str | Path, x: str, metric: str, y: str | None = None,
               out: str | Path | None = None) -> Path:
    """Draw ``metric`` against parameter ``x`` (and ``y``) and write a PNG.

    Parameters
    ----------
    out_dir : path
        The study folder.
    x, y : str
        Swept parameters (dotted keys, or ``controller``/``reference``/``case``); with ``y`` a heat map.
    metric : str
        A numeric metric column (:data:`hiform.studies.sweep.METRICS`); failed runs are left out.
    out : path, optional
        The PNG (default ``DIR/_plots/<metric>__<x>[__<y>].png``, inside ``DIR`` under ``_`` so
        that Parquet readers skip it).
    """
    from hiform.studies.read import metric_names

    study = read_spec(out_dir)
    df = read_results(out_dir)
    params = param_columns(study)
    for name in (x, y):
        if name is not None and name not in params:
            raise ConfigError(f"unknown parameter {name!r} of this study (swept: {', '.join(params) or 'none'})")
    if metric not in metric_names():
        raise ConfigError(f"unknown metric {metric!r} (valid: {', '.join(metric_names())})")
    ok = df[df["status"] == "success"]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ctrls = sorted(df["controller"].unique())
    if y is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for ctrl in ctrls:
            g = ok[ok["controller"] == ctrl].groupby(x)[metric]
            mean, lo, hi = g.mean(), g.min(), g.max()
            ax.plot(mean.index, mean.values, marker="o", ms=3, label=f"{ctrl}: mean")
            if (hi - lo).abs().max() > 0:
                ax.fill_between(mean.index, lo.values, hi.values, alpha=0.2, label=f"{ctrl}: min .. max")
        ax.set_xlabel(x)
        ax.set_ylabel(f"{metric} (mean per {x})")
        ax.grid(alpha=0.3)
        ax.legend()
    else:
        fig, axes = plt.subplots(1, len(ctrls), figsize=(5.2 * len(ctrls), 4.2), squeeze=False)
        for ax, ctrl in zip(axes[0], ctrls):
            table = ok[ok["controller"] == ctrl].pivot_table(index=y, columns=x, values=metric, aggfunc="mean")
            ax.set_title(ctrl)
            if table.empty:  # e.g. t_PE of runs that never settled
                ax.text(0.5, 0.5, f"no finite {metric}", ha="center", va="center", transform=ax.transAxes)
                continue
            xs, ys = table.columns.to_numpy(dtype=float), table.index.to_numpy(dtype=float)
            im = ax.pcolormesh(_edges(xs), _edges(ys), table.to_numpy(dtype=float), shading="flat")
            fig.colorbar(im, ax=ax, label=f"{metric} (mean per cell)")
            ax.set_xlabel(x)
            ax.set_ylabel(y)
    fig.suptitle(f"{metric} ({len(ok)} of {len(df)} runs succeeded)\n{how(df, x, y, ok, metric)}",
                 fontsize=9)
    fig.tight_layout()
    path = Path(out) if out is not None else (Path(out_dir) / "_plots" /
                                              f"{metric}__{x}{'__' + y if y else ''}.png")
    from hiform.files import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


def how(df, x: str, y: str | None, ok, metric: str) -> str:
    """How a map combines its runs, in words (the figure's subtitle): the mean of the
    successful runs that share the plotted parameters (the other axes and the replicates; NaN
    values, a t_PE of a run that never settled say, left out), and the band's minimum to maximum."""
    cells = ok.groupby([x] if y is None else [x, y])[metric].count()
    if len(cells) and cells.min() == cells.max():
        n = f"{cells.min()}"
    else:
        n = f"{cells.min()} to {cells.max()}" if len(cells) else "0"
    point = f"each {x} value" if y is None else "each cell"
    band = "; band: their minimum to maximum" if y is None else ""
    return f"mean of the {n} finite value(s) at {point} (other axes and replicates pooled){band}"


def _edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres ``v``."""
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])

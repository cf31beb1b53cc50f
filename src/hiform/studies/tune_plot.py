"""Figures of a tuning study: the history (objective per trial, best so far) and, for several
objectives, the Pareto front."""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["plot_history", "plot_pareto", "plot_before_after"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    """Write a figure whole or not at all (:mod:`hiform.files`)."""
    from hiform.files import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")


def plot_history(spec, study, path: Path) -> Path:
    """One panel per objective: each complete trial's value (pruned trials as ticks at the
    bottom) and the best so far."""
    plt = _plt()
    trials = study.get_trials(deepcopy=False)
    n = len(spec.objectives)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.6 * n + 0.4), squeeze=False)
    for k, (obj, ax) in enumerate(zip(spec.objectives, axes[:, 0])):
        xs = [t.number for t in trials if t.state.name == "COMPLETE"]
        ys = [t.values[k] for t in trials if t.state.name == "COMPLETE"]
        ax.plot(xs, ys, "o", ms=3, color="tab:blue", label="trial")
        best, run = [], math.inf if obj.direction == "minimize" else -math.inf
        for y in ys:
            run = min(run, y) if obj.direction == "minimize" else max(run, y)
            best.append(run)
        if xs:
            ax.step(xs, best, where="post", color="tab:red", label="best so far")
        pruned = [t.number for t in trials if t.state.name == "PRUNED"]
        if pruned:
            ax.plot(pruned, [min(ys) if ys else 0.0] * len(pruned), "|", color="grey",
                    label=f"pruned ({len(pruned)})")
        if ys and min(ys) > 0 and max(ys) / min(ys) > 100:
            ax.set_yscale("log")
        ax.set_ylabel(obj.name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("trial")
    fig.suptitle(spec.description or "hiform tune", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_pareto(spec, study, path: Path) -> Path:
    """The first two objectives of every complete trial, the Pareto front highlighted."""
    plt = _plt()
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    front = {t.number for t in study.best_trials}
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    a, b = spec.objectives[0].name, spec.objectives[1].name
    ax.plot([t.values[0] for t in done], [t.values[1] for t in done], "o", ms=3, color="tab:blue",
            alpha=0.5, label="trial")
    f = sorted((t for t in done if t.number in front), key=lambda t: t.values[0])
    ax.plot([t.values[0] for t in f], [t.values[1] for t in f], "o-", color="tab:red",
            label=f"Pareto front ({len(f)})")
    t0 = next((t for t in done if t.user_attrs.get("defaults")), None)
    if t0 is not None:
        ax.plot([t0.values[0]], [t0.values[1]], "s", color="k", label="trial 0 (defaults)")
    for k, setter in enumerate((ax.set_xscale, ax.set_yscale)):
        vals = [t.values[k] for t in done]
        if vals and min(vals) > 0 and max(vals) / min(vals) > 100:
            setter("log")
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_before_after(before, after, path: Path, title: str = "") -> Path:
    """Potential and kinetic energy of the swarm over time and the closest distance between
    two drones, of two flights (trial 0 and the best)."""
    import numpy as np

    from hiform import metrics

    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for res, label, color in ((before, "trial 0 (defaults)", "tab:grey"), (after, "best", "tab:red")):
        pe = metrics.potential_energy(res)
        t_pe = metrics.t_pe(res)
        axes[0].plot(res.t, pe, color=color, label=f"{label}: t_PE {t_pe:.2f} s")
        ke = metrics.kinetic_energy(res)
        axes[1].plot(res.t, ke, color=color, label=f"{label}: KE_max {np.max(ke):.0f} J")
        p = res.pos_w                                   # (T, N, 3)
        step = max(1, len(res.t) // 400)
        d = np.linalg.norm(p[::step, :, None, :] - p[::step, None, :, :], axis=-1)
        n = d.shape[1]
        d[:, np.arange(n), np.arange(n)] = np.inf
        dmin = d.reshape(d.shape[0], -1).min(axis=1)
        axes[2].plot(res.t[::step], dmin, color=color, label=f"{label}: {dmin.min():.2f} m")
    axes[2].axhline(0.5, color="k", ls=":", lw=1)
    for ax, ylabel in zip(axes, ("potential energy [J]", "kinetic energy [J]", "closest pair [m]")):
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path

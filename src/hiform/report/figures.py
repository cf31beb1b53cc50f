"""Matplotlib figures of simulation results (kept out of the compute modules).

The paper's world frame is left-handed (x, y, z up; docs/paper-notes.md, "Axes and signs"):
a right-handed 3-D plot of (x, y, z) would mirror it. 3-D figures here plot (x, -y, z) and
label the axis "-y" so that pictures are not silently mirrored.

Besides :func:`plot_trajectories_3d` (one run), the figure functions below draw our versions of
the paper's Figs. 7-13 for ``hiform reproduce``; each returns a :class:`matplotlib.figure.Figure`
with labelled axes and units, and takes runs keyed by controller name (``"lqr-i"``,
``"smc-pd"``), drawing whichever are present:

* :func:`fig_tracking_3d` (Fig. 7), :func:`fig_mean_error` (Fig. 8),
* :func:`fig_step_controls`, :func:`fig_step_positions`, :func:`fig_sliding_surfaces` (Fig. 9),
* :func:`fig_energies` (Fig. 10), :func:`fig_robustness` (Figs. 11-13).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hiform.control import CONTROLLER_LABELS, CONTROLLERS

__all__ = ["use_agg", "plot_trajectories_3d", "save", "LEGEND_LABELS", "fig_tracking_3d",
           "fig_mean_error", "fig_step_controls", "fig_step_positions", "fig_sliding_surfaces",
           "fig_energies", "fig_robustness"]

_SPELLED_OUT = {"lqr-i": "LQR with integral action"}

LEGEND_LABELS = {c: CONTROLLER_LABELS[c] + (f" ({_SPELLED_OUT[c]})" if c in _SPELLED_OUT else "")
                 for c in CONTROLLERS}
"""Panel titles and legend entries by controller name: the label of
:data:`hiform.control.CONTROLLER_LABELS`, spelled out where the acronym needs it."""


def use_agg() -> None:
    """Select the non-interactive Agg backend (for files), unless a backend is already in use."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg",):
        try:
            matplotlib.use("Agg")
        except Exception:  # pragma: no cover - backend already fixed by the user
            pass


def plot_trajectories_3d(result, ax=None, *, title: str | None = None, max_labels: int = 12):
    """3-D paths of every drone with start (o) and end (x) markers and the root's setpoint, a
    legend for all of them, and a note on the paper's left-handed frame (y drawn as -y).

    Parameters
    ----------
    result : SimResult
    ax : mpl_toolkits.mplot3d.Axes3D, optional
    title : str, optional
    max_labels : int
        Drones named in the legend at most (large formations are drawn in one colour).

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
    pos = result.pos_w
    n = pos.shape[1]
    many = n > max_labels
    for i in range(n):
        kw = {"lw": 0.8}
        if many:
            kw.update(color="tab:blue", alpha=0.4, lw=0.5)
            if i == 0:
                kw["label"] = f"drones ({n})"
        else:
            kw["label"] = result.names[i]
        ax.plot(pos[:, i, 0], -pos[:, i, 1], pos[:, i, 2], **kw)
    ax.scatter(pos[0, :, 0], -pos[0, :, 1], pos[0, :, 2], marker="o", s=10, color="k",
               label="start")
    ax.scatter(pos[-1, :, 0], -pos[-1, :, 1], pos[-1, :, 2], marker="x", s=14, color="k",
               label="end")
    roots = np.flatnonzero(np.asarray(result.leader) < 0)
    for r in roots[:1]:
        sp = result.setpoint[:, r]
        ax.plot(sp[:, 0], -sp[:, 1], sp[:, 2], "k--", lw=0.8, label="reference")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("-y [m]")
    ax.set_zlabel("z [m]")
    if not getattr(ax.figure, "_hiform_frame_note", False):  # once per figure, however many panels
        ax.figure.text(0.01, 0.01, "The paper's world frame is left-handed (Eq. 5): -y is drawn, "
                       "so that the view is not mirrored.", fontsize=7, color="0.3")
        ax.figure._hiform_frame_note = True
    if title is None:
        s = result.settings
        title = f"{s.get('controller', '')}, {s.get('reference', '')}, {s.get('case', '')}"
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    return ax


def save(fig, path: str | Path, *, dpi: int = 120) -> Path:
    """Save ``fig`` to ``path`` (parents created) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


# ============================================================================ paper figures
def _ordered(results: dict) -> list[tuple[str, object]]:
    """(controller, result) pairs, LQR-I first, skipping missing runs."""
    keys = [k for k in CONTROLLERS if results.get(k) is not None]
    keys += [k for k in results if k not in CONTROLLERS and results[k] is not None]
    return [(k, results[k]) for k in keys]


def _label(ctrl: str) -> str:
    return LEGEND_LABELS.get(ctrl, ctrl)


def _colors(n: int):
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


def _need(results: dict) -> list[tuple[str, object]]:
    runs = _ordered(results)
    if not runs:
        raise ValueError("no run to plot")
    return runs


def fig_tracking_3d(results: dict, reference: str):
    """Fig. 7: 3-D paths of every drone for one reference, one panel per controller.

    Parameters
    ----------
    results : dict of str to SimResult
        Runs by controller name.
    reference : str
        Reference name for the title.
    """
    import matplotlib.pyplot as plt

    runs = _need(results)
    fig = plt.figure(figsize=(6.5 * len(runs), 6))
    for k, (ctrl, res) in enumerate(runs):
        ax = fig.add_subplot(1, len(runs), k + 1, projection="3d")
        plot_trajectories_3d(res, ax, title=f"{_label(ctrl)}: {reference}")
    fig.suptitle(f"Fig. 7 ({reference}): tracking of the formation, 3-D paths "
                 "(o start, x end, dashed: leader reference)")
    return fig


def fig_mean_error(errors: dict):
    """Fig. 8: mean distance of each drone from its setpoint, both controllers, per reference.

    Parameters
    ----------
    errors : dict
        ``reference -> controller -> {drone name: mean error [m]}``
        (:func:`hiform.metrics.mean_tracking_error`).
    """
    import matplotlib.pyplot as plt

    refs = [r for r in errors if any(errors[r].get(c) for c in errors[r])]
    if not refs:
        raise ValueError("no run to plot")
    fig, axes = plt.subplots(1, len(refs), figsize=(5.5 * len(refs), 4.2), squeeze=False)
    for ax, ref in zip(axes[0], refs):
        runs = _ordered(errors[ref])
        names = list(runs[0][1])
        width = 0.8 / len(runs)
        for k, (ctrl, err) in enumerate(runs):
            xs = [i + (k - (len(runs) - 1) / 2) * width for i in range(len(names))]
            ax.bar(xs, [err[n] for n in names], width=width, label=_label(ctrl))
        ax.set_xticks(range(len(names)), names)
        ax.set_xlabel("drone")
        ax.set_ylabel("mean distance from setpoint [m]")
        ax.set_title(ref)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Fig. 8: mean Euclidean distance of each drone from its setpoint")
    fig.tight_layout()
    return fig


def _per_drone_lines(ax, t, y, names, colors, *, lw=0.9):
    for i, name in enumerate(names):
        ax.plot(t, y[:, i], color=colors[i], lw=lw, label=name)


def fig_step_controls(results: dict, *, t_max_s: float | None = 10.0):
    """Fig. 9(a)-(e): control actions T, Mx, My, Mz of every drone on the step, per controller.

    Parameters
    ----------
    results : dict of str to SimResult
        Step runs by controller name.
    t_max_s : float or None
        Right end of the time axis [s] (the transient; None: the whole run).
    """
    import matplotlib.pyplot as plt

    runs = _need(results)
    labels = ("thrust T [N]", "roll torque Mx [N m]", "pitch torque My [N m]",
              "yaw torque Mz [N m]")
    fig, axes = plt.subplots(4, len(runs), figsize=(6.5 * len(runs), 10), squeeze=False,
                             sharex=True)
    for col, (ctrl, res) in enumerate(runs):
        colors = _colors(res.n_drones)
        for row in range(4):
            ax = axes[row, col]
            _per_drone_lines(ax, res.t, res.u[:, :, row], res.names, colors)
            ax.set_ylabel(labels[row])
            ax.grid(alpha=0.3)
            if t_max_s is not None:
                ax.set_xlim(0.0, min(t_max_s, float(res.t[-1])))
        axes[0, col].set_title(_label(ctrl))
        axes[-1, col].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, ncol=5, loc="upper right")
    fig.suptitle("Fig. 9(a)-(e): control actions of every drone, step reference")
    fig.tight_layout()
    return fig


def fig_step_positions(results: dict):
    """Fig. 9(f)-(h): x, y, z of every drone with its setpoint (dashed), step reference."""
    import matplotlib.pyplot as plt

    runs = _need(results)
    fig, axes = plt.subplots(3, len(runs), figsize=(6.5 * len(runs), 8), squeeze=False,
                             sharex=True)
    for col, (ctrl, res) in enumerate(runs):
        colors = _colors(res.n_drones)
        for row, comp in enumerate("xyz"):
            ax = axes[row, col]
            _per_drone_lines(ax, res.t, res.pos_w[:, :, row], res.names, colors)
            for i in range(res.n_drones):
                ax.plot(res.t, res.setpoint[:, i, row], color=colors[i], lw=0.6, ls="--")
            ax.set_ylabel(f"{comp} [m]")
            ax.grid(alpha=0.3)
        axes[0, col].set_title(f"{_label(ctrl)} (dashed: setpoints)")
        axes[-1, col].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, ncol=5, loc="lower right")
    fig.suptitle("Fig. 9(f)-(h): positions of every drone, step reference")
    fig.tight_layout()
    return fig


def fig_sliding_surfaces(result, *, t_max_s: float | None = 10.0):
    """Fig. 9(i)-(l): SMC-PD's sliding variables s_T, s_Mx, s_My, s_Mz of every drone.

    Parameters
    ----------
    result : SimResult
        An SMC-PD run (``result.aux`` holds the sliding variables).
    t_max_s : float or None
        Right end of the time axis [s].
    """
    import matplotlib.pyplot as plt

    keys = [("s_T", "s_T [m/s]"), ("s_Mx", "s_Mx [rad/s]"), ("s_My", "s_My [rad/s]"),
            ("s_Mz", "s_Mz [rad/s]")]
    missing = [k for k, _ in keys if k not in result.aux]
    if missing:
        raise ValueError(f"the run has no sliding variables {missing} (not an SMC-PD run?)")
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    colors = _colors(result.n_drones)
    for ax, (key, label) in zip(axes.flat, keys):
        _per_drone_lines(ax, result.t, result.aux[key], result.names, colors)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if t_max_s is not None:
            ax.set_xlim(0.0, min(t_max_s, float(result.t[-1])))
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, ncol=5)
    fig.suptitle("Fig. 9(i)-(l): SMC-PD sliding variables of every drone, step reference")
    fig.tight_layout()
    return fig


def fig_energies(results: dict, *, t_max_s: float | None = 30.0):
    """Fig. 10: total kinetic and potential energy of the swarm, per reference and controller.

    Parameters
    ----------
    results : dict
        ``reference -> controller -> SimResult``.
    t_max_s : float or None
        Right end of the time axis [s] (the climb; None: the whole run).

    Notes
    -----
    KE_max (Table 4) is marked with a dot and t_PE, the settling time of the potential energy
    (2 % band, :func:`hiform.metrics.t_pe`), with a vertical dotted line.
    """
    import matplotlib.pyplot as plt

    from hiform import metrics

    refs = [r for r in results if _ordered(results[r])]
    if not refs:
        raise ValueError("no run to plot")
    fig, axes = plt.subplots(2, len(refs), figsize=(5.5 * len(refs), 7), squeeze=False,
                             sharex="col")
    styles = {"lqr-i": "tab:blue", "smc-pd": "tab:red"}
    others = ("tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")
    extra = [k for r in refs for k, _ in _ordered(results[r]) if k not in styles]
    for k in dict.fromkeys(extra):
        styles[k] = others[(len(styles) - 2) % len(others)]
    for col, ref in enumerate(refs):
        for ctrl, res in _ordered(results[ref]):
            c = styles[ctrl]
            ke = metrics.kinetic_energy(res)
            pe = metrics.potential_energy(res)
            k = int(ke.argmax())
            axes[0, col].plot(res.t, ke, color=c, label=_label(ctrl))
            axes[0, col].plot(res.t[k], ke[k], "o", color=c, ms=4)
            axes[1, col].plot(res.t, pe, color=c, label=_label(ctrl))
            tp = metrics.t_pe(res)
            if tp == tp:
                axes[1, col].axvline(tp, color=c, ls=":", lw=1)
        axes[0, col].set_title(ref)
        axes[0, col].set_ylabel("total kinetic energy KE [J]")
        axes[1, col].set_ylabel("total potential energy PE [J]")
        axes[1, col].set_xlabel("time [s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            if t_max_s is not None:
                ax.set_xlim(0.0, t_max_s)
    fig.suptitle("Fig. 10: kinetic vs potential energy of the swarm "
                 "(dot: KE_max; dotted: t_PE, 2 % settling of PE)")
    fig.tight_layout()
    return fig


def fig_robustness(results: dict, case: str, *, nominal: dict | None = None,
                   onsets_s: dict | None = None):
    """Figs. 11-13: a robustness case on the step reference, per controller.

    Rows: x, y and z of every drone (wide grey: the nominal case), the altitude error
    z - z_s, which shows undershoot and steady error, and with ``onsets_s`` that error in mm
    from 2 s before the first thrust step (the response to the steps).

    Parameters
    ----------
    results : dict of str to SimResult
        The case's runs by controller name.
    case : str
        Case name (title).
    nominal : dict of str to SimResult, optional
        Nominal step runs by controller, drawn in grey for comparison.
    onsets_s : dict of int to float, optional
        Disturbance onset per level [s], marked with vertical lines (Fig. 13).
    """
    import matplotlib.pyplot as plt

    runs = _need(results)
    nominal = nominal or {}
    n_rows = 5 if onsets_s else 4
    fig, axes = plt.subplots(n_rows, len(runs), figsize=(6.5 * len(runs), 2.75 * n_rows),
                             squeeze=False)
    for col, (ctrl, res) in enumerate(runs):
        colors = _colors(res.n_drones)
        nom = nominal.get(ctrl)
        for row, comp in enumerate("xyz"):
            ax = axes[row, col]
            if nom is not None:
                for i in range(nom.n_drones):
                    ax.plot(nom.t, nom.pos_w[:, i, row], color="0.6", lw=2.0, alpha=0.5,
                            label="nominal case" if i == 0 else None)
            _per_drone_lines(ax, res.t, res.pos_w[:, :, row], res.names, colors)
            ax.set_ylabel(f"{comp} [m]")
        ax = axes[3, col]
        err = res.pos_w[:, :, 2] - res.setpoint[:, :, 2]
        _per_drone_lines(ax, res.t, err, res.names, colors)
        ax.set_ylim(-0.5, 0.5)
        ax.set_ylabel("altitude error z - z_s [m]")
        if onsets_s:
            ax = axes[4, col]
            t0 = min(onsets_s.values()) - 2.0
            k = res.t >= t0
            _per_drone_lines(ax, res.t[k], 1e3 * err[k], res.names, colors)
            ax.set_xlim(t0, float(res.t[-1]))
            ax.set_ylabel("z - z_s after the steps [mm]")
            for lv, t_on in onsets_s.items():
                ax.text(t_on, 1.0, f" level {lv}", transform=ax.get_xaxis_transform(),
                        fontsize=7, va="top")
        for a in axes[:, col]:
            a.grid(alpha=0.3)
            a.set_xlabel("time [s]")
            if onsets_s:
                for t_on in onsets_s.values():
                    a.axvline(t_on, color="k", ls=":", lw=0.7)
        axes[3, col].axhline(0.0, color="k", lw=0.5)
        axes[0, col].set_title(_label(ctrl))
    axes[0, 0].legend(fontsize=7, ncol=4, loc="lower right")
    fig.suptitle(f"Robustness case '{case}', step reference: positions and altitude error")
    fig.tight_layout()
    return fig

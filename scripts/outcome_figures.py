"""The figures and table of docs/outcome.md: what the ground changes on the paper's step, and the
potential energy of a run in which a drone fails (the sum over every drone against the formation's
after the failure).

    python scripts/outcome_figures.py            # prints the table, writes docs/figures/*.png
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hiform import metrics, simulate
from hiform.outcome import judge

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"


def ground_table() -> list[dict]:
    rows = []
    for controller in ("lqr-i", "smc-pd"):
        for ground in (False, True):
            r = simulate(None, controller, "step", control_rate_hz=100, ground=ground)
            v = judge(r)
            rows.append({"controller": controller, "ground": ground, "KE_max_J": metrics.ke_max(r),
                         "t_PE_s": v.t_pe_s, "outcome": r.outcome.value, "min_z_m": float(r.pos_w[..., 2].min()),
                         "takeoff_s": float(r.t[np.argmax(np.any(r.pos_w[..., 2] > 0, axis=1))]) if ground else None})
    return rows


def post_event_figure(path: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = simulate(None, "lqr-i", "step", control_rate_hz=100, faults=["f2@10:motor-off"])
    v = judge(r)
    every = (np.asarray(r.mass_kg) * r.g * r.pos_w[..., 2])
    live_then = r.live_mask()
    summed_live = np.where(live_then, every, 0.0).sum(axis=1)  # each drone counted while alive
    formation = metrics.potential_energy(r)  # the formation left after the failure, throughout
    old = metrics.stepinfo(r.t, summed_live).settling_time
    fig, ax = plt.subplots(figsize=(7.5, 3.6), constrained_layout=True)
    ax.plot(r.t, summed_live, color="0.6", label="sum over the drones alive at each instant")
    ax.plot(r.t, formation, color="C0", label="the formation left after the failure (hiform)")
    ax.axvline(10.0, color="C3", ls=":", label="f2 motor-off at 10 s")
    ax.axvline(old, color="0.4", ls="--", label=f"stepinfo on the grey sum: {old:.3f} s")
    ax.axvline(v.t_pe_s, color="C0", ls="--", label=f"hiform's t_PE: {v.t_pe_s:.2f} s ({v.t_pe_from})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("potential energy [J]")
    ax.set_title("LQR-I, paper step at 100 Hz, f2's motors off at 10 s")
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=110)
    return {"old_t_PE_s": old, "t_PE_s": v.t_pe_s, "t_PE_from": v.t_pe_from}


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    for row in ground_table():
        print(row)
    print(post_event_figure(OUT / "post_event_pe.png"))

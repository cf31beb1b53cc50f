"""What the world's conditions change on the paper's step, for both controllers (docs/conditions.md):
the closest pair, the deepest level's mean tracking error, t_PE and the outcome, against turbulence
intensity (none, light, moderate, severe; still mean wind) and the rotors' thrust-to-weight ratio
(instant rotors), sampled at 100 Hz, seed 1.

    python scripts/conditions_study.py        # prints the table, writes docs/figures/conditions_study.png
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hiform import simulate
from hiform.conditions import Air, Conditions, Rotors
from hiform.metrics import level_error_stats, min_separation
from hiform.outcome import judge

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures" / "conditions_study.png"
TURBULENCE = (None, "light", "moderate", "severe")
THRUST_TO_WEIGHT = (1.2, 1.5, 2.0, 3.0)


def row(controller: str, conditions, seed: int = 1) -> dict:
    r = simulate(None, controller, "step", control_rate_hz=100, conditions=conditions, seed=seed)
    v = judge(r)
    levels = level_error_stats(r)
    sep = min_separation(r)
    return {"outcome": r.outcome.value, "t_PE_s": v.t_pe_s, "min_separation_m": sep.distance_m, "pair": sep.pair,
            "deepest_error_m": levels[max(levels)]["mean_m"]}


def study() -> dict:
    out = {}
    for c in ("lqr-i", "smc-pd"):
        out[c] = {"turbulence": [row(c, None if t is None else Conditions(air=Air(turbulence=t))) for t in TURBULENCE],
                  "thrust_to_weight": [row(c, Conditions(rotors=Rotors(thrust_to_weight=tw)))
                                       for tw in THRUST_TO_WEIGHT]}
    return out


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = study()
    fmt = lambda v, f: "n/a" if v is None else format(v, f)  # noqa: E731
    print("| controller | condition | closest pair [m] | level-4 mean error [m] | t_PE [s] | outcome |")
    print("|---|---|---|---|---|---|")
    for c, parts in res.items():
        for t, r in zip(TURBULENCE, parts["turbulence"]):
            print(f"| {c} | turbulence {t or 'none'} | {r['min_separation_m']:.3f} ({r['pair']}) | "
                  f"{r['deepest_error_m']:.3f} | {fmt(r['t_PE_s'], '.2f')} | {r['outcome']} |")
        for tw, r in zip(THRUST_TO_WEIGHT, parts["thrust_to_weight"]):
            print(f"| {c} | T/W {tw:g} | {r['min_separation_m']:.3f} ({r['pair']}) | "
                  f"{r['deepest_error_m']:.3f} | {fmt(r['t_PE_s'], '.2f')} | {r['outcome']} |")
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), constrained_layout=True)
    xs = np.arange(len(TURBULENCE))

    def ok(r, key):  # a diverged run's figures are not drawn
        return np.nan if r["outcome"] == "diverged" or r[key] is None else r[key]

    for c, parts in res.items():
        axes[0, 0].plot(xs, [ok(r, "min_separation_m") for r in parts["turbulence"]], "o-", label=c)
        axes[1, 0].plot(xs, [ok(r, "deepest_error_m") for r in parts["turbulence"]], "o-", label=c)
        axes[0, 1].plot(THRUST_TO_WEIGHT, [ok(r, "min_separation_m") for r in parts["thrust_to_weight"]], "o-",
                        label=c)
        axes[1, 1].plot(THRUST_TO_WEIGHT, [ok(r, "t_PE_s") for r in parts["thrust_to_weight"]], "o-", label=c)
    for ax in axes[:, 0]:
        ax.set_xticks(xs, [t or "none" for t in TURBULENCE])
        ax.set_xlabel("Dryden turbulence (one seeded run each)")
    for ax in axes[:, 1]:
        ax.set_xlabel("thrust-to-weight ratio (instant rotors; missing: diverged)")
    axes[0, 0].axhline(0.5, color="C3", ls=":", label="0.5 m safety distance")
    axes[0, 1].axhline(0.5, color="C3", ls=":")
    axes[0, 0].set_ylabel("closest pair over the run [m]")
    axes[0, 1].set_ylabel("closest pair over the run [m]")
    axes[1, 0].set_ylabel("level 4's mean tracking error [m]")
    axes[1, 1].set_ylabel("t_PE [s] (missing: diverged)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("The paper's step at 100 Hz under turbulence and with weaker rotors (seed 1)")
    fig.savefig(OUT, dpi=110)
    print(f"figure written to {OUT}")


if __name__ == "__main__":
    main()

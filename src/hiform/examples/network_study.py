"""What the network does to the paper's formation: worst separation and the deepest level's
errors against link latency (0-200 ms) and loss (0-50 %), for both controllers.

Two errors of the deepest level (level 4, f8 and f9), as means over the run and its drones: its
tracking error, the distance from its own setpoint (which a late or lost message makes stale),
and its spacing error, the distance from where the formation puts it, its leader's actual position
plus its offset (:func:`hiform.metrics.spacing_error`): what a stale setpoint costs the shape.

Both controllers run sampled at 1 kHz with their discrete designs (LQR-I: dlqr; SMC-PD: its
discrete reaching-law variant, 2.3 cm from its continuous run at that rate), every leader
publishes at 100 Hz, and a
follower holds its newest leader sample. The latency sweep has no loss; the loss sweep has no
latency; each point is one seeded run of the paper's step (25 s), flown as one batch per controller
and sweep (``simulate_batch`` with a network per sample).

Run it:  hiform examples --copy examples && python examples/network_study.py [--out FIG.png]
"""

from __future__ import annotations

import argparse

import numpy as np

from hiform.batch import simulate_batch
from hiform.metrics import level_error_stats, min_separation, spacing_error
from hiform.network import LinkSettings, Network

LATENCIES_MS = (0, 20, 50, 100, 150, 200)
LOSSES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
CONTROL_RATE_HZ = 1000
LINK_RATE_HZ = 100


def sweep(controller: str, networks: list[Network], seed: int = 1) -> list[dict]:
    """The paper's step with each network; per run: worst separation and deepest level's mean error."""
    batch = simulate_batch(None, controller, "step", 25.0, n_samples=len(networks),
                           control_rate_hz=CONTROL_RATE_HZ, network=networks,
                           seed=[seed + k for k in range(len(networks))])
    rows = []
    for b in range(batch.n_samples):
        res = batch.result(b)
        levels = level_error_stats(res)
        deepest = max(levels)
        sep = min_separation(res)
        spacing = spacing_error(res)[:, np.asarray(res.level) == deepest]
        rows.append({"status": res.status.value, "min_separation_m": sep.distance_m,
                     "pair": sep.pair, "deepest_level": deepest,
                     "deepest_mean_error_m": levels[deepest]["mean_m"],
                     "deepest_spacing_error_m": float(np.nanmean(spacing)),
                     "lost": res.network["lost"], "sent": res.network["sent"]})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="network_study.png", help="figure file (default network_study.png)")
    args = ap.parse_args(argv)
    lat_nets = [Network(link=LinkSettings(rate_hz=LINK_RATE_HZ, latency_s=ms / 1e3)) for ms in LATENCIES_MS]
    loss_nets = [Network(link=LinkSettings(rate_hz=LINK_RATE_HZ, loss=p)) for p in LOSSES]
    results = {}
    for ctrl in ("lqr-i", "smc-pd"):
        results[ctrl] = {"latency": sweep(ctrl, lat_nets), "loss": sweep(ctrl, loss_nets)}
    print(f"paper step, control {CONTROL_RATE_HZ} Hz, link {LINK_RATE_HZ} Hz, hold")
    print(f"{'controller':10s} {'setting':>14s} {'worst sep [m]':>14s} {'pair':>7s} {'level-4 tracking [m]':>21s} "
          f"{'level-4 spacing [m]':>20s}")
    for ctrl, res in results.items():
        for ms, row in zip(LATENCIES_MS, res["latency"]):
            print(f"{ctrl:10s} {f'latency {ms} ms':>14s} {row['min_separation_m']:14.4f} {row['pair']:>7s} "
                  f"{row['deepest_mean_error_m']:21.4f} {row['deepest_spacing_error_m']:20.4f}  {row['status']}")
        for p, row in zip(LOSSES, res["loss"]):
            print(f"{ctrl:10s} {f'loss {p:.0%}':>14s} {row['min_separation_m']:14.4f} {row['pair']:>7s} "
                  f"{row['deepest_mean_error_m']:21.4f} {row['deepest_spacing_error_m']:20.4f}  {row['status']} "
                  f"({row['lost']}/{row['sent']} lost)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(10, 9), sharex="col")
    for ctrl, marker in (("lqr-i", "o"), ("smc-pd", "s")):
        label = {"lqr-i": "LQR-I", "smc-pd": "SMC-PD"}[ctrl]
        for col, (key, xs, xlabel) in enumerate((("latency", LATENCIES_MS, "link latency [ms]"),
                                                 ("loss", np.array(LOSSES) * 100, "message loss [%]"))):
            rows = results[ctrl][key]
            axes[0, col].plot(xs, [r["min_separation_m"] for r in rows], marker=marker, label=label)
            axes[1, col].plot(xs, [r["deepest_spacing_error_m"] for r in rows], marker=marker, label=label)
            axes[2, col].plot(xs, [r["deepest_mean_error_m"] for r in rows], marker=marker, label=label)
            axes[2, col].set_xlabel(xlabel)
    for ax in axes[0]:
        ax.axhline(0.5, color="red", lw=0.8, ls="--", label="safety distance 0.5 m")
    axes[0, 0].set_ylabel("worst separation [m]")
    axes[1, 0].set_ylabel("level-4 mean spacing error [m]")
    axes[2, 0].set_ylabel("level-4 mean tracking error [m]")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle(f"Paper formation, step: control {CONTROL_RATE_HZ} Hz, link {LINK_RATE_HZ} Hz, hold")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"figure written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

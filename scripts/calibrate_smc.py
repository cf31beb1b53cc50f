"""Calibrate SMC-PD's unpublished parameters against Tables 4-7 (hiform.paper.smc_calibration).

For every reading of ``smc_calibration.READING_LABELS`` and every fold of
``smc_calibration.FOLDS`` (the full fit on the three references, and three fits on two of them),
writes a ``hiform tune`` spec (``OUT/<reading>__<fold>.toml``) and runs it in its own folder
(``OUT/<reading>__<fold>/``, the same as ``hiform tune SPEC --out DIR --workers 0``), the studies
on ``--jobs`` processes. Then flies every reading before calibration and with each fit on the
three references, and writes

* ``--data`` (default ``src/hiform/data/smc_calibration.json``): the best parameters per reading
  and fold, with the command, seed, sampler and trial counts (parameters only; ``hiform
  reproduce`` re-flies them);
* ``--results`` (default ``docs/tune/smc_calibration_folds.json``): the residuals per table,
  in and out of sample, the best losses, the wall times, and the step-against-curves evidence of
  every trial of the full fits.

Usage::

    python scripts/calibrate_smc.py --out /tmp/smc-cal --jobs 2
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _summary(out_dir: Path) -> dict:
    """A finished study's best trial and every finished trial's loss and metrics (its journal)."""
    import optuna

    from hiform.studies.tune import STUDY_NAME, storage_of

    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_of(Path(out_dir)))
    best = study.best_trial
    trials_out = [{"number": t.number, "state": t.state.name, "value": t.value if t.values else None,
                   "metrics": t.user_attrs.get("metrics", {})}
                  for t in study.get_trials(deepcopy=False) if t.state.name in ("COMPLETE", "PRUNED")]
    return {"best_number": best.number, "best_loss": best.value, "params": dict(best.params),
            "n_trials": len(trials_out), "trials": trials_out}


def _study(job: tuple) -> dict:
    """Run one tuning study (``hiform tune SPEC --out DIR --workers 0``); its :func:`_summary`."""
    from hiform.studies.tune import tune

    spec_path, out_dir, trials = job
    t0 = time.perf_counter()
    tune(spec_path, out_dir, trials=trials, workers=0, outputs=False)
    return {"spec": str(spec_path), **_summary(Path(out_dir)), "wall_s": time.perf_counter() - t0}


def _refly(label: str) -> dict:
    from hiform.paper import smc_calibration as sc

    t0 = time.perf_counter()
    out = sc.refly_reading(label, json.loads(Path(os.environ["HIFORM_CAL_DATA"]).read_text()))
    out["wall_s"] = time.perf_counter() - t0
    return out


def _curve_evidence(trials: list[dict]) -> dict:
    """Across the trials of a full fit: the curves' mean KE_max minus the step's (the paper:
    +1.40 J), and the relative deviations of the step's and the curves' KE_max of each trial."""
    from hiform.paper import published

    pk = {r: published.table4(r)["KE_max_smc_pd_J"] for r in published.PAPER_REFERENCES}
    gaps, step_rel, curve_rel = [], [], []
    for t in trials:
        m = t["metrics"]
        if t["state"] != "COMPLETE" or any(m.get(r, {}).get("KE_max_J") is None for r in pk):
            continue
        ke = {r: m[r]["KE_max_J"] for r in pk}
        gaps.append((ke["eight"] + ke["spiral"]) / 2 - ke["step"])
        step_rel.append(ke["step"] / pk["step"] - 1)
        curve_rel.append(((ke["eight"] / pk["eight"] - 1) + (ke["spiral"] / pk["spiral"] - 1)) / 2)
    both = [(s, c) for s, c in zip(step_rel, curve_rel)]
    best = min(both, key=lambda sc: max(abs(sc[0]), abs(sc[1]))) if both else (None, None)
    return {"paper_gap_J": (pk["eight"] + pk["spiral"]) / 2 - pk["step"], "n_trials": len(gaps),
            "gap_min_J": min(gaps, default=None), "gap_max_J": max(gaps, default=None),
            "best_minimax_step_rel": best[0], "best_minimax_curves_rel": best[1],
            "curves_within_5pct_step_rel_min": min((abs(s) for s, c in both if abs(c) <= 0.05), default=None)}


def main(argv: list[str] | None = None) -> int:
    import tomli_w

    from hiform.paper import smc_calibration as sc

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="folder of the tuning studies (new)")
    ap.add_argument("--jobs", type=int, default=2, help="studies run at once (processes)")
    ap.add_argument("--trials-full", type=int, default=240, help="trials of each full fit")
    ap.add_argument("--trials-fold", type=int, default=160, help="trials of each two-reference fit")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--readings", default=",".join(sc.READING_LABELS))
    ap.add_argument("--data", type=Path, default=ROOT / "src/hiform/data/smc_calibration.json")
    ap.add_argument("--results", type=Path, default=ROOT / "docs/tune/smc_calibration_folds.json")
    ap.add_argument("--refly-only", action="store_true",
                    help="fit nothing: re-fly --data and rewrite --results from the studies in --out")
    a = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    labels = [s for s in a.readings.split(",") if s]
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    if a.refly_only:
        data = json.loads(a.data.read_text(encoding="utf-8"))
        keys = [(label, f) for label in labels for f in sc.FOLDS]
        results = {i: _summary(a.out / f"{label}__{f.name}") for i, (label, f) in enumerate(keys)}
        prior = json.loads(a.results.read_text(encoding="utf-8")) if a.results.exists() else {}
        for i, (label, f) in enumerate(keys):
            results[i]["wall_s"] = prior.get("studies", {}).get(f"{label}__{f.name}", {}).get("wall_s")
        _write_results(a, labels, keys, results, data, data["command"], data["wall_s"])
        return 0
    a.out.mkdir(parents=True, exist_ok=False)
    jobs, keys = [], []
    for label in labels:
        for f in sc.FOLDS:
            n = a.trials_full if f.held_out is None else a.trials_fold
            path = a.out / f"{label}__{f.name}.toml"
            path.write_text(tomli_w.dumps(sc.spec_dict(label, f, trials=n, seed=a.seed)), encoding="utf-8")
            jobs.append((str(path), str(a.out / f"{label}__{f.name}"), n))
            keys.append((label, f))
    # longest first: trials times the simulated seconds of the references fitted on
    sim_s = {"step": 25.0, "eight": 150.0, "spiral": 250.0}
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i][2] * sum(sim_s[r] for r in keys[i][1].train))
    t0 = time.perf_counter()
    results: dict[int, dict] = {}
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        futures = {i: ex.submit(_study, jobs[i]) for i in order}
        for i in order:
            results[i] = futures[i].result()
            label, f = keys[i]
            print(f"{label} {f.name}: loss {results[i]['best_loss']:.4g} (trial {results[i]['best_number']}"
                  f" of {results[i]['n_trials']}), {results[i]['wall_s']:.0f} s", file=sys.stderr, flush=True)
    fit_wall = time.perf_counter() - t0
    command = ("python scripts/calibrate_smc.py --out OUT --jobs {j} --trials-full {tf} --trials-fold {tk} "
               "--seed {s}").format(j=a.jobs, tf=a.trials_full, tk=a.trials_fold, s=a.seed)
    data = {"description": "SMC-PD's unpublished parameters fitted to Tables 4-7 "
                           "(hiform.paper.smc_calibration); parameters only, hiform reproduce re-flies them",
            "command": command, "seed": a.seed, "sampler": "tpe", "batch": 8, "startup_trials": 16,
            "trials": {"all": a.trials_full, "fold": a.trials_fold}, "git_commit": commit,
            "wall_s": round(fit_wall, 1), "loss": {"sigma_rel": sc.SIGMA_REL, "sigma_d_m": sc.SIGMA_D_M},
            "readings": {}}
    for i, (label, f) in enumerate(keys):
        r = results[i]
        data["readings"].setdefault(label, {"fits": {}})["fits"][f.name] = {
            "train": list(f.train), "held_out": f.held_out, "params": r["params"]}
    a.data.parent.mkdir(parents=True, exist_ok=True)
    a.data.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    _write_results(a, labels, keys, results, data, command, fit_wall)
    return 0


def _write_results(a, labels, keys, results, data, command, fit_wall) -> None:
    """Fly every reading before and with each fit of ``data``; write ``--results``."""
    from hiform.paper import smc_calibration as sc

    os.environ["HIFORM_CAL_DATA"] = str(a.data)
    t1 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        flown = dict(zip(labels, ex.map(_refly, labels)))
    refly_wall = time.perf_counter() - t1
    section = sc.calibration_section(True, flown, data)
    out = {"command": command, "seed": data["seed"], "fit_wall_s": fit_wall, "refly_wall_s": refly_wall,
           "section": section, "studies": {}}
    for i, (label, f) in enumerate(keys):
        r = results[i]
        out["studies"][f"{label}__{f.name}"] = {
            "best_loss": r["best_loss"], "best_trial": r["best_number"], "n_trials": r["n_trials"],
            "wall_s": r["wall_s"], "n_pruned": sum(t["state"] == "PRUNED" for t in r["trials"]),
            "trial0_loss": next((t["value"] for t in r["trials"] if t["number"] == 0), None),
            **({"curve_evidence": _curve_evidence(r["trials"])} if f.held_out is None else {})}
    a.results.parent.mkdir(parents=True, exist_ok=True)
    a.results.write_text(json.dumps(out, indent=1, default=float) + "\n", encoding="utf-8")
    print(f"fits {fit_wall:.0f} s, re-flight {refly_wall:.0f} s; wrote {a.results}",
          file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())

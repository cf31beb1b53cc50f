"""Reading a study folder: ``hiform sweep show`` (what ran, what failed, how often) and
``hiform sweep rerun`` (the full trajectory of one run)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hiform.errors import ConfigError, HiformWarning
from hiform.studies.sweep import METRICS, param_columns, read_results, read_spec

__all__ = ["wilson_interval", "failed", "show", "rerun", "worst_cases", "errors_line"]


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (95 % by default).

    Examples
    --------
    >>> [round(v, 4) for v in wilson_interval(0, 20)]
    [0.0, 0.1611]
    """
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def failed(df):
    """A run failed when its outcome (:mod:`hiform.outcome`) is anything but ``settled``:
    ``unsettled``, ``crashed``, ``diverged``, ``interrupted`` or ``error``."""
    return df["outcome"] != "settled"


def outcome_lines(df) -> list[str]:
    """The runs counted by outcome, then for each outcome but ``settled`` its commonest reason."""
    counts = df["outcome"].value_counts()
    order = ["settled", "unsettled", "crashed", "diverged", "interrupted", "error"]
    names = [o for o in order if o in counts] + sorted(set(counts.index) - set(order))
    lines = ["  outcome: " + ", ".join(f"{o} {int(counts[o])}" for o in names)]
    for o in names:
        if o == "settled":
            continue
        reasons = df.loc[df["outcome"] == o, "outcome_reason"].fillna("").value_counts()
        text, n = next(iter(reasons.items()))
        more = f" (and {len(reasons) - 1} other reasons)" if len(reasons) > 1 else ""
        lines.append(f"    {o}: {n} x {text[:160]}{more}")
    return lines


def errors_line(out_dir: str | Path) -> str:
    """One line saying how many runs of a study ended in ``error`` (they could not be set up
    or raised) and why, the commonest reasons first; '' when none did."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # a damaged chunk was said already
        df = read_results(out_dir)
    bad = df[df["outcome"] == "error"]
    if bad.empty:
        return ""
    reasons = bad["outcome_reason"].fillna("").value_counts()
    why = "; ".join(f"{n} x {text[:120]}" for text, n in reasons.head(2).items())
    more = f"; and {len(reasons) - 2} other reasons" if len(reasons) > 2 else ""
    return (f"{len(bad)} of {len(df)} runs ended in error (runs "
            f"{', '.join(str(i) for i in bad['index'].head(5))}{', ...' if len(bad) > 5 else ''}): "
            f"{why}{more}; their rows are in {out_dir} (hiform sweep show {out_dir})")


def _fmt(v) -> str:
    if isinstance(v, float):
        return "n/a" if not np.isfinite(v) else f"{v:.4g}"
    return str(v)


def worst_cases(df, params: list[str]) -> list[str]:
    """One line per headline metric naming the worst run and its parameters."""
    ok = df[df["status"] == "success"]
    lines = []
    for metric, pick, label in (("t_PE_s", "max", "slowest to settle"),
                                ("KE_max_J", "max", "highest peak kinetic energy"),
                                ("min_separation_m", "min", "closest approach"),
                                ("deepest_level_max_error_m", "max", "largest deepest-level error")):
        col = ok[metric].dropna()
        if col.empty:
            continue
        i = col.idxmax() if pick == "max" else col.idxmin()
        row = ok.loc[i]
        where = ", ".join(f"{p} = {_fmt(row[p])}" for p in ["controller", *params])
        lines.append(f"  {label}: run {int(row['index'])} ({where}): {metric} = {_fmt(float(row[metric]))}")
    return lines


def show(out_dir: str | Path) -> str:
    """The text of ``hiform sweep show DIR``: runs, failures, per-axis ranges, the failure
    probability with a 95 % Wilson interval per controller, and the worst runs."""
    study = read_spec(out_dir)
    df = read_results(out_dir)
    from hiform.studies.folder import current_writer, writer_text

    n, total = len(df), study.n_runs
    writer = current_writer(out_dir)
    if writer is not None:
        todo = f" ({total - n} to go: a writer is at work, {writer_text(writer)})"
    else:
        todo = f" ({total - n} missing: hiform sweep run --resume)"
    lines = [f"{out_dir}: {n} of {total} runs finished" + ("" if n == total else todo)]
    if study.description:
        lines.append(f"  {study.description}")
    lines += outcome_lines(df)
    params = param_columns(study)
    for key in params:
        col = df[key]
        if col.dtype.kind in "fi":
            lines.append(f"  {key}: {col.min():.4g} .. {col.max():.4g} ({col.nunique()} values)")
        else:
            lines.append(f"  {key}: {', '.join(sorted(map(str, col.unique())))}")
    lines.append("failure (any outcome but settled) by controller, 95 % Wilson interval:")
    for ctrl, part in df.groupby("controller"):
        k = int(failed(part).sum())
        lo, hi = wilson_interval(k, len(part))
        below = int((part["min_separation_m"] < 0.5).sum())
        lines.append(f"  {ctrl}: {k} of {len(part)} runs, p = {k / len(part):.3f} [{lo:.3f}, {hi:.3f}]; "
                     f"{below} came closer than 0.5 m")
        for metric in ("KE_max_J", "t_PE_s", "min_separation_m", "deepest_level_mean_error_m"):
            col = part[metric].dropna()
            if not col.empty:
                lines.append(f"    {metric}: median {col.median():.4g}, range {col.min():.4g} .. {col.max():.4g}")
    worst = worst_cases(df, params)
    if worst:
        lines.append("worst runs:")
        lines += worst
    return "\n".join(lines)


def rerun(out_dir: str | Path, index: int, out: str | Path) -> dict:
    """Fly run ``index`` of a study again and write its full trajectory to ``out``:
    ``result.npz`` (:meth:`hiform.result.SimResult.save`), ``summary.json`` (its parameters and
    headline metrics, as ``hiform run --out`` writes them) and ``trajectory_3d.png``.

    Returns the summary (with ``matches_study``: whether KE_max equals the study's row; a
    damaged chunk of the study is left out of that comparison, said in one warning). ``out`` is
    locked while it is written (:mod:`hiform.studies.folder`) and every file is written whole
    (:mod:`hiform.files`).
    """
    import warnings

    from hiform.files import atomic_path, write_text_atomic
    from hiform.metrics import to_json_metrics
    from hiform.studies.build import batch_args
    from hiform.studies.folder import folder_lock
    from hiform.studies.sweep import check_folder

    study = read_spec(out_dir)
    if not (0 <= index < study.n_runs):
        raise ConfigError(f"--index {index}: the study has runs 0 .. {study.n_runs - 1}")
    out = Path(out)
    if out.resolve() == Path(out_dir).resolve():
        raise ConfigError(f"--out {out}: the study folder itself; give the run a folder of its own")
    with folder_lock(out, "hiform sweep rerun"):
        args = batch_args(study, [index])
        batch = args.fly(threads=1)
        res = batch.result(0)
        with atomic_path(out / "result.npz") as tmp:
            res.save(tmp)
        summary = {"study": str(out_dir), "index": index, "parameters": args.columns[0],
                   "status": res.status.value, "message": res.message,
                   "outcome": res.outcome.value, "outcome_reason": res.outcome_reason,
                   "hiform_version": res.settings["hiform_version"]}
        summary.update(to_json_metrics(res))
        listing = check_folder(out_dir, study)
        if listing.problems:
            warnings.warn(listing.summary(out_dir), HiformWarning, stacklevel=2)
        stored = _stored_row(Path(out_dir), listing, index)
        if stored is not None:
            ke = float(stored["KE_max_J"])
            summary["matches_study"] = bool(ke == summary.get("KE_max_J")
                                            or (not np.isfinite(ke) and summary.get("KE_max_J") is None))
        write_text_atomic(out / "summary.json", json.dumps(summary, indent=1, default=str) + "\n")
        if len(res.t) >= 2:
            from hiform.report.figures import plot_trajectories_3d, save, use_agg

            use_agg()
            ax = plot_trajectories_3d(res)
            with atomic_path(out / "trajectory_3d.png") as tmp:
                save(ax.figure, tmp)
    return summary


def _stored_row(out_dir: Path, listing, index: int):
    """The study's row of run ``index`` from its whole chunks (None if none holds it)."""
    import pyarrow.parquet as pq

    from hiform.studies.folder import indices_of

    for e in listing.readable:
        if index in set(indices_of(e["runs"]).tolist()):
            df = pq.read_table(out_dir / e["file"]).to_pandas()
            row = df[df["index"] == index]
            return None if row.empty else row.iloc[0]
    return None


def metric_names() -> list[str]:
    """The numeric metrics a map can show."""
    return [k for k, (t, _) in METRICS.items() if t in ("float64", "int64")]

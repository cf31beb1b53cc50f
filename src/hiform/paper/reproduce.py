"""The paper reproduction: every run of the paper, its metrics, the comparison and the report.

:func:`reproduce` (``hiform reproduce``) flies every controller on every reference in the
nominal case (:data:`RUNS`: the paper's step, 8 curve and spiral as flown, at 0.05 rad/s, and
Table 3's printed 2*pi*0.05 rad/s reading of the last two), every robustness case of Sec. VI on
the step, reruns each SMC-PD nominal run with the integration step halved (the convergence check
of :data:`CONVERGENCE_TOL_S`), and runs the SMC-PD calibration study of
:mod:`hiform.paper.smc_study`. It writes

* ``DIR/metrics.json``: every run's metrics and resolved settings, the comparison with the paper
  and the checks (schema in the README, section "The paper reproduction");
* ``DIR/report.md``: Tables 4-8 side by side with the paper, the two readings of Table 3, the
  robustness cases, the SMC-PD studies, the interpretation choices and errata, the figures;
* ``DIR/figures/*.png``: our Figs. 7-13.

This module only orchestrates: the plan (:mod:`hiform.paper.plan`) -> the jobs on a pool
(:mod:`hiform.paper.jobs`) -> the document (:mod:`hiform.paper.aggregate`) -> the figures and
the Markdown (:mod:`hiform.report.paper_figures`, :mod:`hiform.report.markdown`) -> the files.
Published numbers are only compared with (:mod:`hiform.report.tables`); no simulation or metric
reads them. The paper's ambiguities and errata, and the readings hiform takes, are in the
repository's ``docs/paper-notes.md``.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import hiform
from hiform.paper.aggregate import (ROBUSTNESS_TOL_PCT, analyse_robustness, compare_with_paper,
                                    convergence_record, evaluate_checks, robustness_record,
                                    run_record, study_section, to_strict_json)
from hiform.paper.convergence import CONVERGENCE_TOL_S
from hiform.paper.jobs import JobOutcome, run_jobs, worker_count
from hiform.paper.plan import (NOMINAL_CASE, RUNS, STUDY_NAME, JobKind, RunSpec, plan_jobs,
                               resolve_only, run_names)

__all__ = ["RunSpec", "RUNS", "STUDY_NAME", "run_names", "resolve_only", "CONVERGENCE_TOL_S",
           "SCHEMA_VERSION", "ROBUSTNESS_TOL_PCT", "reproduce", "analyse_robustness"]

SCHEMA_VERSION = 1
"""Version of the metrics.json layout (README, "The paper reproduction")."""


@dataclass
class _Collected:
    """The job outcomes of one reproduction, sorted by kind as they arrive."""

    results: dict[str, Any] = field(default_factory=dict)      # run name -> SimResult
    runs: dict[str, dict] = field(default_factory=dict)        # run name -> aggregate.run_record
    reruns: dict[str, dict] = field(default_factory=dict)      # run name -> step-halving payload
    study_rows: dict[str, list] = field(default_factory=dict)  # reading label -> rows
    wall_s: dict[str, float] = field(default_factory=dict)     # job label -> wall time [s]

    def add(self, outcome: JobOutcome) -> None:
        job = outcome.job
        self.wall_s[job.label] = outcome.wall_s
        if job.kind is JobKind.RUN:
            res, met = outcome.payload
            self.results[job.key] = res
            self.runs[job.key] = run_record(RUNS[job.key], res, met)
        elif job.kind is JobKind.STEP_HALVING:
            self.reruns[job.key] = outcome.payload
        else:
            self.study_rows[job.key] = outcome.payload


def _execute(jobs, workers: int, progress: bool) -> _Collected:
    """Run every job, with a progress bar on stderr when ``progress``."""
    from tqdm import tqdm

    collected = _Collected()
    bar = tqdm(total=len(jobs), desc="hiform reproduce", unit="job", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    try:
        for outcome in run_jobs(jobs, workers):
            collected.add(outcome)
            bar.set_postfix_str(f"{outcome.job.kind.value} {outcome.job.key} ({outcome.wall_s:.1f} s)")
            bar.update(1)
    finally:
        bar.close()
    return collected


def _attach_checks_to_runs(collected: _Collected) -> None:
    """The step-halving check and the robustness analysis, each on its run's record."""
    for name, rerun in collected.reruns.items():
        if name in collected.runs:
            collected.runs[name]["convergence"] = convergence_record(collected.runs[name], rerun)
    for name, run in collected.runs.items():
        if run["case"] != NOMINAL_CASE:
            run["robustness"] = robustness_record(run, collected.results, name)


def _document(collected: _Collected, names: list[str], do_study: bool, only, out_dir: Path,
              workers: int) -> dict[str, Any]:
    """The metrics.json document up to its comparison and checks (no figures, no total time)."""
    data: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "hiform_version": hiform.__version__,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "command": {"out_dir": str(out_dir), "only": None if only is None else list(names)
                    + ([STUDY_NAME] if do_study else []), "jobs": workers},
        "runs": {n: collected.runs[n] for n in names if n in collected.runs},
        "smc_study": study_section(do_study, collected.study_rows),
        "job_wall_time_s": collected.wall_s,
    }
    data["comparison"] = compare_with_paper(data["runs"])
    data["checks"] = evaluate_checks(data)
    return data


def _write(out_dir: Path, data: dict) -> Path:
    """Write metrics.json and report.md; returns the report's path."""
    from hiform.report.markdown import render_report

    (out_dir / "metrics.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    report = out_dir / "report.md"
    report.write_text(render_report(data))
    return report


def reproduce(out_dir: str | Path = "hiform-report", *, only: Iterable[str] | str | None = None,
              progress: bool = False, jobs: int | None = None) -> Path:
    """Run the paper's study and write ``report.md``, ``metrics.json`` and ``figures/``.

    Parameters
    ----------
    out_dir : path
        Report directory (created).
    only : iterable of str or str, optional
        Names of :func:`run_names` to do (default: all). The SMC-PD convergence rerun belongs to
        each SMC-PD nominal run.
    progress : bool
        Show a progress bar on stderr and print the total time.
    jobs : int, optional
        Worker processes (default: up to 2, at most the CPUs; 1 runs everything in this process).

    Returns
    -------
    Path
        The written ``report.md``.

    Raises
    ------
    ConfigError
        For unknown names in ``only``.
    """
    from hiform.report.paper_figures import draw_paper_figures

    wall0 = time.perf_counter()
    names, do_study = resolve_only(only)
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)

    study_labels: list[str] = []
    if do_study:
        from hiform.paper import smc_study

        study_labels = [r["label"] for r in smc_study.READINGS]
    job_list = plan_jobs(names, study_labels)
    workers = worker_count(len(job_list), jobs)
    collected = _execute(job_list, workers, progress)
    _attach_checks_to_runs(collected)

    data = _document(collected, names, do_study, only, out_dir, workers)
    if progress:
        print("hiform reproduce: drawing figures", file=sys.stderr)
    data["figures"] = draw_paper_figures(collected.results, fig_dir, data)
    data["total_wall_time_s"] = time.perf_counter() - wall0
    data = to_strict_json(data)
    report = _write(out_dir, data)
    if progress:
        n_pass = sum(c["passed"] for c in data["checks"])
        print(f"hiform reproduce: {len(data['runs'])} runs, {len(job_list)} jobs on {workers} "
              f"process(es), {n_pass}/{len(data['checks'])} checks passed, total time "
              f"{data['total_wall_time_s']:.1f} s", file=sys.stderr)
    return report

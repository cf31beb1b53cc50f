"""The machinery the paper's study shares between ``hiform reproduce`` and ``hiform compare``.

Both run a plan of jobs (:func:`hiform.paper.plan.plan_jobs`) on a pool (:func:`execute`),
collect the outcomes by kind (:class:`Collected`), attach the step-halving and robustness
analyses to their runs (:func:`attach_checks`), build the metrics.json document up to its
comparison (:func:`base_document`) and write ``metrics.json``, ``report.md`` and ``report.html``
(:func:`write_outputs`). :mod:`hiform.paper.reproduce` adds the paper-specific studies (Table 3
read two ways, the SMC-PD calibration study and convergence check); :mod:`hiform.paper.compare`
the ranking and the pairwise verdicts of any number of controllers.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import hiform
from hiform.paper.aggregate import convergence_record, robustness_record, run_record
from hiform.paper.jobs import JobOutcome, run_jobs
from hiform.paper.plan import NOMINAL_CASE, Job, JobKind

__all__ = ["SCHEMA_VERSION", "Collected", "execute", "attach_checks", "base_document",
           "write_outputs"]

SCHEMA_VERSION = 1
"""Version of the metrics.json layout (README, "The paper reproduction")."""


@dataclass
class Collected:
    """The job outcomes of one study, sorted by kind as they arrive."""

    results: dict[str, Any] = field(default_factory=dict)      # run name -> SimResult
    runs: dict[str, dict] = field(default_factory=dict)        # run name -> aggregate.run_record
    reruns: dict[str, dict] = field(default_factory=dict)      # run name -> step-halving payload
    study_rows: dict[str, list] = field(default_factory=dict)  # reading label -> rows
    calibration: dict[str, dict] = field(default_factory=dict)  # reading label -> refly_reading
    horizontal: dict[str, dict] = field(default_factory=dict)   # run name -> long step payload
    wall_s: dict[str, float] = field(default_factory=dict)     # job label -> wall time [s]

    def add(self, outcome: JobOutcome) -> None:
        """File one outcome under its kind."""
        job = outcome.job
        self.wall_s[job.label] = outcome.wall_s
        if job.kind is JobKind.RUN:
            res, met = outcome.payload
            self.results[job.key] = res
            self.runs[job.key] = run_record(job.run, res, met)
        elif job.kind is JobKind.STEP_HALVING:
            self.reruns[job.key] = outcome.payload
        elif job.kind is JobKind.CALIBRATION:
            self.calibration[job.key] = outcome.payload
        elif job.kind is JobKind.HORIZONTAL:
            self.horizontal[job.key] = outcome.payload
        else:
            self.study_rows[job.key] = outcome.payload


def execute(jobs: Sequence[Job], workers: int, progress: bool, desc: str) -> Collected:
    """Run every job, with a progress bar named ``desc`` on stderr when ``progress``."""
    from tqdm import tqdm

    collected = Collected()
    bar = tqdm(total=len(jobs), desc=desc, unit="job", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    try:
        for outcome in run_jobs(jobs, workers):
            collected.add(outcome)
            bar.set_postfix_str(f"{outcome.job.kind.value} {outcome.job.key} ({outcome.wall_s:.1f} s)")
            bar.update(1)
    finally:
        bar.close()
    return collected


def attach_checks(collected: Collected) -> None:
    """The step-halving check and the robustness analysis, each on its run's record."""
    for name, rerun in collected.reruns.items():
        if name in collected.runs:
            collected.runs[name]["convergence"] = convergence_record(collected.runs[name], rerun)
    for name, run in collected.runs.items():
        if run["case"] != NOMINAL_CASE:
            run["robustness"] = robustness_record(run, collected.results, name)


def base_document(collected: Collected, names: Sequence[str], command: dict[str, Any],
                  smc_study: dict[str, Any], smc_calibration: dict[str, Any] | None = None
                  ) -> dict[str, Any]:
    """The metrics.json document's provenance, runs, SMC-PD study (and, given, its calibration
    against Tables 4-7) and job times, in its order (the caller adds ``comparison``, ``checks``,
    ``figures``, ``total_wall_time_s``)."""
    doc = {
        "schema_version": SCHEMA_VERSION,
        "hiform_version": hiform.__version__,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "command": command,
        "runs": {n: collected.runs[n] for n in names if n in collected.runs},
        "smc_study": smc_study,
    }
    if smc_calibration is not None:
        doc["smc_calibration"] = smc_calibration
    doc["job_wall_time_s"] = collected.wall_s
    return doc


def write_outputs(out_dir: Path, data: dict, render: Callable[[dict], str],
                  render_html: Callable[[dict, Path], str] | None = None) -> Path:
    """Write metrics.json, ``render(data)`` as report.md and, given, ``render_html(data, out_dir)``
    as report.html; returns the path of report.md."""
    (out_dir / "metrics.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    report = out_dir / "report.md"
    report.write_text(render(data))
    if render_html is not None:
        (out_dir / "report.html").write_text(render_html(data, out_dir), encoding="utf-8")
    return report

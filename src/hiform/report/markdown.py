"""The reproduction report (``report.md``) as a pure function of the ``metrics.json`` document.

:func:`render_report` turns the document written by :func:`hiform.paper.reproduce.reproduce`
into Markdown: the checks, the interpretation choices and errata, Tables 4-8 side by side with
the paper, the two readings of Table 3, the robustness cases, the SMC-PD studies, the figures and
the runs. It simulates nothing: every number, count, ratio and verdict in its sentences is read
or computed from the document, so the wording follows the run (a verdict that can go either way is
worded from the data, e.g. "reproduces" / "does not reproduce").
"""

from __future__ import annotations

from hiform.control import CONTROLLER_LABELS, CONTROLLERS
from hiform.metrics.distances import SAFETY_DISTANCE_M
from hiform.paper.plan import run_name
from hiform.paper.published import DISTANCE_TABLE_NUMBER
from hiform.report.md_common import _REF_TITLE, fmt, md_table, PAPER_NOTES_DOC
from hiform.report.md_prose import _choices, _robustness, _smc_studies
from hiform.report.md_tables import _distance_tables, _readings, _table4, _table8
from hiform.report.tables import DISTANCE_MATCH_TOL_M, N_WITHIN_KEY


__all__ = ["render_report", "md_table", "fmt", "PAPER_NOTES_DOC"]


def _header(data) -> str:
    runs = data["runs"]
    only = data["command"]["only"]
    return "\n".join([
        "# Reproduction of *Comparison of Linear and Nonlinear Methods for Distributed Control "
        "of a Hierarchical Formation of UAVs*",
        "",
        f"Written by `hiform reproduce` (hiform {data['hiform_version']}, Python {data['python']}) "
        f"on {data['created_utc']}: {len(runs)} simulation runs"
        + (f" (only: {', '.join(only)})" if only else " (the whole study)")
        + f", {data['command']['jobs']} process(es), total time "
        f"**{data['total_wall_time_s']:.1f} s**. Every number below is also in `metrics.json`.",
        "",
        "Paper values are compared with, never used: deviations are *ours - paper*, "
        "and *%* is relative to the paper's value. Entries the paper itself gets wrong "
        f"(hiform's `{PAPER_NOTES_DOC}`, section \"Errata\") are marked *(unreliable)* and left out "
        "of the worst/mean deviations.",
    ])


def _summary(data) -> str:
    out = ["## Summary", ""]
    checks = data["checks"]
    if checks:
        out.append(md_table(["check", "result", "detail"],
                            [[c["name"], "PASS" if c["passed"] else "**FAIL**", c["detail"]]
                             for c in checks]))
        out.append("")
    summ = data["comparison"]["distance_summary"]
    rows = []
    for ref, tab in DISTANCE_TABLE_NUMBER.items():
        for ctrl in CONTROLLERS:
            s = summ[ref].get(ctrl)
            if s:
                rows.append([f"Table {tab} ({_REF_TITLE[ref]})", CONTROLLER_LABELS[ctrl],
                             f"{s['worst_abs_dev_m']:.4f} ({s['worst_pair']})",
                             f"{s['mean_abs_dev_m']:.4f}",
                             f"{s[N_WITHIN_KEY]}/{s['n_pairs']}", s["n_unreliable"]])
    if rows:
        out.append("Minimum distances against Tables 5-7 (absolute deviation, m):")
        out.append("")
        out.append(md_table(["table", "controller", "worst", "mean",
                             f"within {DISTANCE_MATCH_TOL_M:g} m",
                             "unreliable (left out)"], rows))
    closest = _closest_pairs(data)
    if closest:
        out += ["", closest]
    return "\n".join(out)


def _closest_pairs(data) -> str:
    """The closest pair of each run's whole flight (every pair, every sample), against the
    paper's safety distance: one line per controller, and the runs below it."""
    runs = [r for r in data["runs"].values() if (r.get("metrics") or {}).get("min_separation_m")]
    if not runs:
        return ""
    lines = [f"Closest pair of the whole flight (every pair of drones, every sample; the paper's "
             f"safety distance is {SAFETY_DISTANCE_M:g} m):", ""]
    for ctrl in CONTROLLERS:
        mine = [r for r in runs if r["controller"] == ctrl]
        if not mine:
            continue
        worst = min(mine, key=lambda r: r["metrics"]["min_separation_m"]["distance_m"])
        sep = worst["metrics"]["min_separation_m"]
        below = [r for r in mine if r["metrics"]["min_separation_m"]["distance_m"] < SAFETY_DISTANCE_M]
        verdict = (f"{len(below)} of {len(mine)} runs come closer than {SAFETY_DISTANCE_M:g} m "
                   f"({', '.join(run_name(r['controller'], r['reference'], r['case']) for r in below)})"
                   if below else f"no run comes closer than {SAFETY_DISTANCE_M:g} m")
        lines.append(f"- **{CONTROLLER_LABELS[ctrl]}**: closest {sep['distance_m']:.4f} m, "
                     f"{sep['pair']} at t = {sep['time_s']:.2f} s "
                     f"({run_name(worst['controller'], worst['reference'], worst['case'])}); "
                     f"{verdict}.")
    return "\n".join(lines)


def _figures(data) -> str:
    out = ["## Figures", ""]
    if not data["figures"]:
        out.append("(No figure: no run.)")
    for f in data["figures"]:
        out += [f"![{f['caption']}]({f['file']})", "", f"*{f['caption']}*", ""]
    return "\n".join(out)


def _runs(data) -> str:
    rows = []
    for name, r in data["runs"].items():
        s = r["settings"]
        rows.append([name, r["status"], f"{s['duration_s']:g}", s["method"], s["substeps"],
                     f"{s.get('wall_time_s', 0.0):.2f}", fmt(r["metrics"].get("KE_max_J")),
                     fmt(r["metrics"].get("t_PE_s"))])
    return "\n".join(["## Runs", "", md_table(
        ["run", "status", "duration [s]", "method", "substeps", "wall time [s]", "KE_max [J]",
         "t_PE [s]"], rows), "", "Resolved settings of every run (controller gains included) are "
        "in `metrics.json` under `runs.<name>.settings`."])


def render_report(data: dict) -> str:
    """The Markdown report for a ``metrics.json`` document (see the README for its schema)."""
    sections = [_header(data), _summary(data), _table4(data), _readings(data),
                _distance_tables(data), _table8(data), _robustness(data), _smc_studies(data),
                _choices(data), _figures(data), _runs(data)]
    return "\n\n".join(sections) + "\n"

"""The reproduction report (``report.md``, ``report.html``) as a pure function of the
``metrics.json`` document.

:func:`report_blocks` turns the document written by :func:`hiform.paper.reproduce.reproduce`
into the blocks of :mod:`hiform.report.document`, which :func:`render_report` renders as
Markdown and :func:`render_report_html` as one self-contained HTML page: the checks, the
interpretation choices and errata, Tables 4-8 side by side with the paper, the two readings
of Table 3, the robustness cases, the SMC-PD studies, the figures and the runs. It simulates
nothing: every number, count, ratio and verdict in its sentences is read or computed from the
document, so the wording follows the run (a verdict that can go either way is worded from the
data, e.g. "reproduces" / "does not reproduce").
"""

from __future__ import annotations

from hiform.control import CONTROLLER_LABELS, CONTROLLERS
from hiform.metrics.distances import SAFETY_DISTANCE_M
from hiform.paper.plan import run_name
from hiform.paper.published import DISTANCE_TABLE_NUMBER
from hiform.report.document import (Bullets, Figure, Heading, Paragraph, Table, to_html,
                                    to_markdown)
from hiform.report.md_common import _REF_TITLE, fmt, md_table, PAPER_NOTES_DOC
from hiform.report.md_prose import _choices, _robustness, _smc_studies
from hiform.report.md_tables import _distance_tables, _readings, _table4, _table8
from hiform.report.tables import DISTANCE_MATCH_TOL_M, N_WITHIN_KEY


__all__ = ["report_blocks", "render_report", "render_report_html", "md_table", "fmt",
           "PAPER_NOTES_DOC"]


def _header(data) -> list:
    runs = data["runs"]
    only = data["command"]["only"]
    return [
        Heading(1, "Reproduction of *Comparison of Linear and Nonlinear Methods for Distributed "
                "Control of a Hierarchical Formation of UAVs*"),
        Paragraph(
        f"Written by `hiform reproduce` (hiform {data['hiform_version']}, Python {data['python']}) "
        f"on {data['created_utc']}: {len(runs)} simulation runs"
        + (f" (only: {', '.join(only)})" if only else " (the whole study)")
        + f", {data['command']['jobs']} process(es), total time "
        f"**{data['total_wall_time_s']:.1f} s**. Every number below is also in `metrics.json`."),
        Paragraph(
        "Paper values are compared with, never used: deviations are *ours - paper*, "
        "and *%* is relative to the paper's value. Entries the paper itself gets wrong "
        f"(hiform's `{PAPER_NOTES_DOC}`, section \"Errata\") are marked *(unreliable)* and left out "
        "of the worst/mean deviations."),
    ]


def _summary(data) -> list:
    checks = data["checks"]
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
    out: list = [Heading(2, "Summary", trailing_blank=not checks and not rows)]
    if checks:
        out.append(Table(["check", "result", "detail"],
                         [[c["name"], "PASS" if c["passed"] else "**FAIL**", c["detail"]]
                          for c in checks], trailing_blank=not rows))
    if rows:
        out.append(Paragraph("Minimum distances against Tables 5-7 (absolute deviation, m):"))
        out.append(Table(["table", "controller", "worst", "mean",
                          f"within {DISTANCE_MATCH_TOL_M:g} m",
                          "unreliable (left out)"], rows))
    return out + _closest_pairs(data)


def _closest_pairs(data) -> list:
    """The closest pair of each run's whole flight (every pair, every sample), against the
    paper's safety distance: one line per controller, and the runs below it."""
    runs = [r for r in data["runs"].values() if (r.get("metrics") or {}).get("min_separation_m")]
    if not runs:
        return []
    intro = (f"Closest pair of the whole flight (every pair of drones, every sample; the paper's "
             f"safety distance is {SAFETY_DISTANCE_M:g} m):")
    lines = []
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
        lines.append(f"**{CONTROLLER_LABELS[ctrl]}**: closest {sep['distance_m']:.4f} m, "
                     f"{sep['pair']} at t = {sep['time_s']:.2f} s "
                     f"({run_name(worst['controller'], worst['reference'], worst['case'])}); "
                     f"{verdict}.")
    if not lines:
        return [Paragraph(intro, trailing_blank=True)]
    return [Paragraph(intro), Bullets(lines, marker="-")]


def _figures(data, animations=()) -> list:
    """The figures, then any animation (:class:`~hiform.report.document.Animation`)."""
    out: list = [Heading(2, "Figures")]
    if not data["figures"]:
        out.append(Paragraph("(No figure: no run.)"))
    out += [Figure(f["file"], f["caption"]) for f in data["figures"]]
    out += list(animations)
    if len(out) > 1 and isinstance(out[-1], Figure):
        out[-1] = Figure(out[-1].file, out[-1].caption, trailing_blank=True)
    return out


def _runs(data) -> list:
    rows = []
    for name, r in data["runs"].items():
        s = r["settings"]
        rows.append([name, r["status"], f"{s['duration_s']:g}", s["method"], s["substeps"],
                     f"{s.get('wall_time_s', 0.0):.2f}", fmt(r["metrics"].get("KE_max_J")),
                     fmt(r["metrics"].get("t_PE_s"))])
    return [Heading(2, "Runs"), Table(
        ["run", "status", "duration [s]", "method", "substeps", "wall time [s]", "KE_max [J]",
         "t_PE [s]"], rows), Paragraph("Resolved settings of every run (controller gains included) "
        "are in `metrics.json` under `runs.<name>.settings`.")]


def report_blocks(data: dict, *, animations=()) -> list:
    """The report of a ``metrics.json`` document as blocks (:mod:`hiform.report.document`).

    ``animations`` (:class:`~hiform.report.document.Animation`, e.g. a GIF of the step run)
    go at the end of the Figures section: the hook for issue 16's ``hiform.report.animate``;
    nothing passes one yet.
    """
    return [*_header(data), *_summary(data), *_table4(data), *_readings(data),
            *_distance_tables(data), *_table8(data), *_robustness(data), *_smc_studies(data),
            *_choices(data), *_figures(data, animations), *_runs(data)]


def render_report(data: dict, *, animations=()) -> str:
    """The Markdown report for a ``metrics.json`` document (see the README for its schema)."""
    return to_markdown(report_blocks(data, animations=animations))


def render_report_html(data: dict, base_dir, *, animations=()) -> str:
    """The report as one self-contained HTML page, its figures (files relative to
    ``base_dir``) embedded (:func:`hiform.report.document.to_html`)."""
    return to_html(report_blocks(data, animations=animations), base_dir=base_dir)

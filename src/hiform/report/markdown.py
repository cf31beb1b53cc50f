"""The reproduction report (``report.md``) as a pure function of the ``metrics.json`` document.

:func:`render_report` turns the document written by :func:`hiform.paper.reproduce.reproduce`
into Markdown: the checks, the interpretation choices and errata, Tables 4-8 side by side with
the paper, the two readings of Table 3, the robustness cases, the SMC-PD studies, the figures and
the runs. It simulates nothing: every number, count, ratio and verdict in its sentences is read
or computed from the document, so the wording follows the run (a verdict that can go either way is
worded from the data, e.g. "reproduces" / "does not reproduce").
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

from hiform.control import CONTROLLER_LABELS, CONTROLLERS
from hiform.metrics.distances import SAFETY_DISTANCE_M
from hiform.paper.aggregate import ROBUSTNESS_TOL_PCT
from hiform.paper.plan import ROBUSTNESS_CASES, ROBUSTNESS_REFERENCE, run_name
from hiform.paper.published import DISTANCE_TABLE_NUMBER, PAPER_REFERENCES
from hiform.report.tables import (DISTANCE_MATCH_TOL_M, LEVEL_LABELS, N_WITHIN_KEY,
                                  TABLE4_INDEX_OF, TABLE8_TERMS, table4_key)

__all__ = ["render_report", "md_table", "fmt", "PAPER_NOTES_DOC"]

PAPER_NOTES_DOC = "docs/paper-notes.md"
"""hiform's page on the paper's ambiguities, its interpretation choices and the errata (in the
repository), which the report refers to."""

_REF_TITLE = {"step": "step change", "eight": "8 curve", "spiral": "arithmetic spiral"}
_NOT_RUN = "—"
_UNDERSHOOT_M = 0.01    # a robustness deficit below the nominal run counts as an undershoot above this
_SMALL_ERROR_M = 0.01   # steady altitude errors below this are too small to compare with the figures
_CARRY_OVER_PCT = 2.0   # an SMC-PD KE_max within this % of the paper's counts as reproduced
_CLOSE_PCT = 5.0        # Table 8 terms within this % of the paper's "agree closely"
_FIT_PCT = 5.0          # LQR-I's L from-e within this % of the paper's "fits" it
_RETURN_PCT = 0.1       # LQR-I ends within this % of its setpoint: the altitude error is removed
_TPE_CLOSE_S = 0.1      # a study reading's t_PE within this of the paper's "climbs as fast"
_LQR_CHOICES = ("Q's entries in Eq. 7 order, no hover trim, the prefilter on the leader's z "
                "reference only, state feedback on x - x(0), a continuous-time controller")


def _table4_labels() -> dict[str, str]:
    """Row label of each Table 4 quantity: ``KE_max LQR-I [J]``, ..., ``E_KE [%]``."""
    labels = {}
    for metric, index in TABLE4_INDEX_OF.items():
        quantity, unit = metric.rsplit("_", 1)
        for ctrl in CONTROLLERS:
            labels[table4_key(ctrl, metric)] = f"{quantity} {CONTROLLER_LABELS[ctrl]} [{unit}]"
        labels[index] = f"{index.rsplit('_', 1)[0]} [%]"
    return labels


_T4_LABELS = _table4_labels()
_TERMS = {term: term.replace("_", " ") for term in TABLE8_TERMS}  # from_e -> "from e"


def fmt(v, spec: str = ".4f", *, sign: bool = False) -> str:
    """A number for a table cell; ``—`` for None."""
    if v is None:
        return _NOT_RUN
    if isinstance(v, bool):
        return "yes" if v else "no"
    return format(v, ("+" if sign else "") + spec)


def md_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for r in rows:
        lines.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(lines)


def _cells(rec: dict, spec: str = ".4f", pct_spec: str = ".2f", dev_spec: str | None = None
           ) -> list[str]:
    """paper, ours, deviation, deviation % of a comparison record."""
    mark = " (unreliable)" if rec.get("unreliable") else ""
    return [fmt(rec["paper"], spec) + mark, fmt(rec["ours"], spec),
            fmt(rec["dev"], dev_spec or spec, sign=True),
            fmt(rec["dev_pct"], pct_spec, sign=True)]


def _run(data, name):
    return data["runs"].get(name)


def _level_of(name: str) -> int | None:
    """The level of a drone from :data:`LEVEL_LABELS` (``"f3-f7"`` is a range)."""
    num = lambda n: int(n[1:]) if n[1:].isdigit() else None  # noqa: E731
    for level, label in LEVEL_LABELS.items():
        for part in label.split(","):
            lo, _, hi = part.strip().partition("-")
            if name == lo or (hi and num(name) is not None and num(lo) is not None
                              and num(lo) <= num(name) <= num(hi)):
                return level
    return None


def _lqr_evidence(data) -> str:
    """What LQR-I's interpretation choices rest on in this run: its Table 4 and Tables 5-7 checks,
    and the readings of Table 3 (computed; empty when none of them was run)."""
    checks = [c for c in data["checks"] if c["name"].startswith(("Table 4 LQR-I", "d_min LQR-I"))]
    parts = []
    if checks:
        n_pass = sum(c["passed"] for c in checks)
        parts.append(f"{n_pass} of {len(checks)} LQR-I checks against Table 4 and Tables 5-7 "
                     "pass in this run (Summary)")
    m = {b: (data["comparison"]["readings"].get(b) or {}).get("matches") for b in ("eight", "spiral")}
    m = {b: v for b, v in m.items() if v}
    if m:
        parts.append("the reading of Table 3 closest to the paper is "
                     + ", ".join(f"`{v}` for the {_REF_TITLE[b]}" for b, v in m.items())
                     + " (Table 3 read two ways)")
    return "; ".join(parts)


# ============================================================================ sections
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


def _choices(data) -> str:
    smc = _run(data, run_name("smc-pd", "step")) or next((r for r in data["runs"].values()
                                                          if r["controller"] == "smc-pd"), None)
    lqr = _run(data, run_name("lqr-i", "step")) or next((r for r in data["runs"].values()
                                                         if r["controller"] == "lqr-i"), None)
    lines = ["## Interpretation choices", "",
             "The paper leaves these open or prints them inconsistently; the reproduction uses "
             f"(the reasons and the evidence are in hiform's `{PAPER_NOTES_DOC}`):",
             "",
             "* **Formation** (Fig. 2 is missing): L -> f1, f2; f1 -> f3, f4, f5; f2 -> f6, f7; "
             "f4 -> f8; f6 -> f9 (levels 1-4), offsets and initial positions of Table 2, every "
             "drone at rest at z = 0.",
             "* **World frame**: x, y, z up with Eq. 5's rotation, which makes the frame "
             "*left-handed*. Tables 5-7 depend on it, so it is kept; the 3-D figures plot "
             "(x, -y, z) and label the axis *-y*, so the pictures are not mirrored.",
             "* **LQR-I**: Q's 15 entries in Eq. 7 order then the three integrals; no hover trim "
             "(u = K_i int e - K_p x, the z integrator builds up m g; there is no ground); the "
             "prefilter 1/(0.57 s + 1) on the leader's z reference only; state feedback on "
             "x - x(0); continuous-time controller (0.01 s is the logging rate). No gain is "
             "tuned, but these readings were chosen because they reproduce the tables"
             + (f": {ev}." if (ev := _lqr_evidence(data)) else "."),
             "* **References**: the 8 curve and the spiral at **0.05 rad/s**, not Table 3's "
             "printed 2*pi*0.05; both readings are compared below"
             + _reference_evidence(data) + ".",
             "* **t_PE**: MATLAB `stepinfo` on data, 2 % band of the step (final value = last "
             "sample), settling time interpolated at the last exit from the band.",
             "* **Table 8**: computed per drone as int e'Q_e e dt + int x'Q_x x dt + "
             "int u'R u dt (the values, not the derivatives the caption writes), with x the "
             "absolute state and u the absolute input; the quoted swarm totals are sums over "
             "all drones (1 L + 2 + 5 + 2 followers).",
             "* **Eq. 28** weights the derivative of x_a; the design uses the standard LQR cost "
             "on x_a.",
             "* **SMC-PD**: Appendix A gives only lower bounds for the switching gains and does "
             "not say how the z PD enters the thrust surface; these are our calibration, not the "
             "paper's (see the SMC-PD study below).",
             ]
    if smc:
        cs = smc["settings"].get("controller_settings", {})
        keep = {k: cs[k] for k in ("c", "beta", "k_factors", "thrust_mode", "uhat_t_form",
                                   "lead_mode", "d_mode", "sat_mode", "lead") if k in cs}
        lines.append(f"  Settings used: `{keep}`.")
    integ = []
    for run in (lqr, smc):
        if run:
            s = run["settings"]
            integ.append(f"{CONTROLLER_LABELS.get(run['controller'], run['controller'])}: "
                         f"{s['method']} with "
                         f"{s['substeps']} substeps per {s['dt_s']:g} s output step "
                         f"(h = {s['dt_s'] / s['substeps'] * 1e3:g} ms)")
    if integ:
        lines.append("* **Integration**: " + "; ".join(integ) + ". The exponential integrator "
                     "(etd2) is for the stiff LQR-I loop, the Rosenbrock-W step (rosw), implicit "
                     "on the thrust loop alone, for SMC-PD's thrust loop inside its boundary "
                     "layer (hiform.engine); the step-halving checks above test the SMC-PD runs.")
    lead = (smc or {}).get("settings", {}).get("controller_settings", {}).get("lead")
    lead_text = ("* Eq. 19 writes the lead compensator (s - z_z)/(s - z_p), Table 9 "
                 "(s + 0.01)/(s + 1): zero at -0.01, pole at -1 used.")
    if lead and len(lead) == 2 and lead[1]:
        lead_text = (f"* Eq. 19 writes the lead compensator (s - z_z)/(s - z_p), Table 9 "
                     f"(s + 0.01)/(s + 1): zero at -{lead[0]:g}, pole at -{lead[1]:g} used. Its DC "
                     f"gain is {lead[0] / lead[1]:g}.")
    lines += ["", "### Errata and unreliable entries", ""] + _errata(data) + [
              lead_text,
              "* Eq. 23 vs Eq. 26: u_hat_T's gravity term; the SMC settings above say which form "
              "(`uhat_t_form`).",
              "* Eq. 2 is the Jx = Jy case and its gyroscopic term vanishes with J_mp = 0 "
              "(Table 1).",
              ] + _table7_note(data)
    return "\n".join(lines)


def _reference_evidence(data) -> str:
    """Which reading of Table 3 the run's LQR-I numbers pick (computed), for the choices list."""
    m = {b: (data["comparison"]["readings"].get(b) or {}).get("matches") for b in ("eight", "spiral")}
    m = {b: v for b, v in m.items() if v}
    if not m:
        return " (not both flown in this run, so no verdict)"
    if all(v == b for b, v in m.items()):
        return (" and LQR-I picks 0.05 rad/s for " + " and ".join(_REF_TITLE[b] for b in m)
                + " (Table 3 read two ways)")
    return (" and LQR-I picks " + ", ".join(f"`{v}` for the {_REF_TITLE[b]}" for b, v in m.items())
            + ": the printed reading fits better there, 0.05 rad/s is flown nonetheless")


def _close(a, b) -> bool:
    return a is not None and b is not None and abs(a - b) <= DISTANCE_MATCH_TOL_M


def _errata(data) -> list[str]:
    """The errata of Tables 5, 6 and 8, each checked against this run's numbers."""
    cmp_ = data["comparison"]
    t5, t6 = cmp_["table5"], cmp_["table6"]
    pairs = ("f4-f8", "f4-f9")
    pr = lambda t, p, c: f"{t[p][c]['paper']:.4f}"  # noqa: E731
    ours = lambda t, p, c: fmt(t[p][c]["ours"])  # noqa: E731
    lines = []
    if all(p in t5 for p in pairs):
        smc_is_lqr = all(_close(t5[p]["smc-pd"]["paper"], t5[p]["lqr-i"]["ours"]) for p in pairs)
        flown = [c for c in CONTROLLERS if all(t5[p][c]["ours"] is not None for p in pairs)]
        lqr_fits = [c for c in flown
                    if all(_close(t5[p]["lqr-i"]["paper"], t5[p][c]["ours"]) for p in pairs)]
        have_lqr = all(t5[p]["lqr-i"]["ours"] is not None for p in pairs)
        flagged = all(t5[p][c]["unreliable"] for p in pairs for c in CONTROLLERS)
        smc_text = (("are what the LQR-I simulation gives" if smc_is_lqr else
                     "are not what the LQR-I simulation gives")
                    + f" (ours {ours(t5, pairs[0], 'lqr-i')}, {ours(t5, pairs[1], 'lqr-i')}, "
                    + ("" if smc_is_lqr else "not ") + f"within {DISTANCE_MATCH_TOL_M:g} m)"
                    if have_lqr else
                    "are, in docs/paper-notes.md, what LQR-I gives (LQR-I not run here)")
        fit_text = ("fit " + " and ".join(CONTROLLER_LABELS[c] for c in lqr_fits) if lqr_fits else
                    "fit neither controller" if len(flown) == len(CONTROLLERS) else
                    "do not fit " + (" or ".join(CONTROLLER_LABELS[c] for c in flown) or
                                     "anything flown in this run"))
        lines.append(
            f"* Table 5, row f4: the printed SMC entries f4-f8, f4-f9 ({pr(t5, 'f4-f8', 'smc-pd')}, "
            f"{pr(t5, 'f4-f9', 'smc-pd')}) {smc_text}, and the printed LQR entries "
            f"({pr(t5, 'f4-f8', 'lqr-i')}, {pr(t5, 'f4-f9', 'lqr-i')}) {fit_text} (ours SMC-PD "
            f"{ours(t5, pairs[0], 'smc-pd')}, {ours(t5, pairs[1], 'smc-pd')}): both columns' "
            f"f4-f8 and f4-f9 are {'marked' if flagged else 'NOT all marked'} unreliable.")
    if all(p in t6 for p in ("f3-f9", "f4-f9", "f5-f9")):
        p_smc, p_lqr = t6["f4-f9"]["smc-pd"]["paper"], t6["f4-f9"]["lqr-i"]["paper"]
        implied = (t6["f3-f9"]["smc-pd"]["paper"] + t6["f5-f9"]["smc-pd"]["paper"]) / 2
        same = abs(p_smc - p_lqr) < 5e-5
        lines.append(
            f"* Table 6, SMC f4-f9 ({p_smc:.4f}) {'equals' if same else 'differs from'} the LQR "
            f"value ({p_lqr:.4f}) while its SMC neighbours f3-f9, f5-f9 imply about {implied:.2f} "
            f"(their mean; ours {ours(t6, 'f4-f9', 'smc-pd')}): "
            + ("unreliable." if t6["f4-f9"]["smc-pd"]["unreliable"] else "not marked unreliable."))
    lines.append(_table8_erratum(cmp_["table8"]))
    return lines


def _table8_erratum(t8: dict) -> str:
    """The SMC spiral L entries of Table 8 against the other five columns' L entries (computed)."""
    rec = t8["spiral"]["smc-pd"]["L"]
    second = LEVEL_LABELS[2]

    def ratio(ref, ctrl):  # the paper's L from x over the level-2 drones' from x, same column
        return t8[ref][ctrl]["L"]["from_x"]["paper"] / t8[ref][ctrl][second]["from_x"]["paper"]

    others = [ratio(r, c) for r in PAPER_REFERENCES for c in CONTROLLERS
              if (r, c) != ("spiral", "smc-pd")]
    this = ratio("spiral", "smc-pd")
    odd = not min(others) <= this <= max(others)
    ours_txt = (f"; ours {rec['from_x']['ours']:.2E}, {rec['from_x']['dev_pct']:+.0f} %"
                if rec["from_x"]["ours"] is not None else "")
    return (f"* Table 8: the SMC spiral entries for L (from x {rec['from_x']['paper']:.2E}, total "
            f"{rec['total']['paper']:.2E}{ours_txt}) "
            + ("break" if odd else "do not break")
            + f" the pattern of the other {len(others)} columns: L's from x is {this:.3f} times the "
            f"{second} entry's, against {min(others):.3f}-{max(others):.3f} elsewhere; the "
            "quoted SMC spiral total uses them: "
            + ("unreliable." if rec["from_x"]["unreliable"] else "not marked unreliable.")
            + " Its caption's derivatives are not what its values are (see above).")


def _table7_note(data) -> list[str]:
    """LQR-I's Table 7 pairs that differ from the printed 4th decimal (computed)."""
    t7 = data["comparison"]["table7"]
    recs = [(p, r["lqr-i"]) for p, r in t7.items()
            if r["lqr-i"]["ours"] is not None and not r["lqr-i"]["unreliable"]]
    if not recs:
        return []
    off = [(p, r) for p, r in recs if round(r["ours"], 4) != r["paper"]]
    if not off:
        return [f"* Table 7, LQR-I: all {len(recs)} pairs round to the printed 4th decimal."]
    units = max(round(abs(round(r["ours"], 4) - r["paper"]) * 1e4) for _, r in off)
    worst = max(off, key=lambda pr: abs(pr[1]["dev"]))
    return [f"* Table 7, LQR-I: {len(off)} of {len(recs)} pairs differ from the printed value in "
            f"the 4th decimal (by at most {units} unit(s); largest deviation "
            f"{abs(worst[1]['dev']):.5f} m, {worst[0]}); docs/paper-notes.md discusses them."]


def _table4(data) -> str:
    t4 = data["comparison"]["table4"]
    rows = []
    for ref in PAPER_REFERENCES:
        for key, label in _T4_LABELS.items():
            rec = t4[ref][key]
            rows.append([_REF_TITLE[ref], label] + _cells(rec, dev_spec=".5f"))
    out = ["## Table 4: performance indices (Eqs. 32-33)", "",
           md_table(["reference", "quantity", "paper", "ours", "deviation", "deviation %"], rows),
           "",
           "E_KE = (KE_max,LQR - KE_max,SMC) / (KE_max,LQR + KE_max,SMC) x 100 % (Eq. 32) compares "
           "the peak kinetic energies: negative when SMC-PD's peak is the larger. E_PE = (t_PE,LQR "
           "- t_PE,SMC) / t_PE,LQR x 100 % (Eq. 33) compares the settling times of the total "
           "potential energy: positive when SMC-PD settles sooner.",
           ""]
    ke_smc, tp_smc = table4_key("smc-pd", "KE_max_J"), table4_key("smc-pd", "t_PE_s")
    smc = [(ref, t4[ref]) for ref in PAPER_REFERENCES if t4[ref][ke_smc]["ours"] is not None]
    if smc:
        parts = [f"{_REF_TITLE[ref]}: KE_max {r[ke_smc]['ours']:.2f} J vs "
                 f"{r[ke_smc]['paper']:.2f} J ({r[ke_smc]['dev_pct']:+.1f} %), "
                 f"t_PE {r[tp_smc]['ours']:.3f} s vs {r[tp_smc]['paper']:.3f} s "
                 f"({r[tp_smc]['dev']:+.3f} s)" for ref, r in smc]
        out.append(
            "**SMC-PD entries.** The paper does not publish SMC-PD's switching gains nor how the "
            "altitude PD enters the thrust sliding surface, so these entries come from our "
            "calibrated reading (see the SMC-PD study), not from the paper's controller: "
            + "; ".join(parts) + ". E_KE and E_PE are computed from our two controllers' numbers, "
            "so they inherit the SMC-PD deviations. The LQR-I entries tune no gain: Q and R are "
            f"the paper's, read with choices the paper leaves open ({_LQR_CHOICES}; see "
            "Interpretation choices), chosen because they reproduce the tables"
            + (f": {ev}." if (ev := _lqr_evidence(data)) else "."))
        if len(smc) == 3:
            ke = {ref: r[ke_smc] for ref, r in smc}
            kl = {ref: r[table4_key("lqr-i", "KE_max_J")] for ref, r in smc}
            out.append("")
            out.append(_carry_over(ke, kl))
    return "\n".join(out)


def _trend(vals: Sequence[float]) -> str:
    """'rises' / 'falls' / 'does not move one way' for step -> 8 curve, spiral."""
    first, rest = vals[0], vals[1:]
    if all(v > first for v in rest):
        return "rises"
    if all(v < first for v in rest):
        return "falls"
    return "does not move one way"


def _carry_over(ke: dict, kl: dict) -> str:
    """Does the SMC-PD calibration on the step carry over to the curves? (Table 4's KE_max.)"""
    refs = ("step", "eight", "spiral")
    sp, lp, so = ([d[r][k] for r in refs] for d, k in ((ke, "paper"), (kl, "paper"), (ke, "ours")))
    within = {r: abs(ke[r]["dev_pct"]) <= _CARRY_OVER_PCT for r in refs}
    text = (f"In the paper, SMC-PD's KE_max {_trend(sp)} from the step to the 8 curve and the spiral "
            f"({sp[0]:.2f} -> {sp[1]:.2f}, {sp[2]:.2f} J) while LQR-I's {_trend(lp)} "
            f"({lp[0]:.2f} -> {lp[1]:.2f}, {lp[2]:.2f} J); ours {_trend(so)} "
            f"({so[0]:.2f} -> {so[1]:.2f}, {so[2]:.2f} J) for SMC-PD. ")
    curves = [f"{_REF_TITLE[r]} {ke[r]['dev_pct']:+.1f} %" for r in ("eight", "spiral")]
    if within["step"] and not (within["eight"] and within["spiral"]):
        text += (f"The calibration on the step (within {_CARRY_OVER_PCT:g} % of the paper's KE_max) "
                 f"therefore does not carry over to the curves ({', '.join(curves)})")
        if _trend(sp) == "rises" and _trend(so) != "rises":
            text += ("; from what is printed we cannot tell why the paper's SMC-PD climbs with "
                     "more kinetic energy on the curves than on the step")
        return text + "."
    if all(within.values()):
        return text + (f"The calibration on the step carries over to the curves (every KE_max "
                       f"within {_CARRY_OVER_PCT:g} % of the paper's).")
    return text + (f"SMC-PD's KE_max is not within {_CARRY_OVER_PCT:g} % of the paper's on the step "
                   f"({ke['step']['dev_pct']:+.1f} %), so the calibration itself is off; the "
                   f"curves: {', '.join(curves)}.")


def _readings(data) -> str:
    rd = data["comparison"]["readings"]
    rows = []
    verdict = []
    for base in ("eight", "spiral"):
        for variant in (base, f"{base}-printed"):
            rec = rd[base].get(variant) or {}
            for ctrl in CONTROLLERS:
                r = rec.get(ctrl)
                if not r:
                    continue
                d = r["d_min"]
                rows.append([variant, "0.05 rad/s (flown)" if variant == base
                             else "2*pi*0.05 rad/s (printed)", CONTROLLER_LABELS[ctrl],
                             fmt(r["KE_max_J"]["ours"]), fmt(r["KE_max_J"]["paper"]),
                             fmt(r["t_PE_s"]["ours"]), fmt(r["t_PE_s"]["paper"]),
                             fmt(d["mean_abs_dev_m"]) if d else _NOT_RUN,
                             f"{d['worst_abs_dev_m']:.4f} ({d['worst_pair']})" if d else _NOT_RUN])
        m = rd[base].get("matches")
        if m:
            verdict.append(f"the paper's {_REF_TITLE[base]} numbers match **{m}** "
                           + ("(0.05 rad/s)" if m == base else "(Table 3 as printed)"))
    out = ["## Table 3 read two ways: 0.05 rad/s (flown) vs 2*pi*0.05 rad/s (printed)", "",
           "Table 3 prints the trig argument as 2*pi*0.05*t; the nominal curves are flown at "
           "0.05 rad/s. Both readings were flown with both controllers and compared with the "
           "paper's Table 4 and Tables 6-7:", ""]
    if rows:
        out.append(md_table(["run", "angular frequency", "controller", "KE_max ours [J]",
                             "KE_max paper [J]", "t_PE ours [s]", "t_PE paper [s]",
                             "mean abs d_min dev [m]", "worst d_min dev [m]"], rows))
        out.append("")
    if verdict:
        out.append("Judged on LQR-I (its gains come from the paper's Q and R, SMC-PD's are "
                   "calibrated), by the smallest |KE_max dev| + |t_PE dev| + mean |d_min dev|: "
                   + "; ".join(verdict) + ".")
    else:
        out.append("(Both readings are needed for the verdict; run without --only.)")
    return "\n".join(out)


def _distance_tables(data) -> str:
    out = ["## Tables 5-7: nominal and minimum distances (Eq. 34)", "",
           "Every pair, in metres. Deviations are ours - paper; % relative to the paper."]
    for ref, num in DISTANCE_TABLE_NUMBER.items():
        table = data["comparison"][f"table{num}"]
        if all(r["lqr-i"]["ours"] is None and r["smc-pd"]["ours"] is None for r in table.values()):
            out += ["", f"### Table {num} ({_REF_TITLE[ref]}): not run"]
            continue
        s = data["comparison"]["distance_summary"][ref]
        out += ["", f"### Table {num} ({_REF_TITLE[ref]})", ""]
        for ctrl in CONTROLLERS:
            if s.get(ctrl):
                c = s[ctrl]
                out.append(f"* {CONTROLLER_LABELS[ctrl]}: worst deviation "
                           f"{c['worst_abs_dev_m']:.4f} m ({c['worst_pair']}), mean "
                           f"{c['mean_abs_dev_m']:.4f} m, {c[N_WITHIN_KEY]}/{c['n_pairs']} "
                           f"reliable pairs within {DISTANCE_MATCH_TOL_M:g} m.")
        out.append("")
        rows = []
        for pair, r in table.items():
            rows.append([pair, fmt(r["d_nom"]["paper"], ".0f"), fmt(r["d_nom"]["ours"], ".4f")]
                        + _cells(r["lqr-i"], dev_spec=".5f") + _cells(r["smc-pd"], dev_spec=".5f"))
        out.append(md_table(["pair", "d_nom paper", "d_nom ours",
                             "LQR-I paper", "LQR-I ours", "LQR-I dev", "LQR-I dev %",
                             "SMC-PD paper", "SMC-PD ours", "SMC-PD dev", "SMC-PD dev %"], rows))
    return "\n".join(out)


def _table8(data) -> str:
    t8 = data["comparison"]["table8"]
    out = ["## Table 8: quadratic cost per drone, grouped by level", "",
           "Per drone (the mean over the drones of the group), for each term "
           "(from e = int e'Q_e e dt, from x = int x'Q_x x dt, from u = int u'R u dt) and the "
           "total. Deviations in %."]
    for ref in PAPER_REFERENCES:
        if all(t8[ref][c]["L"]["total"]["ours"] is None for c in CONTROLLERS):
            out += ["", f"### {_REF_TITLE[ref]}: not run"]
            continue
        rows = []
        for level in LEVEL_LABELS.values():
            for term, label in _TERMS.items():
                row = [level, label]
                for ctrl in CONTROLLERS:
                    c = _cells(t8[ref][ctrl][level][term], ".3E", ".1f")
                    row += [c[0], c[1], c[3]]
                rows.append(row)
        out += ["", f"### {_REF_TITLE[ref]}", "",
                md_table(["drones", "term", "LQR-I paper", "LQR-I ours", "LQR-I dev %",
                          "SMC-PD paper", "SMC-PD ours", "SMC-PD dev %"], rows)]
    tot = data["comparison"]["table8_totals"]
    rows = []
    for ref in PAPER_REFERENCES:
        for ctrl in CONTROLLERS:
            rec = tot[ref][ctrl]
            if rec["ours"] is not None:
                rows.append([_REF_TITLE[ref], CONTROLLER_LABELS[ctrl]] + _cells(rec, ".3E", ".1f"))
    if rows:
        out += ["", "Swarm totals quoted in Sec. VI's text (sum over the ten drones):", "",
                md_table(["reference", "controller", "paper", "ours", "deviation", "deviation %"],
                         rows)]
    agree = _table8_agreement(t8)
    if agree:
        out += ["", agree]
    out += ["", _table8_from_e(t8)]
    return "\n".join(out)


def _worst_pct(t8: dict, ctrl: str, terms: Sequence[str], levels=None) -> tuple[float, str] | None:
    """Largest |dev %| of the reliable Table 8 entries of ``terms`` (and ``levels``) of a controller,
    with where it is (``"spiral L from x"``); None when none was run."""
    worst = None
    for ref in PAPER_REFERENCES:
        for level in (levels or LEVEL_LABELS.values()):
            for term in terms:
                rec = t8[ref][ctrl][level][term]
                if rec["dev_pct"] is None or rec.get("unreliable"):
                    continue
                if worst is None or abs(rec["dev_pct"]) > abs(worst[0]):
                    worst = (rec["dev_pct"], f"{_REF_TITLE[ref]}, {level}, {_TERMS[term]}")
    return worst


def _table8_agreement(t8: dict) -> str:
    """How closely the from-x / from-u terms agree, per controller (computed)."""
    parts, close = [], []
    for ctrl in CONTROLLERS:
        w = _worst_pct(t8, ctrl, ("from_x", "from_u"))
        if w is None:
            continue
        close.append(abs(w[0]) <= _CLOSE_PCT)
        parts.append(f"{CONTROLLER_LABELS[ctrl]} worst {w[0]:+.1f} % ({w[1]})")
    if not parts:
        return ""
    if all(close):
        verdict = f"agree within {_CLOSE_PCT:g} % for every controller run"
    elif any(close):
        verdict = f"agree within {_CLOSE_PCT:g} % for one controller only"
    else:
        verdict = f"do not agree within {_CLOSE_PCT:g} %"
    return (f"The from-x and from-u terms (reliable entries) {verdict}: {'; '.join(parts)}. They are "
            "dominated by flying at z = 10 m and by the hover thrust; from-e reflects the "
            "transient, and the SMC-PD costs depend on our calibrated SMC-PD (above).")


def _table8_from_e(t8: dict) -> str:
    """Whether LQR-I's L from-e, against the prefiltered reference, fits the paper (computed)."""
    text = ("**from e** is the error each controller integrates: for LQR-I's leader, against its "
            "prefiltered z reference 1/(0.57 s + 1) (`aux[\"r_z\"]`)")
    devs = [(ref, t8[ref]["lqr-i"]["L"]["from_e"]["dev_pct"]) for ref in PAPER_REFERENCES
            if t8[ref]["lqr-i"]["L"]["from_e"]["dev_pct"] is not None]
    if devs:
        fits = all(abs(d) <= _FIT_PCT for _, d in devs)
        text += ((", which the paper's L entries fit" if fits else
                  ", which the paper's L entries do not fit")
                 + " (LQR-I L from e: " + ", ".join(f"{_REF_TITLE[r]} {d:+.1f} %" for r, d in devs)
                 + f"; fit means within {_FIT_PCT:g} %)")
    w = _worst_pct(t8, "smc-pd", ("from_e",), ("L",))
    smc = (f" (worst reliable SMC-PD L from-e deviation {w[0]:+.1f} %, {w[1]})" if w else "")
    return text + ". SMC-PD has no prefilter; its L row is not explained this way" + smc + "."


def _level_summary(rob: dict) -> dict[int, dict]:
    out: dict[int, dict] = {}
    for rec in rob["per_drone"].values():
        lv = out.setdefault(rec["level"], {"n": 0, "worst_pct": 0.0, "steady": [], "deficit": [],
                                           "drop": [], "overshoot": []})
        lv["n"] += 1
        lv["worst_pct"] = max(lv["worst_pct"], abs(rec["final_error_pct"]))
        lv["steady"].append(rec["steady_error_m"])
        lv["overshoot"].append(rec["overshoot_m"])
        if rec.get("deficit_vs_nominal_m") is not None:
            lv["deficit"].append(rec["deficit_vs_nominal_m"])
        if rec.get("drop_after_onset_m") is not None:
            lv["drop"].append(rec["drop_after_onset_m"])
    return dict(sorted(out.items()))


def _robustness(data) -> str:
    out = ["## Robustness cases (Sec. VI-A and VI-B), step reference", "",
           "The plant changes, the controllers keep the nominal model: *mass-mismatch* (Eq. 35: "
           "0.9, 1.0, 1.1, 1.2 kg on levels 1-4), *thrust-gain* (Eq. 36: T_real = K T with "
           "K = 0.9, 0.8, 0.7, 0.6), *disturbance* (T_real = T - 1 N from t = 15, 20, 25, 30 s "
           "on levels 1-4, 40 s run). Per level: worst final altitude error (last sample, % of the "
           "setpoint), mean steady error z - z_s over the last second, largest overshoot above "
           "the setpoint, largest deficit below the same controller's nominal trajectory "
           "(undershoot w.r.t. the nominal case) and, for the disturbance, the largest fall "
           "below the setpoint after the thrust step."]
    any_case = False
    for case in ROBUSTNESS_CASES:
        runs = {c: _run(data, run_name(c, ROBUSTNESS_REFERENCE, case)) for c in CONTROLLERS}
        runs = {c: r for c, r in runs.items() if r and r.get("robustness")}
        if not runs:
            continue
        any_case = True
        rows = []
        for ctrl, r in runs.items():
            for lv, s in _level_summary(r["robustness"]).items():
                mean = lambda v: sum(v) / len(v) if v else None  # noqa: E731
                rows.append([CONTROLLER_LABELS[ctrl], lv, s["n"], f"{s['worst_pct']:.4f}",
                             fmt(mean(s["steady"]), "+.4f"), fmt(max(s["overshoot"]), ".4f"),
                             fmt(max(s["deficit"]) if s["deficit"] else None, ".4f"),
                             fmt(max(s["drop"]) if s["drop"] else None, ".4f")])
        out += ["", f"### {case}", "",
                md_table(["controller", "level", "drones", "worst final error [%]",
                          "steady error [m]", "overshoot [m]", "deficit vs nominal [m]",
                          "drop after onset [m]"], rows), ""]
        out.append(_case_text(case, runs))
    if not any_case:
        out += ["", "(No robustness case was run.)"]
    return "\n".join(out)


def _case_text(case: str, runs: dict) -> str:
    parts = []
    lqr, smc = runs.get("lqr-i"), runs.get("smc-pd")
    if lqr:
        rob = lqr["robustness"]
        worst = max(abs(r["final_error_pct"]) for r in rob["per_drone"].values())
        removed = rob["all_within_2pct"] and worst <= _RETURN_PCT
        parts.append(f"LQR-I: every drone ends within {worst:.4f} % of its altitude setpoint "
                     f"({'meets' if rob['all_within_2pct'] else 'FAILS'} the "
                     f"{ROBUSTNESS_TOL_PCT:g} % criterion); "
                     + ("its integral action removes the altitude error (every drone within "
                        f"{_RETURN_PCT:g} %), as the paper says (\"very much insensitive\")."
                        if removed else
                        f"its integral action does not remove the altitude error (some drone ends "
                        f"more than {_RETURN_PCT:g} % off), unlike the paper's \"very much "
                        "insensitive\"."))
    if smc:
        lv = _level_summary(smc["robustness"])
        steady = {k: sum(v["steady"]) / len(v["steady"]) for k, v in lv.items()}
        st = ", ".join(f"level {k}: {v * 1000:+.1f} mm" for k, v in steady.items())
        if case in ("mass-mismatch", "thrust-gain"):
            deficits = {k: max(v["deficit"]) for k, v in lv.items() if v["deficit"]}
            if deficits:
                und = all(d > _UNDERSHOOT_M for d in deficits.values())
                undershoot_text = ('an undershoot on every level, as in the paper' if und else
                                   'not an undershoot on every level (threshold 1 cm), unlike the paper')
                dtxt = ", ".join(f"level {k}: {d:.3f} m" for k, d in deficits.items())
                parts.append(f"SMC-PD: the paper (Sec. VI-A, Figs. 11(c)/12(c)) reports z undershoots "
                             f"on every level compared with the nominal case; ours stays below the "
                             f"nominal trajectory by at most {dtxt} "
                             f"({undershoot_text}).")
            mags = [abs(steady[k]) for k in sorted(steady)]
            grows = all(b >= a for a, b in zip(mags, mags[1:]))
            small = max(mags) < _SMALL_ERROR_M
            parts.append(f"The paper reports steady altitude errors that may grow with the mass; "
                         f"our steady errors are {st} ("
                         + ("growing with the level, i.e. with the mass or thrust loss"
                            if grows else "not monotonic in the level")
                         + ("; all below 1 cm: the paper quotes no number and its figures are not in "
                            "the text, so only the sign and the trend can be compared"
                            if small else "") + ").")
        else:
            drops = {k: max(v["drop"]) for k, v in lv.items() if v["drop"]}
            dtxt = ", ".join(f"level {k}: {d:.3f} m" for k, d in drops.items())
            parts.append(f"SMC-PD: the paper (Sec. VI-B) says both controllers reject the "
                         f"-1 N thrust step, LQR-I removing the altitude error and SMC-PD "
                         f"responding faster but keeping an error. Ours: largest fall after the "
                         f"step {dtxt}; steady errors {st}.")
        if lqr:
            ld = _level_summary(lqr["robustness"])
            if case == "disturbance":
                ldrops = {k: max(v["drop"]) for k, v in ld.items() if v["drop"]}
                parts.append("LQR-I's largest fall after the step: "
                             + ", ".join(f"level {k}: {d:.3f} m" for k, d in ldrops.items()) + ".")
                common = sorted(set(ldrops) & set(drops))
                if common:
                    smaller = [k for k in common if drops[k] < ldrops[k]]
                    lsteady = {k: abs(sum(v["steady"]) / len(v["steady"])) for k, v in ld.items()}
                    keeps = [k for k in common if abs(steady[k]) > lsteady.get(k, 0.0)]
                    fall = ("on every level" if len(smaller) == len(common) else
                            "on no level" if not smaller else
                            "on levels " + ", ".join(map(str, smaller)) + " only")
                    kept = ("on every level" if len(keeps) == len(common) else
                            "on no level" if not keeps else
                            "on levels " + ", ".join(map(str, keeps)) + " only")
                    parts.append(f"SMC-PD falls less than LQR-I {fall} and keeps a larger "
                                 f"steady error than LQR-I {kept}.")
    return "\n".join(f"* {p}" for p in parts)


def _smc_studies(data) -> str:
    out = ["## SMC-PD: step convergence and the calibration study", ""]
    rows = []
    tolerance_s = None
    for name, run in data["runs"].items():
        c = run.get("convergence")
        if c:
            tolerance_s = c["tolerance_s"]
            rows.append([name, f"{c['substeps']} -> {c['substeps_doubled']}", fmt(c["t_PE_s"]),
                         fmt(c["t_PE_doubled_s"]), fmt(c["delta_t_PE_s"], ".5f", sign=True),
                         fmt(c["delta_KE_max_J"], ".5f", sign=True),
                         fmt(c["max_delta_d_min_m"], ".5f"),
                         "yes" if c["converged"] else "**no**"])
    if rows:
        out += ["Every SMC-PD nominal run is repeated with the integration step halved (substeps doubled); "
                f"its figures count only if t_PE moves by less than {tolerance_s:g} s:", "",
                md_table(["run", "substeps", "t_PE [s]", "t_PE halved step [s]", "change [s]",
                          "KE_max change [J]", "max d_min change [m]", "converged"], rows), ""]
    st = data["smc_study"]
    if not st["requested"]:
        out.append("The calibration study was not requested (`--only` without `smc-study`).")
    elif not st["available"]:
        out.append(f"**{st.get('message', 'study not available')}.**")
    else:
        t4 = data["comparison"]["table4"]["step"]
        out += ["The readings of Sec. IV-A / Appendix A tried (module `hiform.paper.smc_study`), "
                "each on the step reference against Table 4's step row (KE_max "
                f"{t4[table4_key('smc-pd', 'KE_max_J')]['paper']:.4f} J, t_PE "
                f"{t4[table4_key('smc-pd', 't_PE_s')]['paper']:.4f} s) and Table 5's SMC column "
                "(deviations without the unreliable pairs). "
                f"The default SMC-PD is reading `{st.get('default_reading')}`.", ""]
        rows = []
        desc = {r["label"]: r.get("description", "") for r in st.get("readings", [])}
        for r in st["rows"]:
            rows.append([f"`{r.get('label')}`" + (" (default)" if r.get("label") == st.get("default_reading") else ""),
                         desc.get(r.get("label"), ""), r.get("status", ""),
                         fmt(r.get("KE_max_J"), ".2f"), fmt(r.get("t_PE_s"), ".3f"),
                         fmt(r.get("d_min_worst_dev_m"), ".3f")
                         + (f" ({r['worst_pair']})" if r.get("worst_pair") else ""),
                         fmt(r.get("d_min_mean_dev_m"), ".3f"),
                         fmt(r.get("converged"))])
        out.append(md_table(["reading", "description", "status", "KE_max [J]", "t_PE [s]",
                             "worst d_min dev [m]", "mean d_min dev [m]", "converged"], rows))
        ok = [r for r in st["rows"] if r.get("d_min_mean_dev_m") is not None]
        if ok:
            out += ["", _study_verdict(data, ok)]
    return "\n".join(out)


def _study_verdict(data, ok: list[dict]) -> str:
    """Whether a reading reproduces Table 5's SMC column, and what the fast-climbing ones do."""
    best = min(ok, key=lambda r: r["d_min_mean_dev_m"])
    good = [r for r in ok if r.get("d_min_worst_dev_m") is not None
            and r["d_min_worst_dev_m"] <= DISTANCE_MATCH_TOL_M]
    if good:
        text = (f"{len(good)} reading(s) reproduce Table 5's SMC column (every reliable pair within "
                f"{DISTANCE_MATCH_TOL_M:g} m): " + ", ".join(f"`{r['label']}`" for r in good) + ".")
    else:
        text = (f"No reading reproduces Table 5's SMC column (every reliable pair within "
                f"{DISTANCE_MATCH_TOL_M:g} m): the best mean deviation is "
                f"{best['d_min_mean_dev_m']:.3f} m (`{best['label']}`), the smallest worst "
                f"deviation {min(r['d_min_worst_dev_m'] for r in ok):.3f} m.")
    paper_tpe = data["comparison"]["table4"]["step"][table4_key("smc-pd", "t_PE_s")]["paper"]
    fast = [r for r in ok if r.get("t_PE_s") is not None
            and abs(r["t_PE_s"] - paper_tpe) <= _TPE_CLOSE_S]
    if fast:
        deep = [r for r in fast if r.get("worst_pair")
                and (lambda a, b: a == "L" and (_level_of(b) or 0) >= 3)(*r["worst_pair"].split("-"))]
        text += (f" Of the {len(fast)} readings whose t_PE lies within {_TPE_CLOSE_S:g} s of the "
                 f"paper's, {len(deep)} have their worst pair between L and a level-3/4 follower")
        t5 = data["comparison"]["table5"]
        lpairs = [p for p, r in t5.items() if p.startswith("L-") and (_level_of(p[2:]) or 0) >= 3
                  and r["smc-pd"]["dev"] is not None and not r["smc-pd"].get("unreliable")]
        if lpairs:
            closer = [p for p in lpairs if t5[p]["smc-pd"]["dev"] < 0]
            text += (f"; with the default reading, {len(closer)} of the {len(lpairs)} L-to-level-3/4 "
                     "pairs come closer than the paper reports")
        text += "."
    if not good:
        text += (" The x/y loops, or their coupling with the tilt during the climb, probably "
                 "differ from what is printed.")
    return text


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

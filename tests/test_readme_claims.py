"""README's and the user guide's claims about the reproduction, each held at the precision they
print it with.

One reproduction of the runs the claims are about; every assertion reads the metrics.json that
README describes, formats the figure as README prints it and compares the text (and checks that
README still prints that text, so that the two cannot drift apart).
"""

import json
from pathlib import Path

import pytest

from hiform.paper.reproduce import reproduce

ROOT = Path(__file__).resolve().parents[1]
# README and the user guide it points to (docs/guide/reproduction.md holds the figures in full);
# both wrap lines: compare with the whitespace collapsed
README_FLAT = " ".join(" ".join(f.read_text() for f in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))])
                       .split())

RUNS = ["lqr-i/step", "lqr-i/eight", "lqr-i/spiral", "lqr-i/eight-printed", "lqr-i/spiral-printed",
        "smc-pd/step", "smc-pd/eight", "smc-pd/spiral",
        "lqr-i/step/mass-mismatch", "lqr-i/step/thrust-gain", "lqr-i/step/disturbance",
        "smc-pd/step/mass-mismatch", "smc-pd/step/thrust-gain", "smc-pd/step/disturbance"]


def said(text: str) -> None:
    """README or the docs print ``text`` (whitespace aside)."""
    assert " ".join(text.split()) in README_FLAT, f"neither README nor the docs say {text!r} any more"


def at_most(value: float, printed: str) -> bool:
    """``value`` (an absolute deviation) rounds, at the printed figure's precision, to at most it."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return round(abs(value), decimals) <= float(printed)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    reproduce(out, only=RUNS, animation=False)
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("reference,label,ke,t_pe", [("step", "step", "40.3160", "7.6156"),
                                                     ("eight", "8 curve", "39.2648", "7.6346"),
                                                     ("spiral", "spiral", "39.2142", "7.6321")])
def test_table4_lqr_rows_as_printed(data, reference, label, ke, t_pe):
    row = data["comparison"]["table4"][reference]
    ours_ke, ours_t = row["KE_max_lqr_int_J"]["ours"], row["t_PE_lqr_int_s"]["ours"]
    assert (f"{ours_ke:.4f}", f"{ours_t:.4f}") == (ke, t_pe)
    paper = f"paper {row['KE_max_lqr_int_J']['paper']:.4f} / {row['t_PE_lqr_int_s']['paper']:.4f}"
    said(f"{label} {ke} J / {t_pe} s, {paper}" if reference == "step" else f"{label} {ke} / {t_pe}, {paper}")


def test_table4_lqr_deviations_within_the_printed_bounds(data):
    said("Table 4's rows within 0.0008 J and 0.00003 s")
    rows = [data["comparison"]["table4"][r] for r in ("step", "eight", "spiral")]
    assert all(at_most(r["KE_max_lqr_int_J"]["dev"], "0.0008") for r in rows)
    assert all(at_most(r["t_PE_lqr_int_s"]["dev"], "0.00003") for r in rows)


@pytest.mark.parametrize("reference,printed", [("step", "0.00006"), ("eight", "0.00005"), ("spiral", "0.00012")])
def test_lqr_distances_on_every_reliable_pair_as_printed(data, reference, printed):
    said("Tables 5-7 within 0.00006, 0.00005 and 0.00012 m on every reliable pair")
    s = data["comparison"]["distance_summary"][reference]["lqr-i"]
    assert s["n_pairs"] >= 40 and at_most(s["worst_abs_dev_m"], printed), s


def test_table8_lqr_as_printed(data):
    said("Table 8 is within 0.4 % everywhere, the swarm totals within 0.1 %")
    devs = [term["dev_pct"] for ref in ("step", "eight", "spiral")
            for group in data["comparison"]["table8"][ref]["lqr-i"].values()
            for term in group.values() if not term["unreliable"] and term["ours"] is not None]
    assert len(devs) >= 36 and all(at_most(d, "0.4") for d in devs)
    totals = [data["comparison"]["table8_totals"][ref]["lqr-i"]["dev_pct"] for ref in ("step", "eight", "spiral")]
    assert all(at_most(d, "0.1") for d in totals)


@pytest.mark.parametrize("reference,ke,t_pe", [("step", "54.05", "4.020"), ("eight", "45.6", "4.03"),
                                               ("spiral", "44.5", "4.03")])
def test_smc_rows_as_printed(data, reference, ke, t_pe):
    row = data["comparison"]["table4"][reference]
    ke_dec, t_dec = len(ke.split(".")[1]), len(t_pe.split(".")[1])
    assert f"{row['KE_max_smc_pd_J']['ours']:.{ke_dec}f}" == ke
    assert f"{row['t_PE_smc_pd_s']['ours']:.{t_dec}f}" == t_pe
    paper = f"{row['KE_max_smc_pd_J']['paper']:.{ke_dec}f} / {row['t_PE_smc_pd_s']['paper']:.{t_dec}f}"
    label = {"step": "step row", "eight": "8 curve", "spiral": "spiral"}[reference]
    said(f"{label} {ke} J / {t_pe} s (paper {paper})")


@pytest.mark.parametrize("reference,table,mean,worst,pair", [
    ("step", "Table 5's SMC column off by", "0.10", "0.40", "L-f8"),
    ("eight", "Table 6", "0.018", "0.12", None),
    ("spiral", "Table 7", "0.0003", "0.0008", None)])
def test_smc_distances_as_printed(data, reference, table, mean, worst, pair):
    s = data["comparison"]["distance_summary"][reference]["smc-pd"]
    assert f"{s['mean_abs_dev_m']:.{len(mean.split('.')[1])}f}" == mean
    assert f"{s['worst_abs_dev_m']:.{len(worst.split('.')[1])}f}" == worst
    if pair is not None:
        assert s["worst_pair"] == pair
        said(f"{table} {mean} m on average (worst {worst} m, {pair})")
    else:
        said(f"{table} {mean} m (worst {worst} m)")


def test_halving_the_smc_step_as_printed(data):
    said("Halving the integration step moves t_PE by about 5e-6 s (4.7e-6 s on the step)")
    conv = data["runs"]["smc-pd/step"]["convergence"]
    assert conv["converged"] and f"{abs(conv['delta_t_PE_s']):.1e}" == "4.7e-06"


@pytest.mark.parametrize("controller,printed", [("lqr-i", "0.00002"), ("smc-pd", "0.009")])
def test_robustness_cases_end_at_their_setpoints_as_printed(data, controller, printed):
    worst = max(abs(d["final_error_pct"]) for case in ("mass-mismatch", "thrust-gain", "disturbance")
                for d in data["runs"][f"{controller}/step/{case}"]["robustness"]["per_drone"].values())
    assert all(data["runs"][f"{controller}/step/{c}"]["robustness"]["all_within_2pct"]
               for c in ("mass-mismatch", "thrust-gain", "disturbance"))
    if controller == "lqr-i":
        said("every drone ends within 0.00002 % of its altitude setpoint")
        assert at_most(worst, printed)
    else:
        said("every drone ends within 0.01 % of its altitude setpoint (0.009 % at worst)")
        assert f"{worst:.3f}" == printed


@pytest.mark.parametrize("run,ke,t_pe", [("lqr-i/eight-printed", "40.16", "7.558"),
                                         ("lqr-i/spiral-printed", "57.81", "7.706")])
def test_table3_as_printed(data, run, ke, t_pe):
    said("Table 3 as printed gives 40.16 J / 7.558 s (8 curve) and 57.81 J / 7.706 s (spiral)")
    m = data["runs"][run]["metrics"]
    assert (f"{m['KE_max_J']:.2f}", f"{m['t_PE_s']:.3f}") == (ke, t_pe)


def test_every_reproduced_run_ends_settled(data):
    # README / report: the paper's runs end settled (their outcome, hiform.outcome)
    assert all(run["metrics"]["settled"] for run in data["runs"].values()), [
        (name, run["metrics"]["unsettled_reason"]) for name, run in data["runs"].items()]
    assert all(run.get("outcome", "settled") == "settled" for run in data["runs"].values())


def test_the_spiral_comes_within_the_safety_distance_as_printed(data):
    said("the paper's own spiral comes within 3.3 cm with LQR-I: its Table 7 prints 0.0327 m for f7-f9")
    sep = data["runs"]["lqr-i/spiral"]["metrics"]["min_separation_m"]
    assert sep["pair"] == "f7-f9" and f"{sep['distance_m'] * 100:.1f}" == "3.3"

"""README's claims about the reproduction, each held within its printed precision.

One reproduction of the runs the claims are about (LQR-I on the three curves as flown, SMC-PD's
step, and the six robustness runs); every assertion reads the metrics.json that README describes.
"""

import json

import pytest

from hiform.paper.reproduce import reproduce

RUNS = ["lqr-i/step", "lqr-i/eight", "lqr-i/spiral", "smc-pd/step",
        "lqr-i/step/mass-mismatch", "lqr-i/step/thrust-gain", "lqr-i/step/disturbance",
        "smc-pd/step/mass-mismatch", "smc-pd/step/thrust-gain", "smc-pd/step/disturbance"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    reproduce(out, only=RUNS, animation=False)
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("reference", ["step", "eight", "spiral"])
def test_table4_lqr_rows_within_a_thousandth(data, reference):
    # README: "Table 4's rows within 0.0008 J and 0.00003 s".
    row = data["comparison"]["table4"][reference]
    for key in ("KE_max_lqr_int_J", "t_PE_lqr_int_s"):
        assert abs(row[key]["dev"]) < 0.001, (reference, key, row[key])


@pytest.mark.parametrize("table,reference,tol_m", [("table5", "step", 0.0001),
                                                    ("table6", "eight", 0.0001),
                                                    ("table7", "spiral", 0.0005)])
def test_lqr_distances_on_every_reliable_pair(data, table, reference, tol_m):
    # README: Tables 5-7 within 0.00006, 0.00005 and 0.00012 m on every reliable pair.
    entries = [(pair, e["lqr-i"]) for pair, e in data["comparison"][table].items()
               if e["lqr-i"]["ours"] is not None and not e["lqr-i"]["unreliable"]]
    assert len(entries) >= 40
    worst = max(entries, key=lambda pe: abs(pe[1]["dev"]))
    assert abs(worst[1]["dev"]) < tol_m, worst


def test_table8_lqr_within_half_a_percent(data):
    # README: "Table 8 is within 0.4 % everywhere, the swarm totals within 0.1 %".
    devs = [term["dev_pct"] for ref in ("step", "eight", "spiral")
            for group in data["comparison"]["table8"][ref]["lqr-i"].values()
            for term in group.values() if not term["unreliable"] and term["ours"] is not None]
    assert len(devs) >= 36 and max(abs(d) for d in devs) < 0.5
    totals = [data["comparison"]["table8_totals"][ref]["lqr-i"]["dev_pct"] for ref in ("step", "eight", "spiral")]
    assert max(abs(d) for d in totals) < 0.1


def test_smc_step_row_of_the_calibrated_default(data):
    # README: step row 54.05 J / 4.020 s (paper 54.06 / 4.020).
    row = data["comparison"]["table4"]["step"]
    assert abs(row["KE_max_smc_pd_J"]["dev"]) < 0.02 and abs(row["t_PE_smc_pd_s"]["dev"]) < 0.005


def test_halving_the_smc_step_is_converged(data):
    # README: "Halving the integration step moves t_PE by about 5e-6 s".
    conv = data["runs"]["smc-pd/step"]["convergence"]
    assert conv["converged"] and abs(conv["delta_t_PE_s"]) < 1e-5


@pytest.mark.parametrize("controller,worst_pct", [("lqr-i", 0.00002), ("smc-pd", 0.01)])
@pytest.mark.parametrize("case", ["mass-mismatch", "thrust-gain", "disturbance"])
def test_robustness_cases_end_at_their_setpoints(data, controller, case, worst_pct):
    # README: LQR-I ends within 0.00002 % of its altitude setpoints, SMC-PD within 0.01 %.
    rob = data["runs"][f"{controller}/step/{case}"]["robustness"]
    assert rob["all_within_2pct"]
    assert max(abs(d["final_error_pct"]) for d in rob["per_drone"].values()) < worst_pct


def test_every_reproduced_run_ends_settled(data):
    # README / report: the paper's runs end settled (metrics.settling).
    assert all(run["metrics"]["settled"] for run in data["runs"].values()), [
        (name, run["metrics"]["unsettled_reason"]) for name, run in data["runs"].items()]


def test_the_spiral_comes_within_the_safety_distance(data):
    # README: "the paper's own spiral comes within 3.3 cm with LQR-I" (Table 7 prints 0.0327 m).
    sep = data["runs"]["lqr-i/spiral"]["metrics"]["min_separation_m"]
    assert sep["pair"] == "f7-f9" and 0.032 < sep["distance_m"] < 0.034

"""The paper reproduction: run selection, the files written, the JSON schema, Table 4's LQR-I row."""

import json

import pytest

from hiform.cli import main
from hiform.errors import ConfigError
from hiform.paper import published
from hiform.paper.reproduce import RUNS, STUDY_NAME, reproduce, resolve_only, run_names

# The top-level keys of metrics.json documented in the README ("The paper reproduction").
SCHEMA_KEYS = {"schema_version", "hiform_version", "created_utc", "python", "command", "runs",
               "smc_study", "smc_calibration", "job_wall_time_s", "comparison", "checks", "figures",
               "total_wall_time_s"}
RUN_KEYS = {"controller", "reference", "case", "status", "message", "settings", "metrics"}
METRIC_KEYS = {"KE_max_J", "t_PE_s", "d_min_m", "d_nom_m", "min_separation_m",
               "final_position_m", "mean_error_m", "level_error_m", "cost", "pe_stepinfo"}
COMPARISON_KEYS = {"table4", "table5", "table6", "table7", "distance_summary", "table8",
                   "table8_totals", "readings"}


@pytest.fixture(scope="module")
def lqr_step_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    path = reproduce(out, only=["lqr-i/step"], jobs=1, animation=False)
    return out, path


def test_run_names_cover_every_controller_reference_and_case():
    names = run_names()
    for name in ("lqr-i/step", "smc-pd/eight", "lqr-i/step/mass-mismatch", "smc-pd/eight-printed",
                 "smc-pd/step/disturbance", STUDY_NAME):
        assert name in names
    assert len(RUNS) == 2 * 5 + 2 * 3


def test_unknown_name_is_a_config_error_listing_the_valid_names():
    with pytest.raises(ConfigError, match="bogus.*valid: .*lqr-i/step"):
        resolve_only(["lqr-i/step", "bogus"])
    assert resolve_only(["smc-study"]) == ([], True)
    assert resolve_only(None)[1] is True


def test_cli_reproduce_bogus_exits_2_with_one_line(capsys, tmp_path):
    assert main(["reproduce", "--only", "bogus", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bogus" in err and "lqr-i/step" in err


def test_writes_report_json_and_figures(lqr_step_report):
    out, path = lqr_step_report
    assert path == out / "report.md" and path.stat().st_size > 0
    data = json.loads((out / "metrics.json").read_text())
    assert SCHEMA_KEYS <= set(data)
    assert set(data["runs"]) == {"lqr-i/step"}
    run = data["runs"]["lqr-i/step"]
    assert RUN_KEYS <= set(run) and METRIC_KEYS <= set(run["metrics"])
    assert run["settings"]["hiform_version"] == data["hiform_version"]
    assert COMPARISON_KEYS <= set(data["comparison"])
    for name in ("fig07_tracking_3d_step.png", "fig08_mean_error.png", "fig09_step_controls.png",
                 "fig09_step_positions.png", "fig10_energy.png"):
        assert (out / "figures" / name).stat().st_size > 1000
        assert f"figures/{name}" in path.read_text()
    assert data["smc_study"]["requested"] is False
    assert data["smc_calibration"] == {"requested": False, "available": False, "readings": []}


def test_lqr_step_table4_row_matches_the_paper(lqr_step_report):
    """Reproduction test: Table 4's LQR-I step entries within 0.001 J and 0.001 s."""
    out, path = lqr_step_report
    data = json.loads((out / "metrics.json").read_text())
    t4 = data["comparison"]["table4"]["step"]
    pub = published.table4("step")
    assert t4["KE_max_lqr_int_J"]["ours"] == pytest.approx(pub["KE_max_lqr_int_J"], abs=1e-3)
    assert t4["t_PE_lqr_int_s"]["ours"] == pytest.approx(pub["t_PE_lqr_int_s"], abs=1e-3)
    text = path.read_text()
    ours = t4["KE_max_lqr_int_J"]["ours"]
    assert f"| step change | KE_max LQR-I [J] | 40.3168 | {ours:.4f} |" in text
    assert all(c["passed"] for c in data["checks"])


def test_lqr_step_distances_match_table5(lqr_step_report):
    out, _ = lqr_step_report
    data = json.loads((out / "metrics.json").read_text())
    s = data["comparison"]["distance_summary"]["step"]["lqr-i"]
    assert s["worst_abs_dev_m"] <= 5e-4 and s["n_unreliable"] == 2
    assert data["comparison"]["table5"]["f4-f8"]["lqr-i"]["unreliable"] is True



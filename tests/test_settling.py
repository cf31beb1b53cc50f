"""A run that ends before it settles has no settling time and says so (API, --json, summary)."""

import json
import math
import warnings

import pytest

from hiform import metrics, simulate
from hiform.cases import get_case
from hiform.cli import main
from hiform.errors import HiformWarning
from hiform.formation import generate_formation
from hiform.references import get_reference
from hiform.simulation import SECONDS_PER_EXTRA_LEVEL, default_duration_s


def test_a_run_cut_off_mid_climb_has_no_settling_time():
    res = simulate(controller="lqr-i", reference="step", duration_s=0.5)
    # stepinfo on data takes the last sample as the final value: it "settles" just before the end.
    assert 0.45 < metrics.t_pe(res, require_settled=False) < 0.5
    assert math.isnan(metrics.t_pe(res))
    verdict = metrics.settling(res)
    assert not verdict.settled and not verdict.pe_settled
    assert "potential energy" in verdict.reason and "1.00 s" in verdict.reason


@pytest.mark.parametrize("controller", ["lqr-i", "smc-pd"])
def test_the_paper_step_ends_settled(controller):
    res = simulate(controller=controller, reference="step")
    verdict = metrics.settling(res)
    assert verdict.settled and verdict.reason is None and verdict.tracking_checked
    # The largest change of a tracking error over the last 5 s: 0.028 m (LQR-I, f8).
    assert verdict.max_error_change_m < 0.03
    assert metrics.t_pe(res) == metrics.t_pe(res, require_settled=False)


def test_a_moving_reference_checks_the_energy_only():
    res = simulate(controller="lqr-i", reference="eight", duration_s=40.0)
    verdict = metrics.settling(res)
    assert verdict.settled and not verdict.tracking_checked and math.isnan(verdict.max_error_change_m)


def test_a_deep_vee_flies_longer_by_default_and_settles():
    vee = generate_formation("vee", 30)
    assert vee.depth == 16
    assert default_duration_s(get_reference("step"), get_case("nominal"), vee.depth) == 85.0
    assert default_duration_s(get_reference("step"), get_case("nominal"), 4) == 25.0
    assert SECONDS_PER_EXTRA_LEVEL == 5.0
    short = metrics.settling(simulate(vee, "lqr-i", "step", 25.0))
    assert not short.settled and short.pe_settled
    assert "still moving" in short.reason and short.max_error_change_m > 1.0
    long = simulate(vee, "lqr-i", "step")
    assert long.settings["duration_s"] == 85.0
    assert metrics.settling(long).settled


def test_json_and_summary_say_unsettled(capsys):
    assert main(["run", "--duration", "0.5", "--json"]) == 3  # unsettled
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["t_PE_s"] is None and out["settled"] is False and "band" in out["unsettled_reason"]
    assert "hiform: unsettled: the potential energy" in captured.err
    assert main(["run", "--duration", "0.5"]) == 3  # unsettled
    summary = capsys.readouterr().out
    assert "t_PE = n/a (the potential energy left its 2 % band" in summary and "ENDED UNSETTLED" in summary
    assert main(["run", "--duration", "25", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["settled"] is True and out["unsettled_reason"] is None
    assert out["t_PE_s"] == metrics.t_pe(simulate(controller="lqr-i", reference="step", duration_s=25.0))


def test_a_coarse_output_step_is_warned_about(capsys):
    with pytest.warns(HiformWarning, match="coarse"):
        simulate(controller="lqr-i", duration_s=5.0, dt_s=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", HiformWarning)
        simulate(controller="lqr-i", duration_s=1.0, dt_s=0.01)
    assert main(["run", "--dt", "10", "--json"]) == 3  # unsettled
    err = capsys.readouterr().err
    assert "hiform: warning: dt_s = 10 s is coarse" in err



def test_a_duration_off_the_output_grid_is_warned_about():
    with pytest.warns(HiformWarning, match="not a multiple of dt_s = 0.03 s: the run ends at 0.99 s"):
        res = simulate(controller="lqr-i", duration_s=1.0, dt_s=0.03)
    assert abs(res.t[-1] - 0.99) < 1e-12


def test_summary_marks_a_settled_energy_in_an_unsettled_run_and_close_pairs(tmp_path, capsys):
    from hiform.formation import save_formation

    path = tmp_path / "vee.toml"
    save_formation(generate_formation("vee", 30), path)
    assert main(["run", "--formation", str(path), "--duration", "25"]) == 3  # unsettled
    out = capsys.readouterr().out
    assert "(the energy settled; the run did not, see below)" in out and "ENDED UNSETTLED" in out
    assert main(["run", "--reference", "spiral", "--duration", "200"]) == 0
    out = capsys.readouterr().out
    assert "BELOW the paper's 0.5 m safety distance" in out


def test_a_formation_that_stops_short_of_its_altitude_has_not_settled():
    """Criterion 3: constant energy and an unchanging error, yet 10 m short of the setpoint (rotors
    too weak to lift the drones off the ground) is not settled."""
    from hiform.conditions import Conditions, Rotors
    from hiform.metrics import settling

    r = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, ground=True,
                 conditions=Conditions(rotors=Rotors(thrust_to_weight=0.9)))
    v = settling(r)
    assert v.pe_settled and not v.settled and "below its altitude setpoint" in v.reason

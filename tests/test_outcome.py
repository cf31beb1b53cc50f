"""The outcome model (hiform.outcome), the ground contact (hiform.ground) and the metrics after
events: each rule with a run that trips it, and the figures the rules must not produce."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hiform import simulate
from hiform.cli import main
from hiform.formation import paper_formation
from hiform.ground import Ground
from hiform.outcome import ENVELOPE, judge
from hiform.result import EXIT_STATUS, Outcome

NAMES = paper_formation().names


def _dive(t):
    """The step to 10 m, then at 8 s a reference 30 m below the ground: the formation dives."""
    t = np.asarray(t, dtype=float)
    z = np.where(t < 8.0, 10.0, -20.0)
    return np.stack([np.zeros_like(t), np.zeros_like(t), z], axis=-1)


@pytest.fixture(scope="module")
def lqr_ground():
    return simulate(None, "lqr-i", "step", control_rate_hz=100, ground=True)


def test_lqr_i_on_the_ground_rests_then_takes_off_and_settles(lqr_ground):
    r = lqr_ground
    z = r.pos_w[..., 2]
    assert np.all(z >= 0.0)  # never below the ground
    # resting: z = 0 exactly, still, for a while after the start while the integrator builds m g
    rest = np.all(z == 0.0, axis=1)
    assert rest[:10].all() and np.all(r.x[:10, :, :6] == 0.0)
    takeoff = int(np.argmin(rest))
    assert 0.05 < r.t[takeoff] < 2.0
    assert r.outcome is Outcome.SETTLED and r.exit_status == 0, r.outcome_reason
    assert all(s == "ok" for s in r.drone_status) and np.all(np.isinf(r.crashed_at_s))
    assert np.all(np.abs(z[-1] - r.setpoint[-1, :, 2]) < 0.01)


def test_the_same_run_without_ground_sinks_first():
    # the reason the ground matters: LQR-I has no hover trim and sinks below z = 0 at first
    r = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100)
    assert r.pos_w[..., 2].min() < -0.01


def test_a_touchdown_at_speed_is_a_crash_and_a_non_zero_exit():
    r = simulate(None, "lqr-i", _dive, 14.0, control_rate_hz=100, ground=True)
    assert r.outcome is Outcome.CRASHED, r.outcome_reason
    assert r.exit_status == EXIT_STATUS[Outcome.CRASHED] != 0
    crashed = [i for i, s in enumerate(r.drone_status) if s == "crashed"]
    assert crashed and all(8.0 < r.crashed_at_s[i] < 14.0 for i in crashed)
    assert all(r.impact_mps[i] > Ground().crash_speed_mps for i in crashed)
    assert "crashed into the ground" in r.outcome_reason


def test_a_gentle_touchdown_rests_instead():
    # the same dive with a crash speed no drone reaches: they land and rest, nobody crashes
    r = simulate(None, "lqr-i", _dive, 14.0, control_rate_hz=100, ground=Ground(crash_speed_mps=1e3,
                                                                                crash_tilt_deg=90))
    assert r.outcome is not Outcome.CRASHED and all(s == "ok" for s in r.drone_status)
    assert np.all(r.pos_w[-1, :, 2] == 0.0)


def test_every_drone_crashed_is_never_a_success(tmp_path):
    path = tmp_path / "pair.toml"
    path.write_text(DIVER.replace("[0.0, 0.0, -15.0]", "[1.0, 0.0, 0.0]").replace("[0.0, 0.0, 20.0]",
                                                                                   "[1.0, 0.0, 0.0]"))
    r = simulate(str(path), "lqr-i", _dive, 14.0, control_rate_hz=100, ground=True)
    assert all(s == "crashed" for s in r.drone_status), r.drone_status
    assert r.outcome is Outcome.CRASHED and r.exit_status != 0


DIVER = """
[[drone]]
name = "L"
initial_position_m = [0.0, 0.0, 0.0]

[[drone]]
name = "f1"
leader = "L"
offset_m = [0.0, 0.0, -15.0]
initial_position_m = [0.0, 0.0, 20.0]
"""


def test_the_command_line_exits_crashed_with_the_reason(tmp_path, capsys):
    # f1 starts 20 m up, told to fly 15 m below its leader (on the ground): it dives into it
    path = tmp_path / "diver.toml"
    path.write_text(DIVER)
    code = main(["run", "--formation", str(path), "--rate-hz", "100", "--ground", "--duration", "6", "--json"])
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["outcome"] == "crashed" and code == EXIT_STATUS[Outcome.CRASHED] == 4
    assert out["drone_status"]["f1"] == "crashed"
    assert "hiform: crashed: drone 'f1' crashed into the ground" in cap.err
    # with a crash speed above the dive's, the same flight lands and rests: not a crash
    code = main(["run", "--formation", str(path), "--rate-hz", "100", "--ground", "--ground-crash-speed", "1000",
                 "--duration", "6", "--json"])
    assert json.loads(capsys.readouterr().out)["outcome"] != "crashed" and code != 4


@pytest.mark.parametrize("kind", ["silent", "motor-off"])
def test_every_drone_faulted_is_not_settled(kind):
    r = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, faults=[f"{n}@1:{kind}" for n in NAMES])
    assert r.outcome is Outcome.UNSETTLED and r.exit_status != 0
    assert "no drone is left" in r.outcome_reason
    v = judge(r)
    assert v.t_pe_s is None and v.t_pe_reason


@pytest.mark.parametrize("controller", ["lqr-i", "smc-pd"])
def test_a_fault_time_is_not_a_settling_time(controller):
    r = simulate(None, controller, "step", control_rate_hz=100, faults=["f2@10:motor-off"])
    v = judge(r)
    assert v.t_pe_s is not None and abs(v.t_pe_s - 10.0) > 0.5, v
    nominal = judge(simulate(None, controller, "step", control_rate_hz=100)).t_pe_s
    # the formation left after the fault settles about when the whole one does
    assert abs(v.t_pe_s - nominal) < 1.0, (v.t_pe_s, nominal)


def test_t_pe_after_an_event_names_the_event():
    # f1 fails at 6 s, while LQR-I's formation is still settling: its followers re-attach and the
    # energy settles again after that event, which the result names
    r = simulate(None, "lqr-i", "step", 30.0, control_rate_hz=100, faults=["f1@6:motor-off"])
    v = judge(r)
    assert v.t_pe_s is not None
    if v.t_pe_s > 6.0:
        assert v.t_pe_from != "start" and v.t_pe_after_event_s == pytest.approx(v.t_pe_s - float(v.t_pe_from.split(
            " at ")[-1].rstrip(" s")), abs=1e-9)
    else:
        assert v.t_pe_from == "start" and v.t_pe_after_event_s is None


def test_motor_off_without_ground_falls_and_the_record_is_the_fall():
    r = simulate(None, "smc-pd", "step", 14.0, control_rate_hz=100, faults=["f2@10:motor-off"])
    i = r.names.index("f2")
    after = r.t >= 10.0
    z = r.pos_w[after, i, 2]
    assert np.all(np.diff(z[5:]) < 0)  # falling
    assert z[0] - z[-1] > 0.5 * 9.81 * 4.0**2 * 0.9  # about g t^2 / 2 over the 4 s left


def test_the_envelope_marks_an_implausible_run_diverged():
    # the SMC study's "appendix-bounds" reading: the loop reaches its end, but its drones fly at
    # over 100 m/s (KE_max about 51,500 J): diverged, not a success
    from hiform.control.smc_pd import SmcPd
    from hiform.paper.smc_study import evaluate, reading

    settings = reading("appendix-bounds")["settings"]
    r = simulate(None, SmcPd(**settings), "step")
    assert r.status.value == "success"  # the loop's own range was not left
    assert r.outcome is Outcome.DIVERGED and "plausible envelope" in r.outcome_reason, r.outcome_reason
    assert np.linalg.norm(r.x[..., :3], axis=-1).max() > ENVELOPE["speed_mps"]
    row = evaluate(settings, check_convergence=False)
    assert row["status"] == "diverged" and row["KE_max_J"] > 1e4


def test_the_paper_runs_are_settled_and_lqr_i_converged():
    for controller in ("lqr-i", "smc-pd"):
        r = simulate(None, controller, "step")
        assert r.outcome is Outcome.SETTLED, r.outcome_reason
        assert np.linalg.norm(r.x[..., :3], axis=-1).max() < ENVELOPE["speed_mps"] / 5
    lqr = simulate(None, "lqr-i", "step")
    assert lqr.converged is True


def test_smc_pd_settles_but_does_not_converge_horizontally():
    r = simulate(None, "smc-pd", "step")
    v = judge(r)
    assert r.outcome is Outcome.SETTLED and r.converged is False
    assert v.final_horizontal_error_m > 0.05 and "horizontal" in v.converged_reason


def test_a_moving_reference_is_not_judged_for_convergence():
    r = simulate(None, "lqr-i", "eight", 30.0)
    assert r.converged is None


def test_outcome_survives_save_and_load(tmp_path, lqr_ground):
    path = lqr_ground.save(tmp_path / "r.npz")
    back = type(lqr_ground).load(path)
    assert back.outcome is lqr_ground.outcome and back.outcome_reason == lqr_ground.outcome_reason
    assert back.converged == lqr_ground.converged
    assert np.array_equal(back.crashed_at_s, lqr_ground.crashed_at_s)
    assert not list(tmp_path.glob("*.part*"))  # the temporary file of the atomic write is gone


def test_exit_status_table_is_one_code_per_outcome():
    codes = list(EXIT_STATUS.values())
    assert len(set(codes)) == len(codes) == len(Outcome)
    assert [o for o, c in EXIT_STATUS.items() if c == 0] == [Outcome.SETTLED]
    assert not math.isnan(codes[0])


def _doc_table():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "outcome.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 6 and cells[0] in ("LQR-I", "SMC-PD"):
            rows[(cells[0].lower(), cells[1] == "yes")] = cells
    return rows


@pytest.mark.parametrize("controller", ["lqr-i", "smc-pd"])
@pytest.mark.parametrize("ground", [False, True])
def test_the_docs_ground_table_at_its_printed_precision(controller, ground):
    from hiform.metrics import ke_max

    cells = _doc_table()[(controller, ground)]
    r = simulate(None, controller, "step", control_rate_hz=100, ground=ground)
    assert f"{ke_max(r):.3f}" == cells[2]
    assert f"{judge(r).t_pe_s:.3f}" == cells[3]
    low = r.pos_w[..., 2].min()
    assert (f"{low:.3f}" == cells[4]) if low < 0 else cells[4].startswith("0")
    assert r.outcome.value == cells[5]
    if ground and controller == "lqr-i":
        takeoff = r.t[np.argmax(np.any(r.pos_w[..., 2] > 0, axis=1))]
        assert f"rests until {takeoff:.2f} s" in cells[4]


def test_the_docs_post_event_figures():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "outcome.md").read_text()
    r = simulate(None, "lqr-i", "step", control_rate_hz=100, faults=["f2@10:motor-off"])
    v = judge(r)
    assert v.t_pe_from == "start" and f"settles at {v.t_pe_s:.2f} s" in text
    from hiform.metrics import stepinfo

    summed = np.where(r.live_mask(), np.asarray(r.mass_kg) * r.g * r.pos_w[..., 2], 0.0).sum(axis=1)
    assert f"settling time of {stepinfo(r.t, summed).settling_time:.3f} s" in text

"""Sampled-data control, links and faults (hiform.engine.sampled), against closed forms and rules.

Tolerances:
* The sampled LQR-I loop differs from the continuous one by O(h) (a zero-order hold delays the
  input by h/2 on average): the deviation halves as the rate doubles; at 2 kHz it is 6.8 mm on the
  deepest drones of the paper's step (2 mm on the root), so 1 cm bounds it, and KE_max within
  1e-3 J.
* RK4 on the held plant against Radau (rtol 1e-10): 1e-7 m over 1 s of segments.
* The sampled small-perturbation response against the z-plane poles' prediction: the nonlinear
  terms are second order in a 1 mm perturbation, so 1e-3 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hiform import simulate
from hiform.control.lqr_integral import LqrIntegral, discrete_loop_matrices
from hiform.dynamics import X, Y, Z, linearize
from hiform.errors import ConfigError
from hiform.formation import paper_formation
from hiform.metrics.energy import ke_max
from hiform.network import Fault, LinkSettings, Network, parse_burst, parse_fault


@pytest.fixture(scope="module")
def continuous_step():
    # A fine continuous reference: ETD2 at 8 steps per output step (1.25 ms).
    return simulate(controller="lqr-i", reference="step", duration_s=25.0, substeps=8)


def test_sampled_lqr_approaches_continuous_as_the_rate_rises(continuous_step):
    pos_err, ke_err = [], []
    for rate in (200, 500, 1000, 2000):
        r = simulate(controller="lqr-i", reference="step", duration_s=25.0, control_rate_hz=rate)
        assert r.success, r.message
        assert r.settings["controller_settings"]["design"] == "dlqr"
        pos_err.append(np.abs(r.pos_w - continuous_step.pos_w).max())
        ke_err.append(abs(ke_max(r) - ke_max(continuous_step)))
    assert all(b < a for a, b in zip(pos_err, pos_err[1:])), pos_err
    # KE_max's signed error crosses zero near 500 Hz (+3.5e-3 J at 200 Hz, -3.5e-4 J at 1 kHz,
    # -1.7e-4 J at 2 kHz): beyond the crossing it halves with the period.
    assert ke_err[0] > ke_err[2] > ke_err[3]
    assert max(ke_err[1:]) < 1e-3
    assert pos_err[-1] < 0.01


def test_continuous_gains_held_diverge_and_their_poles_say_so():
    ctrl = LqrIntegral()
    assert np.max(np.abs(ctrl.closed_loop_poles(0.01))) > 1.0      # unstable when held at 100 Hz
    assert np.max(np.abs(ctrl.sampled(0.01).closed_loop_poles(0.01))) < 1.0
    r = simulate(controller="lqr-i", reference="step", duration_s=5.0, control_rate_hz=100,
                 discrete_design=False)
    assert not r.success and "diverged" in r.message


def test_discrete_poles_are_the_implemented_loop():
    h = 0.01
    ctrl = LqrIntegral().sampled(h)
    A, B = linearize(ctrl.model)
    C = np.zeros((3, 12))
    C[0, X], C[1, Y], C[2, Z] = 1.0, 1.0, 1.0
    M = discrete_loop_matrices(A, B, C, ctrl.gains, h)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(M)), np.sort_complex(ctrl.gains.poles),
                               atol=1e-9)


def test_one_drone_small_perturbation_decays_as_the_discrete_poles_say():
    """One drone at hover equilibrium (the integrator holding m g), 1 mm off in x and z: the
    sampled nonlinear loop follows x_{k+1} = (Phi - Gamma K) x_k of python-control's design."""
    from dataclasses import replace

    from hiform.engine.problem import closed_loop_problem
    from hiform.engine.sampling import integrate_sampled, sampled_timing
    from hiform.formation import Formation
    from hiform.references import StepReference

    h = 0.01
    ctrl = LqrIntegral(prefilter_tau_s=None).sampled(h)
    one = Formation(names=("L",), leader=np.array([-1]), offset_m=np.zeros((1, 3)),
                    initial_position_m=np.zeros((1, 3)))
    # Hover: u = Ki xi = [m g, 0, 0, 0], with the reference at the origin.
    prob = closed_loop_problem(one, ctrl, StepReference(target_m=(0.0, 0.0, 0.0)))
    g = ctrl.gains
    m, grav = ctrl.model.mass, ctrl.model.g
    xi = np.linalg.lstsq(g.Ki, np.array([m * grav, 0, 0, 0]), rcond=None)[0]
    z0 = prob.z0.copy()
    z0[0, 12:15] = xi
    z0[0, X] += 1e-3
    z0[0, Z] += 1e-3
    prob = replace(prob, z0=z0)
    timing = sampled_timing(100, 0.01)
    n_out = 300
    status, rec, *_rest = integrate_sampled(prob, timing, n_out, 1, Network(), np.array([np.inf]),
                                            np.array([0]), False, np.zeros(1, dtype=np.int64), False)
    out = _rest[4]
    assert status == 0
    A, B = linearize(ctrl.model)
    C = np.zeros((3, 12))
    C[0, X], C[1, Y], C[2, Z] = 1.0, 1.0, 1.0
    M = discrete_loop_matrices(A, B, C, g, h)
    dev = np.zeros(15)
    dev[X], dev[Z] = 1e-3, 1e-3   # the position deviation; the integrator's deviation z = -dxi = 0
    pred = [dev]
    for _ in range(n_out):
        pred.append(M @ pred[-1])
    pred = np.array(pred)
    sim = out.z[:n_out + 1, 0, :12]
    err = np.abs(sim[:, 9:12] - pred[:, 9:12]).max()
    assert err < 1e-3 * 1e-3, err
    # and the deviation decays at the rate of the slowest pole
    assert np.abs(sim[-1, 9:12]).max() < 1e-3


def test_held_plant_rk4_against_radau():
    """Between samples the plant integrates with the input held: each 10 ms segment of a 100 Hz
    run, from its recorded start with its recorded (held) input, against Radau."""
    from scipy.integrate import solve_ivp

    from hiform.dynamics import derivatives

    from hiform.params import PAPER_PARAMS

    r = simulate(controller="lqr-i", reference="step", duration_s=1.0, control_rate_hz=100)
    worst = 0.0
    for k in range(0, 100, 7):
        for i in (0, 5, 9):
            u = r.u[k, i]
            sol = solve_ivp(lambda t, x: derivatives(x, u, PAPER_PARAMS), (0, 0.01), r.x[k, i],
                            method="Radau", rtol=1e-10, atol=1e-12)
            worst = max(worst, np.abs(sol.y[9:12, -1] - r.x[k + 1, i, 9:12]).max())
    assert worst < 1e-7, worst


def test_ideal_link_is_the_synchronous_sampled_loop():
    """Latency 0, loss 0, link rate = control rate: every follower's setpoint at a sample is its
    leader's position of that instant plus its offset (and equals the run without a link model)."""
    f = paper_formation()
    a = simulate(f, "lqr-i", "step", 5.0, control_rate_hz=200)
    b = simulate(f, "lqr-i", "step", 5.0, control_rate_hz=200,
                 network=Network(link=LinkSettings(rate_hz=200.0, latency_s=0.0, loss=0.0)))
    np.testing.assert_array_equal(a.x, b.x)
    for i in range(1, f.n_drones):
        ld = f.leader[i]
        np.testing.assert_allclose(a.setpoint[:, i], a.pos_w[:, ld] + f.offset_m[i], rtol=0, atol=1e-12)


def test_same_seed_same_run_other_seed_differs():
    net = Network(link=LinkSettings(latency_s=0.02, jitter_s=0.01, loss=0.1))
    runs = [simulate(None, "lqr-i", "step", 5.0, control_rate_hz=100, network=net, seed=s)
            for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    assert runs[0].network == runs[1].network
    assert not np.array_equal(runs[0].x, runs[2].x)
    lost = runs[0].network["lost"] / runs[0].network["sent"]
    assert 0.07 < lost < 0.13   # Bernoulli 0.1 over 9 x 500 messages: 3 standard deviations
    assert runs[0].network["age_max_s"] >= 0.02


def test_total_loss_with_no_timeout_holds_and_does_not_crash():
    for policy in ("hold", "extrapolate"):
        net = Network(link=LinkSettings(loss=1.0, policy=policy), timeout_s=math.inf)
        r = simulate(None, "lqr-i", "step", 5.0, control_rate_hz=100, network=net)
        assert r.success
        assert r.network["delivered"] == 0 and r.events == ()
        f = paper_formation()
        # never heard: each follower holds its leader's initial position plus its offset
        for i in range(1, f.n_drones):
            np.testing.assert_allclose(r.setpoint[-1, i], f.initial_position_m[f.leader[i]] + f.offset_m[i])


def test_burst_loss_runs_and_loses_in_bursts():
    """Gilbert-Elliott 0.05:0.2 loses 20 % of the messages (the bad state's stationary share), as
    Bernoulli 0.2 does, but in bursts of 1 / 0.2 = 5 on average: its oldest sample used is far
    older than Bernoulli's (runs of 5+ losses have probability 0.2^5 there)."""
    burst = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, seed=3,
                     network=Network(link=LinkSettings(burst=parse_burst("0.05:0.2")), timeout_s=math.inf))
    bern = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, seed=3,
                    network=Network(link=LinkSettings(loss=0.2), timeout_s=math.inf))
    for r in (burst, bern):
        assert 0.15 < r.network["lost"] / r.network["sent"] < 0.25
    assert burst.network["age_max_s"] > 2 * bern.network["age_max_s"]


def test_small_latency_is_not_rounded_away():
    """A 4 ms message on a 100 Hz loop is used at the follower's next sample: 10 ms old."""
    r = simulate(None, "lqr-i", "step", 2.0, control_rate_hz=100,
                 network=Network(link=LinkSettings(latency_s=0.004)))
    assert r.network["age_mean_s"] == pytest.approx(0.01)
    ideal = simulate(None, "lqr-i", "step", 2.0, control_rate_hz=100)
    assert ideal.network["age_max_s"] == 0.0 and not np.array_equal(r.x, ideal.x)


def test_silent_leader_is_held_or_extrapolated_with_no_timeout():
    """f4 silent at 4 s and no re-attachment: f8 holds f4's last sample (hold), or moves it on
    with its velocity (extrapolate)."""
    f = paper_formation()
    i4, i8 = f.names.index("f4"), f.names.index("f8")
    for policy in ("hold", "extrapolate"):
        r = simulate(f, "lqr-i", "step", 6.0, control_rate_hz=100, faults=["f4@4"],
                     network=Network(link=LinkSettings(policy=policy), timeout_s=math.inf))
        assert r.success and r.events == ()
        k_last = int(round(3.99 / 0.01))              # f4's last publication
        last = r.pos_w[k_last, i4]
        after = r.t > 4.0
        if policy == "hold":
            np.testing.assert_allclose(r.setpoint[after, i8] - (last + f.offset_m[i8]), 0.0, rtol=0, atol=1e-12)
        else:
            from hiform.dynamics import world_velocity

            v = world_velocity(r.x[k_last, i4])
            want = last + v * (r.t[after] - r.t[k_last])[:, None] + f.offset_m[i8]
            np.testing.assert_allclose(r.setpoint[after, i8], want, rtol=0, atol=1e-9)


def test_followers_go_back_to_their_leader_when_it_is_heard_again():
    from hiform.errors import HiformWarning

    net = Network(link=LinkSettings(loss=0.6), timeout_s=0.025)
    with pytest.warns(HiformWarning, match="only the first 104 are kept"):  # followers hop a lot
        r = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100, network=net, seed=2)
    assert len(r.events) == 104
    f = paper_formation()
    home = {f.names[i]: f.names[f.leader[i]] for i in range(1, f.n_drones)}
    away = [e for e in r.events if e["new_leader"] != home[e["drone"]]]
    back = [e for e in r.events if e["new_leader"] == home[e["drone"]]]
    assert away and back
    for e in back:  # each return follows a departure of the same drone
        assert any(a["drone"] == e["drone"] and a["time_s"] < e["time_s"] for a in away)


def test_a_latency_above_the_timeout_is_not_a_failure():
    net = Network(link=LinkSettings(latency_s=0.6), timeout_s=0.5)
    r = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100, network=net)
    assert r.events == ()


def test_silent_leader_re_attachment_keeps_the_shape():
    f = paper_formation()
    t_fail, timeout, rate = 8.0, 0.5, 100
    r = simulate(f, "lqr-i", "step", 12.0, control_rate_hz=rate, network=Network(timeout_s=timeout),
                 faults=["f4@8"])
    assert r.success, r.message
    i8, i4, i1 = (f.names.index(n) for n in ("f8", "f4", "f1"))
    ev = [e for e in r.events if e["drone"] == "f8"]
    assert ev and ev[0]["old_leader"] == "f4" and ev[0]["new_leader"] == "f1"
    assert abs(ev[0]["time_s"] - (t_fail + timeout)) <= 1.0 / rate + 1e-9
    after = r.t > ev[0]["time_s"] + 1e-9
    want = r.pos_w[after, i1] + f.offset_m[i4] + f.offset_m[i8]
    np.testing.assert_allclose(r.setpoint[after, i8], want, rtol=0, atol=1e-12)
    assert r.drone_status[i4] == "silent" and math.isclose(r.failed_at_s[i4], t_fail)


def test_root_failure_promotes_the_first_child_by_level_and_name():
    f = paper_formation()
    r = simulate(f, "lqr-i", "step", 12.0, control_rate_hz=100, faults=[Fault("L", 5.0, "motor-off")])
    assert r.success, r.message
    promoted = [e for e in r.events if e["new_leader"] is None]
    assert [e["drone"] for e in promoted] == ["f1"]
    i1 = f.names.index("f1")
    later = r.t > promoted[0]["time_s"] + 1e-9
    from hiform.references import get_reference

    ref, _ = get_reference("step").evaluate(r.t[later])
    np.testing.assert_allclose(r.setpoint[later, i1], ref + f.offset_m[i1], rtol=0, atol=1e-12)
    # f2 joins f1; L, its motors off, falls ballistically from its failure on (no ground): RK4 is
    # exact on the parabola Z(t) = Z5 + Zdot5 (t - 5) - g (t - 5)^2 / 2 (a world velocity that is
    # constant horizontally), to round-off over 700 samples
    assert any(e["drone"] == "f2" and e["new_leader"] == "f1" for e in r.events)
    iL = f.names.index("L")
    from hiform.dynamics import world_velocity

    falling = r.t >= 5.0 - 1e-9
    k5 = int(np.argmax(falling))
    v5 = world_velocity(r.x[k5, iL])
    tau = r.t[falling] - r.t[k5]
    expected = r.x[k5, iL, 9:12] + v5 * tau[:, None] - 0.5 * r.g * np.outer(tau**2, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(r.x[falling, iL, 9:12], expected, rtol=0, atol=1e-9)


def test_motor_off_with_ground_crashes():
    r = simulate(None, "smc-pd", "step", 10.0, control_rate_hz=2000, ground=False,
                 faults=["f9@6:motor-off"])
    assert r.drone_status[r.names.index("f9")] == "motor-off"
    g = simulate(None, "smc-pd", "step", 10.0, control_rate_hz=2000, ground=True,
                 faults=["f9@6:motor-off"])
    i9 = g.names.index("f9")
    # its status stays the fault asked for; the crash is recorded beside it, and is not the run's
    assert g.drone_status[i9] == "motor-off" and g.pos_w[-1, i9, 2] == 0.0
    assert g.failed_at_s[i9] == 6.0     # the failure, not the crash
    assert 6.0 < g.crashed_at_s[i9] < 10.0 and g.impact_mps[i9] > 2.0
    assert np.all(np.isinf(np.delete(g.crashed_at_s, i9)))
    assert g.outcome.value != "crashed", g.outcome_reason
    # thrust off: it falls (nearly freely: it was hovering level) from z(6) and lands after
    # about sqrt(2 z / g); the record is frozen on the ground from then on
    k6 = int(round(6.0 / 0.01))
    z6 = g.pos_w[k6, i9, 2]
    landed = g.t[np.argmax((g.t > 6.0) & (g.pos_w[:, i9, 2] == 0.0))]
    assert abs(landed - (6.0 + math.sqrt(2 * z6 / 9.81))) < 0.05


@pytest.mark.parametrize("kwargs, needle", [
    (dict(network=Network(link=LinkSettings())), "control_rate_hz"),
    (dict(control_rate_hz=70), "divide"),
    (dict(control_rate_hz=-5), "positive"),
    (dict(control_rate_hz=100, faults=["f99@3"]), "f99"),
    (dict(control_rate_hz=100, faults=["f4@x"]), "seconds"),
    (dict(control_rate_hz=100, faults=["f4@3:melt"]), "melt"),
    (dict(control_rate_hz=100, network=Network(link=LinkSettings(rate_hz=30.0))), "rate_hz"),
    (dict(control_rate_hz=100, method="rk4"), "continuous"),
    (dict(control_rate_hz=100, seed=-1), "seed"),
])
def test_bad_sampled_settings_are_one_line_errors(kwargs, needle):
    with pytest.raises(ConfigError) as exc:
        simulate(None, "lqr-i", "step", 1.0, **kwargs)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("make, needle", [
    (lambda: LinkSettings(latency_s=-0.01), "latency"),
    (lambda: LinkSettings(loss=1.5), "loss"),
    (lambda: LinkSettings(policy="guess"), "policy"),
    (lambda: parse_burst("0.1"), "burst"),
    (lambda: parse_burst("0.1:x"), "burst"),
    (lambda: parse_burst("0.1:2"), "burst"),
    (lambda: Network(timeout_s=0), "timeout"),
    (lambda: parse_fault("f4"), "NAME@SECONDS"),
])
def test_bad_network_objects_are_one_line_errors(make, needle):
    with pytest.raises(ConfigError) as exc:
        make()
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_clock_phases_are_seeded_and_change_the_run():
    a = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100, clock_phase=True, seed=4)
    b = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100, clock_phase=True, seed=4)
    c = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)
    assert a.success and np.abs(a.pos_w - c.pos_w).max() < 0.05


def test_user_law_memory_by_rk4_matches_the_exact_hold():
    """A user law without memory_matrix has its memory integrated by RK4 with its inputs held;
    for LQR-I's law (linear memory) that is the exact zero-order hold to RK4's accuracy."""
    from dataclasses import dataclass

    base = LqrIntegral().sampled(0.01)

    @dataclass(frozen=True, eq=False)
    class NoMatrix(LqrIntegral):
        def memory_matrix(self, cp_row):
            return None

        def sampled(self, period_s):
            return self

    user = NoMatrix(sample_period_s=0.01)
    a = simulate(None, base, "step", 5.0, control_rate_hz=100, discrete_design=False)
    b = simulate(None, user, "step", 5.0, control_rate_hz=100, discrete_design=False)
    assert a.success and b.success
    # RK4's local error on the prefilter (tau = 0.57 s) at one 10 ms step: (h / tau)^5 / 120
    # ~ 1.4e-11 relative, accumulated over 500 steps into the positions
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-7)
    assert np.abs(b.x - a.x).max() > 0   # the two ways do differ: the RK4 path did run


def test_batch_with_network_settings_per_sample_equals_single_runs():
    from hiform.batch import monte_carlo, simulate_batch

    nets = [Network(link=LinkSettings(loss=p, latency_s=0.02)) for p in (0.0, 0.3)]
    faults = [[], ["f4@2"]]
    batch = simulate_batch(None, "lqr-i", "step", 4.0, n_samples=2, control_rate_hz=100, network=nets,
                           seed=[5, 6], faults=faults)
    for j in range(2):
        one = simulate(None, "lqr-i", "step", 4.0, control_rate_hz=100, network=nets[j], seed=5 + j,
                       faults=faults[j])
        res = batch.result(j)
        np.testing.assert_array_equal(res.x, one.x)
        assert res.events == one.events and res.drone_status == one.drone_status
        assert res.network == one.network
    assert batch.network[0]["lost"] == 0 and batch.network[1]["lost"] > 0
    # a Monte Carlo over loss rates is one call; its metrics come out per sample
    df = monte_carlo(None, "lqr-i", "step", 3, seed=1, mass_rel=0.0, duration_s=3.0, chunk=2,
                     control_rate_hz=100,
                     network=[Network(link=LinkSettings(loss=p)) for p in (0.0, 0.25, 0.5)])
    assert list(df["status"]) == ["success"] * 3


def test_formation_file_network_tables(tmp_path):
    from hiform.errors import FormationError
    from hiform.formation import load_formation, save_formation

    text = paper_formation().to_dict()
    text["network"] = {"latency_ms": 20.0, "loss": 0.1, "timeout_s": "inf"}
    text["drone"][8]["link"] = {"latency_ms": 50.0}
    f = paper_formation().from_dict(text)
    assert f.network.link.latency_s == 0.02 and f.network.timeout_s == math.inf
    assert f.network.for_drone("f8").latency_s == 0.05 and f.network.for_drone("f8").loss == 0.1
    save_formation(f, tmp_path / "net.toml")
    assert load_formation(tmp_path / "net.toml").network == f.network
    r = simulate(f, "lqr-i", "step", 2.0, control_rate_hz=100)
    assert r.settings["network"]["links"]["f8"]["latency_s"] == 0.05
    for bad, needle in (({"loss": 2.0}, "loss"), ({"latency": 3}, "unknown key"),
                        ({"burst": "0.1"}, "burst")):
        d = paper_formation().to_dict()
        d["network"] = bad
        with pytest.raises(FormationError) as exc:
            paper_formation().from_dict(d)
        assert needle in str(exc.value)
    d = paper_formation().to_dict()
    d["drone"][0]["link"] = {"loss": 0.1}
    with pytest.raises(FormationError, match="root"):
        paper_formation().from_dict(d)


def test_failed_drones_leave_the_metrics():
    from hiform.metrics import kinetic_energy, mean_tracking_error, min_separation, string_stability

    r = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, faults=["f9@5:motor-off"])
    i9 = r.names.index("f9")
    live = r.live_mask()
    assert live is not None and live[:, i9].sum() == 500
    ke = kinetic_energy(r, per_drone=True)
    # the energies are the formation's after the last failure: f9 counts as 0 throughout, so that
    # its leaving is not a step in the sum; the others' energies are those of the run
    assert np.all(ke[:, i9] == 0.0) and np.all(ke[:, np.arange(10) != i9].max(axis=0) > 0)
    assert np.isfinite(mean_tracking_error(r)[i9])
    # separations without f9 from 5 s on: the per-sample minimum over the other pairs
    sep = min_separation(r)
    p = r.pos_w
    d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
    d[:, np.arange(10), np.arange(10)] = np.inf
    d[r.t >= 5.0, i9, :] = np.inf
    d[r.t >= 5.0, :, i9] = np.inf
    np.testing.assert_allclose(sep.per_sample, d.min(axis=(1, 2)), rtol=1e-12)
    ss = string_stability(r)
    assert set(ss.peak_m) == {2, 3, 4} and all(np.isfinite(v) for v in ss.peak_m.values())


def test_lowest_smc_pd_rate_within_a_centimetre_is_1_1_khz():
    """The README's and docs' claim: sampled SMC-PD stays within 1 cm of its continuous run on the
    paper's step from 1.1 kHz on, not at 1 kHz."""
    cont = simulate(None, "smc-pd", "step")
    dev = {rate: np.abs(simulate(None, "smc-pd", "step", control_rate_hz=rate, discrete_design=False).pos_w
                        - cont.pos_w).max()
           for rate in (1000, 1100)}
    assert dev[1000] > 0.01 > dev[1100], dev


def test_discrete_smc_pd_does_not_chatter_at_100_hz():
    """The plain sampled law chatters at 100 Hz (its thrust surface decays at 2.7e3 1/s: rho T =
    27); the discrete variant (boundary layers widened to rho T <= 1) is as smooth as the
    continuous law: mean |T[k+1] - T[k]| within 2x the continuous run's, against 1000x for the plain
    one."""
    from hiform.control.smc_pd import SmcPd
    from hiform.metrics.energy import ke_max

    def roughness(r):
        return np.abs(np.diff(r.u[:, :, 0], axis=0)).mean()

    cont = simulate(None, "smc-pd", "step")
    plain = simulate(None, "smc-pd", "step", control_rate_hz=100, discrete_design=False)
    disc = simulate(None, "smc-pd", "step", control_rate_hz=100)
    assert disc.settings["controller_settings"]["design"] == "discrete reaching law"
    assert roughness(plain) > 1000 * roughness(cont)
    assert roughness(disc) < 2 * roughness(cont)
    assert abs(ke_max(disc) - ke_max(cont)) < 1.0
    ctrl = SmcPd()
    plain_rates = np.array([ctrl.surface_rates(r) for r in ctrl.parameters(paper_formation())])
    disc_rates = np.array([ctrl.surface_rates(r) for r in ctrl.sampled(0.01).parameters(paper_formation())])
    assert plain_rates.max() == pytest.approx(2748.0)           # (1 + z_D) k_T / beta_T, levels 3-4
    assert disc_rates.max() * 0.01 == pytest.approx(1.0)        # rho T <= lambda = 1
    np.testing.assert_array_equal(disc_rates[plain_rates * 0.01 <= 1], plain_rates[plain_rates * 0.01 <= 1])

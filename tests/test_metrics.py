"""Tests of hiform.metrics on hand-built trajectories with closed-form answers."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.distance import pdist

from hiform import metrics
from hiform.control.lqr_integral import APPENDIX_B_Q_DIAG
from hiform.dynamics import VX, VZ, X, Z
from hiform.result import ExitStatus, SimResult

G = 9.81


def make_result(t, pos, *, vel_b=None, u=None, setpoint=None, names=None, leader=None,
                level=None, offset=None, mass=None) -> SimResult:
    """SimResult from positions (T, N, 3) and optional body velocities / inputs / setpoints."""
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    T, N = pos.shape[:2]
    x = np.zeros((T, N, 12))
    x[..., X:Z + 1] = pos
    if vel_b is not None:
        x[..., VX:VZ + 1] = vel_b
    return SimResult(
        t=t, x=x, u=np.zeros((T, N, 4)) if u is None else np.asarray(u, dtype=float),
        setpoint=pos.copy() if setpoint is None else np.asarray(setpoint, dtype=float),
        names=tuple(names or [f"d{i}" for i in range(N)]),
        leader=np.asarray([-1] + [0] * (N - 1) if leader is None else leader),
        level=np.asarray([1] + [2] * (N - 1) if level is None else level),
        offset_m=np.zeros((N, 3)) if offset is None else np.asarray(offset, dtype=float),
        mass_kg=np.full(N, 0.8) if mass is None else np.asarray(mass, dtype=float),
        g=G, status=ExitStatus.SUCCESS, message="synthetic",
    )


# ------------------------------------------------------------------ stepinfo
WN, ZETA = 2.0, 0.4
WD = WN * np.sqrt(1.0 - ZETA**2)


def second_order_step(t):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    return 1.0 - np.exp(-ZETA * WN * t) / np.sqrt(1 - ZETA**2) * np.sin(WD * t + np.arccos(ZETA))


DT = 1e-4
T2 = np.arange(0.0, 20.0 + DT / 2, DT)  # exp(-zeta wn 20) = 1e-7: last sample is 1 to ~1e-7
Y2 = second_order_step(T2)


def test_stepinfo_matches_python_control_on_second_order_step():
    ours = metrics.stepinfo(T2, Y2, band="final")
    ref = control.step_info(Y2, T=T2, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
    # python-control reports the first sample after the last one outside the band (and first
    # samples past the rise levels); we interpolate inside the same sample interval: <= one dt.
    assert abs(ours.settling_time - ref["SettlingTime"]) <= DT
    assert 0.0 <= ref["SettlingTime"] - ours.settling_time
    assert abs(ours.rise_time - ref["RiseTime"]) <= DT
    # Same samples, same max and same final value: identical up to round-off.
    np.testing.assert_allclose(ours.overshoot, ref["Overshoot"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ours.peak, ref["Peak"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ours.peak_time, ref["PeakTime"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ours.settling_max, ref["SettlingMax"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ours.settling_min, ref["SettlingMin"], rtol=1e-12, atol=0)
    assert ours.undershoot == ref["Undershoot"] == 0.0


def test_stepinfo_step_and_final_bands_coincide_for_a_response_from_zero():
    a = metrics.stepinfo(T2, Y2, band="step")
    b = metrics.stepinfo(T2, Y2, band="final")
    assert a == b


def test_stepinfo_against_analytic_second_order():
    info = metrics.stepinfo(T2, Y2, y_final=1.0)
    # Peak of a sampled smooth maximum: error <= |y''| dt^2 / 8 ~ wn^2 dt^2 ~ 4e-8 (relative
    # to a step of 1, in %: 4e-6); 1e-5 % allows that with margin.
    os_exact = 100.0 * np.exp(-ZETA * np.pi / np.sqrt(1 - ZETA**2))
    np.testing.assert_allclose(info.overshoot, os_exact, rtol=0, atol=1e-5)
    # Peak time is a sample time: within half a sample of pi / wd.
    np.testing.assert_allclose(info.peak_time, np.pi / WD, rtol=0, atol=DT / 2 + 1e-12)
    # Interpolated crossings of a smooth curve: error ~ |y''| dt^2 / (8 |y'|) ~ 1e-8 s; the
    # exact crossings come from root finding on the closed form. atol 1e-6 s = dt / 100, far
    # below python-control's sample resolution.
    f = lambda tt, lv: second_order_step(tt) - lv  # noqa: E731
    t10 = brentq(f, 0.0, 0.5, args=(0.1,), xtol=1e-14)
    t90 = brentq(f, 0.3, 1.0, args=(0.9,), xtol=1e-14)
    np.testing.assert_allclose(info.rise_time, t90 - t10, rtol=0, atol=1e-6)
    # Last exit from the +-0.02 band: the last sample outside tells on which edge and where.
    k = np.flatnonzero(np.abs(Y2 - 1.0) > 0.02)[-1]
    edge = 1.02 if Y2[k] > 1 else 0.98
    ts = brentq(f, T2[k], T2[k + 1], args=(edge,), xtol=1e-14)
    np.testing.assert_allclose(info.settling_time, ts, rtol=0, atol=1e-6)


def test_stepinfo_interpolates_a_piecewise_linear_signal_exactly():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    y = np.array([0.0, 1.2, 0.9, 1.05, 1.0, 1.0])
    info = metrics.stepinfo(t, y)
    # y is linear between samples, so interpolation is exact: only round-off (rtol 1e-12).
    # Band 0.02 around 1; last sample outside is t=3 (1.05): crossing of 1.02 at 3 + 0.03/0.05.
    np.testing.assert_allclose(info.settling_time, 3.6, rtol=1e-12, atol=0)
    # 10 % reached at 0.1/1.2, 90 % at 0.9/1.2.
    np.testing.assert_allclose(info.rise_time, 0.8 / 1.2, rtol=1e-12, atol=0)
    np.testing.assert_allclose(info.overshoot, 20.0, rtol=1e-12, atol=0)
    np.testing.assert_allclose([info.settling_min, info.settling_max], [0.9, 1.2], rtol=1e-12,
                               atol=0)
    assert (info.peak, info.peak_time, info.undershoot) == (1.2, 1.0, 0.0)


@pytest.mark.parametrize(
    ("band", "expected"),
    [
        # y0 = 3, y_final = 1, max |y - 1| = 3 (at y = -2).
        ("final", 3.0 + (0.98 - 0.97) / 0.03),  # band 0.02: exits below at t=3
        ("step", 2.0 + (1.1 - 1.04) / 0.13),  # band 0.04 (2 % of |1 - 3|): exits above at t=2
        ("peak-error", 2.0 + (1.1 - 1.06) / 0.13),  # band 0.06 (2 % of 3)
    ],
)
def test_stepinfo_bands_on_a_downward_step(band, expected):
    t = np.arange(6.0)
    y = np.array([3.0, -2.0, 1.1, 0.97, 1.0, 1.0])
    info = metrics.stepinfo(t, y, band=band)
    # Piecewise-linear data: exact up to round-off.
    np.testing.assert_allclose(info.settling_time, expected, rtol=1e-12, atol=0)
    # Downward step of 2: overshoot goes below 1 (to -2), i.e. 3 / 2 = 150 %; undershoot above 3: 0.
    np.testing.assert_allclose(info.overshoot, 150.0, rtol=1e-12, atol=0)
    assert info.undershoot == 0.0


def test_stepinfo_edge_cases():
    t = np.arange(4.0)
    assert metrics.stepinfo(t, np.ones(4), y_init=0.0).settling_time == 0.0  # always in band
    assert np.isnan(metrics.stepinfo(t, np.array([0.0, 1.0, 2.0, 3.0]), y_final=1.0).settling_time)
    with pytest.raises(ValueError, match="valid bands"):
        metrics.stepinfo(t, t, band="nope")  # type: ignore[arg-type]


# ------------------------------------------------------------------ energies
def test_energies_constant_speed_and_height():
    t = np.linspace(0.0, 1.0, 11)
    pos = np.zeros((11, 2, 3))
    pos[:, 0, 2] = 10.0
    pos[:, 1, 2] = np.linspace(0.0, 5.0, 11)
    vel = np.zeros((11, 2, 3))
    vel[:, 0] = [3.0, 4.0, 0.0]  # |v| = 5
    vel[:, 1, 2] = 5.0
    res = make_result(t, pos, vel_b=vel, mass=[0.8, 1.2])
    # Closed forms evaluated in floating point: round-off only.
    np.testing.assert_allclose(metrics.kinetic_energy(res), 0.5 * (0.8 + 1.2) * 25.0, rtol=1e-12,
                               atol=0)
    np.testing.assert_allclose(metrics.kinetic_energy(res, per_drone=True)[:, 1], 15.0,
                               rtol=1e-12, atol=0)
    pe = metrics.potential_energy(res, per_drone=True)
    np.testing.assert_allclose(pe[:, 0], 0.8 * G * 10.0, rtol=1e-12, atol=0)
    np.testing.assert_allclose(pe[:, 1], 1.2 * G * pos[:, 1, 2], rtol=1e-12, atol=0)
    np.testing.assert_allclose(metrics.ke_max(res), 25.0, rtol=1e-12, atol=0)


def test_t_pe_of_first_order_climb():
    t = np.arange(0.0, 20.0 + 5e-4, 1e-3)
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 2] = 10.0 * (1.0 - np.exp(-t))
    res = make_result(t, pos)
    # PE / (m g 10) = 1 - e^-t, final value yf = 1 - e^-20; settled where
    # e^-t - e^-20 = 0.02 yf. Interpolation error ~ dt^2/8 = 1.3e-7 s; atol 1e-6 s.
    yf = 1.0 - np.exp(-20.0)
    expected = -np.log(0.02 * yf + np.exp(-20.0))
    np.testing.assert_allclose(metrics.t_pe(res), expected, rtol=0, atol=1e-6)


def test_energy_indices_reproduce_table_4():
    e_ke, e_pe = metrics.energy_indices(40.3168, 54.0619, 7.6156, 4.0202)
    # Table 4 prints 4 (E_KE) and 3 (E_PE) decimals from 4-decimal inputs: half a unit of the
    # last printed digit.
    np.testing.assert_allclose(e_ke, -14.5638, rtol=0, atol=5e-5)
    np.testing.assert_allclose(e_pe, 47.211, rtol=0, atol=5e-4)


# ------------------------------------------------------------------ distances
def three_drones():
    """A at the origin, B on x = 2 + cos t, C at (0, 5, 0); t in [0, 2 pi], t = pi sampled."""
    t = np.linspace(0.0, 2.0 * np.pi, 2001)  # t[1000] = pi
    pos = np.zeros((t.size, 3, 3))
    pos[:, 1, 0] = 2.0 + np.cos(t)
    pos[:, 2, 1] = 5.0
    return make_result(t, pos, names=["A", "B", "C"])


def test_pair_keys_order():
    assert metrics.pair_keys(["L", "f1", "f2", "f3"]) == [
        "L-f1", "L-f2", "L-f3", "f1-f2", "f1-f3", "f2-f3"]
    assert metrics.pair_keys(["L"]) == []


def test_min_distances_on_known_paths():
    res = three_drones()
    d = metrics.min_distances(res)
    assert list(d) == ["A-B", "A-C", "B-C"]
    # t = pi is a sample, so the minima are attained exactly: round-off only.
    np.testing.assert_allclose([d["A-B"], d["A-C"], d["B-C"]], [1.0, 5.0, np.sqrt(26.0)],
                               rtol=1e-12, atol=0)
    only = metrics.min_distances(res, pairs=[("C", "B")])
    assert list(only) == ["B-C"]
    close = metrics.close_pairs(res, safety_distance_m=2.0)
    assert [c.pair for c in close] == ["A-B"]
    np.testing.assert_allclose([close[0].distance_m, close[0].time_s], [1.0, np.pi], rtol=1e-12,
                               atol=0)  # sample t[1000] is pi to round-off
    assert metrics.close_pairs(res) == []


def test_nominal_distances_from_tree_offsets():
    # L at 0; f1 = L + (1,0,0); f2 = L + (-1,0,0); f3 = f1 + (0,1,0) -> (1,1,0).
    res = make_result(np.arange(2.0), np.zeros((2, 4, 3)), names=["L", "f1", "f2", "f3"],
                      leader=[-1, 0, 0, 1], level=[1, 2, 2, 3],
                      offset=[[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0]])
    d = metrics.nominal_distances(res)
    expected = {"L-f1": 1.0, "L-f2": 1.0, "L-f3": np.sqrt(2), "f1-f2": 2.0, "f1-f3": 1.0,
                "f2-f3": np.sqrt(5)}
    assert list(d) == list(expected)
    # Sums of small integers: round-off only.
    np.testing.assert_allclose(list(d.values()), list(expected.values()), rtol=1e-12, atol=0)


def test_neighbour_pairs_are_edges_and_siblings():
    #        0
    #      1   2
    #    3 4    5
    assert metrics.neighbour_pairs([-1, 0, 0, 1, 1, 2]) == [
        (0, 1), (0, 2), (1, 2), (1, 3), (1, 4), (2, 5), (3, 4)]


@pytest.mark.parametrize("n", [2, 40, 41, 120])  # both code paths (all pairs <= 40 < k-d tree)
def test_min_separation_matches_brute_force(n):
    rng = np.random.default_rng(12345)
    pos = rng.uniform(-5.0, 5.0, size=(30, n, 3))
    res = make_result(np.linspace(0.0, 2.9, 30), pos)
    sep = metrics.min_separation(res)
    brute = np.array([pdist(p).min() for p in pos])
    # Same Euclidean norms computed two ways: round-off only.
    np.testing.assert_allclose(sep.per_sample, brute, rtol=1e-12, atol=0)
    k = int(np.argmin(brute))
    assert sep.time_s == res.t[k]
    np.testing.assert_allclose(sep.distance_m, brute[k], rtol=1e-12, atol=0)
    i, j = (res.names.index(s) for s in sep.pair.split("-"))
    assert i < j
    np.testing.assert_allclose(np.linalg.norm(pos[k, i] - pos[k, j]), brute[k], rtol=1e-12, atol=0)
    sub = metrics.min_separation(res, every=7)
    np.testing.assert_allclose(sub.per_sample, brute[::7], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(sub.t_s, res.t[::7])


def test_min_separation_handles_coincident_drones():
    pos = np.array([[[0.0, 0, 0], [0.0, 0, 0], [3.0, 0, 0]]])
    sep = metrics.min_separation(make_result([0.0], pos, names=["a", "b", "c"]))
    assert (sep.distance_m, sep.pair) == (0.0, "a-b")


def test_min_distances_agrees_with_min_separation_on_known_paths():
    res = three_drones()
    sep = metrics.min_separation(res)
    assert sep.pair == "A-B"
    np.testing.assert_allclose([sep.distance_m, sep.time_s], [1.0, np.pi], rtol=1e-12, atol=0)


# ------------------------------------------------------------------ tracking error
def test_mean_tracking_error_and_level_stats():
    t = np.linspace(0.0, 1.0, 5)
    pos = np.zeros((5, 3, 3))
    sp = np.zeros((5, 3, 3))
    pos[:, 1] = [3.0, 4.0, 0.0]  # 5 m from its setpoint throughout
    pos[:, 2, 2] = np.linspace(0.0, 2.0, 5)  # 0, 0.5, ..., 2: mean 1, max 2, final 2
    res = make_result(t, pos, setpoint=sp, level=[1, 2, 2])
    # Exact small numbers: round-off only.
    np.testing.assert_allclose(metrics.mean_tracking_error(res), [0.0, 5.0, 1.0], rtol=1e-12,
                               atol=1e-15)
    stats = metrics.level_error_stats(res)
    assert set(stats) == {1, 2}
    assert stats[1] == {"mean_m": 0.0, "max_m": 0.0, "final_m": 0.0, "n_drones": 1.0}
    np.testing.assert_allclose([stats[2][k] for k in ("mean_m", "max_m", "final_m", "n_drones")],
                               [3.0, 5.0, 3.5, 2.0], rtol=1e-12, atol=0)


# ------------------------------------------------------------------ Table 8 cost
def test_control_cost_on_constant_hover():
    duration, m = 25.0, 0.8
    t = np.linspace(0.0, duration, 251)
    pos = np.zeros((t.size, 3, 3))
    pos[:, :, 2] = 10.0  # every drone hovers at Z = 10 m
    sp = pos.copy()
    sp[:, 1, 0] += 1.0  # f1 is 1 m short of its setpoint in x
    sp[:, 2, 1] += 2.0  # f2 is 2 m short in y
    u = np.zeros((t.size, 3, 4))
    u[..., 0] = m * G
    res = make_result(t, pos, u=u, setpoint=sp, names=["L", "f1", "f2"], level=[1, 2, 2])
    cost = metrics.control_cost(res)
    q = APPENDIX_B_Q_DIAG
    # Constant integrands: the trapezoid rule is exact, round-off only (rtol 1e-12).
    np.testing.assert_allclose(cost.from_x, q[11] * 100.0 * duration, rtol=1e-12, atol=0)
    # Table 8, L step: 2.55E+06.
    np.testing.assert_allclose(cost.from_x[0], 2.5e6, rtol=1e-12, atol=0)
    np.testing.assert_allclose(cost.from_u, (m * G) ** 2 * duration, rtol=1e-12, atol=0)  # ~1540
    np.testing.assert_allclose(cost.from_e, [0.0, q[12] * 1.0 * duration, q[13] * 4.0 * duration],
                               rtol=1e-12, atol=0)
    np.testing.assert_allclose(cost.total, cost.from_e + cost.from_x + cost.from_u, rtol=1e-12,
                               atol=0)
    per = cost.per_level()
    np.testing.assert_allclose(per[2]["from_e"], (q[12] + 4 * q[13]) * duration / 2, rtol=1e-12,
                               atol=0)
    assert per[2]["n_drones"] == 2.0
    np.testing.assert_allclose(cost.swarm_total(), cost.total.sum(), rtol=1e-12, atol=0)


def test_control_cost_trapezoid_on_linear_ramp():
    # Z = t on [0, 1]: int 1000 Z^2 dt = 1000/3 exactly; trapezoid with step h overestimates by
    # 1000 h^2 / 6 (the rule's exact error for t^2); h = 1e-3. Beyond that, round-off only.
    t = np.linspace(0.0, 1.0, 1001)
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 2] = t
    res = make_result(t, pos)
    np.testing.assert_allclose(metrics.control_cost(res).from_x, 1000 / 3 + 1000 * 1e-6 / 6,
                               rtol=1e-12, atol=0)


# ------------------------------------------------------------------ JSON summary
def test_to_json_metrics_is_plain_json():
    out = metrics.to_json_metrics(three_drones())
    json.dumps(out, allow_nan=False)
    assert set(out) == {"KE_max_J", "t_PE_s", "d_min_m", "min_separation_m", "final_position_m",
                        "mean_error_m", "settled", "unsettled_reason", "time_below_safety_s",
                        "string_stability"}
    assert list(out["d_min_m"]) == ["A-B", "A-C", "B-C"]
    assert out["min_separation_m"]["pair"] == "A-B"
    np.testing.assert_allclose(out["final_position_m"]["B"], [3.0, 0.0, 0.0], rtol=1e-12, atol=0)


def test_to_json_metrics_uses_neighbour_pairs_for_large_swarms():
    n = 60
    leader = [-1] + [(i - 1) // 3 for i in range(1, n)]
    rng = np.random.default_rng(0)
    res = make_result(np.arange(3.0), rng.normal(size=(3, n, 3)), leader=leader,
                      level=[1] * n)
    out = metrics.to_json_metrics(res)
    names = res.names
    expected = [f"{names[i]}-{names[j]}" for i, j in metrics.neighbour_pairs(leader)]
    assert list(out["d_min_m"]) == expected
    json.dumps(out, allow_nan=False)

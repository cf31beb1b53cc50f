"""hiform's plant, laws and closed loop against an independent NumPy reference (issue 11).

The reference (tests/independent_model.py) is written from the paper's equations in a different
formulation (products of elementary rotations, Newton-Euler in vector form, Euler rates by solving
the kinematic matrix, the laws with vectors). hiform is only ever *called* through its public
plant derivative, ``ClosedLoopProblem.rhs`` and ``simulate``; its gain matrices and tuning
numbers are read from the controller objects, and pinned separately to the paper's tables.

Tolerances
----------
* Plant and laws: the two sides evaluate the same algebra in different orders, so they differ
  by a few units of round-off of the *largest term* that enters a component (a 3x3 solve with
  condition number below 20 at |theta| <= 60 deg, a few dozen flops). The bound is
  ``1e-12 * scale`` with ``scale`` the largest magnitude of the compared vector per sample
  (and at least 1): 2e-16 x ~50 leaves a margin of about 100, while a wrong sign, factor or
  term moves a component by O(1) of that scale.
* The closed-loop flight: hiform's fixed-step integrators were measured against Radau at 1e-4 m
  (LQR-I, ETD2) and 5e-5 m (SMC-PD, ROS34PW2) on the paper's formation (tests/test_simulation.py),
  and our Radau at rtol 1e-8 contributes ~1e-7 m; the bound 2e-4 m (the existing tests') is
  2x the integrators' own error and a fifth of the 1e-3 m to which the paper prints distances.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import independent_model as ind
from hiform import simulate
from hiform.control.lqr_integral import LqrIntegral
from hiform.control.smc_pd import SmcPd
from hiform.dynamics import derivatives
from hiform.formation import chain_formation
from hiform.params import PAPER_PARAMS
from hiform.simulation import closed_loop_problem

RTOL = 1e-12


def _close(a, b, rtol=RTOL):
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scale = np.maximum(1.0, np.abs(b).max(axis=-1, keepdims=True))
    err = np.abs(a - b) / scale
    assert err.max() <= rtol, (err.max(), np.unravel_index(err.argmax(), err.shape))


def _random_states(rng, n, angle_deg=60.0, v=5.0, w=3.0, pos=10.0):
    x = np.empty((n, 12))
    x[:, 0:3] = rng.uniform(-v, v, (n, 3))
    x[:, 3:6] = rng.uniform(-w, w, (n, 3))
    x[:, 6:8] = np.deg2rad(rng.uniform(-angle_deg, angle_deg, (n, 2)))
    x[:, 8] = rng.uniform(-np.pi, np.pi, n)
    x[:, 9:12] = rng.uniform(-pos, pos, (n, 3))
    return x


def _table1_row():
    p = ind.TABLE1
    return np.array([p["mass"], p["g"], p["Jx"], p["Jy"], p["Jz"], p["J_mp"], 0.0, p["k_MT"]])


# ------------------------------------------------------------------------ the paper's numbers
def test_hiform_numbers_are_the_papers():
    p = PAPER_PARAMS
    for key, value in ind.TABLE1.items():
        assert getattr(p, key) == value, key
    np.testing.assert_array_equal(PAPER_PARAMS.as_array(), _table1_row())
    smc = SmcPd()
    for level, row in ind.TABLE9.items():
        assert ind.smc_pd_row(smc, level) == row, level
    assert ind.smc_pd_row(smc, 7) == ind.TABLE9[4]  # deeper levels take level 4's row
    assert (smc.lead_zero, smc.lead_pole) == (ind.LEAD_ZERO, ind.LEAD_POLE)
    np.testing.assert_allclose(smc._lead, ind.lead_ss(), rtol=1e-15, atol=0)
    assert tuple(smc.beta) == ind.APPENDIX_A_BETA
    assert tuple(smc.c[1:]) == ind.APPENDIX_A_C[1:]  # c_T is hiform's calibration (13.72)
    lqr = LqrIntegral()
    assert lqr.prefilter_tau_s == ind.APPENDIX_B_TAU_S
    np.testing.assert_allclose(lqr._prefilter, ind.prefilter_ss(ind.APPENDIX_B_TAU_S), rtol=1e-15,
                               atol=0)
    np.testing.assert_array_equal(lqr.q_diag, ind.APPENDIX_B_Q)
    np.testing.assert_array_equal(lqr.r_diag, ind.APPENDIX_B_R)


def test_lqr_gains_solve_the_riccati_equation():
    # hiform's gains (python-control) against our own Riccati solution of Eq. 14 + integrators.
    Kp, Ki = ind.lqr_design()
    g = LqrIntegral().gains
    np.testing.assert_allclose(g.Kp, Kp, rtol=1e-6, atol=1e-8 * np.abs(Kp).max())
    np.testing.assert_allclose(g.Ki, Ki, rtol=1e-6, atol=1e-8 * np.abs(Ki).max())


# ------------------------------------------------------------------------ the plant
def test_plant_derivative_matches_the_independent_model():
    rng = np.random.default_rng(11)
    n = 600
    x = _random_states(rng, n)
    u = np.column_stack([rng.uniform(0.0, 30.0, n), rng.uniform(-0.5, 0.5, (n, 3))])
    p = np.column_stack([rng.uniform(0.3, 3.0, n), rng.uniform(9.0, 10.0, n),
                         rng.uniform(1e-3, 5e-3, (n, 3)), rng.uniform(0.0, 1e-4, n),
                         rng.uniform(0.0, 50.0, n), rng.uniform(0.05, 0.2, n)])
    p[: n // 3, 5:7] = 0.0  # the paper's J_mp = 0 (no gyroscopic term) on a third
    ours = np.array([ind.plant_derivative(x[i], u[i], p[i]) for i in range(n)])
    _close(derivatives(x, u, p), ours)
    # The paper's parameters, and the hover fixed point.
    P = _table1_row()
    _close(derivatives(x, u, P), np.array([ind.plant_derivative(x[i], u[i], P) for i in range(n)]))
    hover = np.zeros(12)
    assert np.abs(ind.plant_derivative(hover, [P[0] * P[1], 0, 0, 0], P)).max() < 1e-15


def test_rotation_is_the_printed_eq5():
    # Our product of elementary rotations against Eq. 5 typed in as printed (third row).
    rng = np.random.default_rng(5)
    for th, ph, ps in rng.uniform(-1.2, 1.2, (50, 3)):
        R = ind.rotation(th, ph, ps)
        row3 = [np.sin(th), -np.cos(th) * np.sin(ph), -np.cos(th) * np.cos(ph)]
        np.testing.assert_allclose(R[2], row3, rtol=0, atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(-1.0)  # left-handed world frame


# ------------------------------------------------------------------------ the laws, in the kernel
def _inverse_plant(F, x, p):
    """The input ``u`` that produced the plant derivative ``F`` (J_mp = 0): Eqs. 1-2 solved."""
    m, g, jx, jy, jz = p[:5]
    v, w = x[0:3], x[3:6]
    J = np.array([jx, jy, jz])
    body = -np.cross(w, v) + g * ind.rotation(x[6], x[7], x[8]).T @ np.array([0, 0, -1.0])
    thrust = m * (body[2] - F[2])
    M = J * F[3:6] + np.cross(w, J * w)
    return np.r_[thrust, M]


def _random_formation_state(rng, prob, near):
    n, ns = prob.z0.shape
    z = np.zeros((n, ns))
    scale = 0.05 if near else 1.0
    z[:, :12] = _random_states(rng, n, angle_deg=60 * scale, v=5 * scale, w=3 * scale, pos=3.0)
    if near:  # close to the setpoints, so that the boundary layers are not all saturated
        for i in range(n):
            ld = prob.leader[i]
            z[i, 9:12] = (z[ld, 9:12] + prob.offset[i] if ld >= 0 else
                          prob.reference_rows(np.array([0.0]))[0][0, 0]) + rng.normal(0, 0.02, 3)
    z[:, 12:] = rng.normal(0.0, 1.0 if not near else 0.05, (n, ns - 12))
    return z


def _independent_from_problem(prob, kind):
    ctrl = prob.controller
    if kind == "lqr":
        law = ind.LqrReference(ctrl.gains.Kp, ctrl.gains.Ki, ctrl.prefilter_tau_s)
        pd = None
    else:
        law = ind.smc_from_controller(ctrl)
        pd = [ind.smc_pd_row(ctrl, lv) for lv in prob.level]
    return law, pd


@pytest.mark.parametrize("controller,kind", [("lqr-i", "lqr"), ("smc-pd", "smc")])
@pytest.mark.parametrize("n_drones", [1, 3])
def test_law_in_the_kernel_matches_the_independent_law(controller, kind, n_drones):
    """``ClosedLoopProblem.rhs`` (plant + law + setpoints of the whole formation) against ours, on
    random states, controller memories and times of the 8-curve reference (random setpoints and
    setpoint velocities for the root; followers take their leader's position + offset and world
    velocity). The input u is recovered from the kernel's plant derivative by inverting Eqs. 1-2."""
    rng = np.random.default_rng(2026 + n_drones)
    prob = closed_loop_problem(chain_formation(n_drones), controller, "eight")
    law, pd = _independent_from_problem(prob, kind)
    plant = prob.plant.params
    n, ns = prob.z0.shape
    saturated = unsaturated = 0
    for k in range(60):
        t = rng.uniform(0.0, 150.0)
        z = _random_formation_state(rng, prob, near=k % 2 == 0)
        F = prob.rhs(t, z.ravel()).reshape(n, ns)
        r, rd, _ = prob.reference_rows(np.array([t]))
        for i in range(n):
            ld = prob.leader[i]
            if ld < 0:
                sp, spd = r[0, 0], rd[0, 0]
            else:
                sp, spd = z[ld, 9:12] + prob.offset[i], ind.world_velocity(z[ld, :12])
            if kind == "lqr":
                u, cdot = law.law(z[i, :12], z[i, 12:], sp, spd, prob.x0_pos[i], ld < 0)
            else:
                u, cdot, s = law.law(z[i, :12], z[i, 12:], sp, spd, pd[i])
                sat = np.abs(s) > law.beta
                saturated += sat.sum()
                unsaturated += (~sat).sum()
            fx = ind.plant_derivative(z[i, :12], u, plant[i])
            _close(F[i, :12], fx)
            _close(F[i, 12:], cdot)
            _close(_inverse_plant(F[i, :12], z[i, :12], plant[i]), u, rtol=1e-10)
    if kind == "smc":  # both branches of Eq. 22 were exercised
        assert saturated > 20 and unsaturated > 20, (saturated, unsaturated)


# ------------------------------------------------------------------------ a whole flight
def _independent_loop(prob, kind):
    law, pd = _independent_from_problem(prob, kind)
    return ind.ClosedLoop(kind, law, prob.leader, prob.offset, prob.x0_pos, prob.plant.params, pd)


@pytest.mark.parametrize("controller,kind,duration_s", [("lqr-i", "lqr", 3.0),
                                                         ("smc-pd", "smc", 3.0)])
def test_flight_matches_radau_on_the_independent_model(controller, kind, duration_s):
    form = chain_formation(3)
    prob = closed_loop_problem(form, controller, "step")
    loop = _independent_loop(prob, kind)
    z0 = loop.initial_state()
    np.testing.assert_allclose(z0, prob.z0.ravel(), rtol=1e-15, atol=0)
    t_eval = np.arange(int(round(duration_s / 0.01)) + 1) * 0.01
    sol = solve_ivp(loop.rhs, (0.0, duration_s), z0, method="Radau", rtol=1e-8, atol=1e-8,
                    t_eval=t_eval, jac_sparsity=prob.jacobian_sparsity())
    assert sol.success, sol.message
    ref = sol.y.T.reshape(len(t_eval), loop.n, loop.ns)
    res = simulate(form, controller, "step", duration_s)
    err = np.abs(res.x[:, :, 9:12] - ref[:, :, 9:12]).max()
    assert err < 2e-4, err
    # The flight went somewhere: the root climbed most of the way to 10 m.
    assert ref[-1, 0, 11] > 5.0


# ------------------------------------------------------------------------ the settling metric
def _settling_time(t, y, fraction=0.02):
    """Last exit from the band |y - y_final| <= fraction |y_final - y_0|, interpolated linearly
    on the band edge it left through (MATLAB's stepinfo definition, the paper's t_PE)."""
    yf, tol = y[-1], fraction * abs(y[-1] - y[0])
    for k in range(len(y) - 2, -1, -1):
        if abs(y[k] - yf) > tol:
            edge = yf + np.sign(y[k] - yf) * tol
            return t[k] + (edge - y[k]) / (y[k + 1] - y[k]) * (t[k + 1] - t[k])
    return t[0]


def test_stepinfo_settling_band_and_final_window():
    from hiform.metrics.stepinfo import final_window_s, stepinfo

    rng = np.random.default_rng(3)
    t = np.arange(2501) * 0.01
    for _ in range(20):
        zeta, wn, gain = rng.uniform(0.2, 0.9), rng.uniform(0.5, 3.0), rng.uniform(1.0, 100.0)
        wd = wn * np.sqrt(1 - zeta**2)
        y = gain * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
        assert stepinfo(t, y).settling_time == pytest.approx(_settling_time(t, y), abs=1e-9)
    # hiform's documented final window: max(1 s, 20 % of the run).
    for d in (1.0, 3.0, 5.0, 25.0, 150.0):
        assert final_window_s(d) == max(1.0, 0.2 * d)

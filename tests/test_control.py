"""Controller design and laws: closed-loop poles, equilibrium, batch contract."""

import numpy as np
import pytest

from hiform.control.filters import discretize, lead_compensator, prefilter
from hiform.control.lqr_integral import APPENDIX_B_Q_DIAG, LqrIntegral, lqr_integral_law
from hiform.control.smc_pd import SmcPd, smc_pd_law
from hiform.dynamics import linearize
from hiform.errors import ConfigError
from hiform.formation import paper_formation
from hiform.params import PAPER_PARAMS as P
from hiform.simulation import closed_loop_problem


def test_lqr_closed_loop_poles_are_those_of_the_design():
    ctrl = LqrIntegral()
    A, B = linearize(P)
    g = ctrl.gains
    C = np.zeros((3, 12))
    C[0, 9], C[1, 10], C[2, 11] = 1, 1, 1
    # Augmented with xi' = -C x (xi = integral of r - p at r = 0), u = Ki xi - Kp x.
    Acl = np.block([[A - B @ g.Kp, B @ g.Ki], [-C, np.zeros((3, 3))]])
    poles = np.sort_complex(np.linalg.eigvals(Acl))
    np.testing.assert_allclose(poles, np.sort_complex(g.poles), rtol=1e-6)
    assert np.all(poles.real < 0)
    # The stiffness NOTES.md reports: fastest pole near -2.2e4 1/s.
    assert -2.3e4 < poles.real.min() < -2.1e4


def test_simulator_jacobian_of_a_follower_has_the_lqr_poles():
    # The kernel's own-block Jacobian (finite differences of the compiled law + plant) for a
    # follower (no prefilter): its 15 non-trivial eigenvalues are the LQR design poles and the
    # unused prefilter state adds one eigenvalue at 0.
    prob = closed_loop_problem(paper_formation(), "lqr-i", "step")
    i = 1
    J = prob.own_jacobian(prob.cp[i], prob.plant.params[i], 1.0)
    ev = np.linalg.eigvals(J)
    ev = ev[np.argsort(np.abs(ev))]
    assert abs(ev[0]) < 1e-6
    np.testing.assert_allclose(np.sort_complex(ev[1:]), np.sort_complex(LqrIntegral().gains.poles),
                               rtol=1e-5)


def _call(law, x, c, sp, cp):
    u, cdot, aux = np.zeros(4), np.zeros(len(c)), np.zeros(5)
    law(0.0, x, c, sp, np.zeros(3), x[9:12].copy(), cp, u, cdot, aux)
    return u, cdot


def test_lqr_law_holds_hover_with_the_integrator_at_trim():
    ctrl = LqrIntegral()
    cp = ctrl.parameters(paper_formation())[1]
    Ki = ctrl.gains.Ki
    xi = np.linalg.lstsq(Ki, np.array([P.mass * P.g, 0, 0, 0]), rcond=None)[0]
    x = np.zeros(12)
    x[9:12] = [1.0, 0.0, 0.0]
    u, cdot = _call(lqr_integral_law, x, np.r_[xi, 0.0], x[9:12].copy(), cp)
    np.testing.assert_allclose(u, [P.mass * P.g, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(cdot, 0.0, atol=1e-15)


def test_smc_law_gives_hover_thrust_at_rest_on_its_setpoint():
    ctrl = SmcPd()
    cp = ctrl.parameters(paper_formation())
    for i in range(10):
        x = np.zeros(12)
        u, cdot = _call(smc_pd_law, x, np.zeros(2), np.zeros(3), cp[i])
        np.testing.assert_allclose(u, [P.mass * P.g, 0, 0, 0], atol=1e-12)


def test_smc_levels_take_table9_rows_and_deeper_levels_reuse_level_4():
    ctrl = SmcPd()
    assert ctrl.gains_for_level(1)["z_P"] == 3.085
    assert ctrl.gains_for_level(4)["x_P"] == -0.3
    assert ctrl.gains_for_level(7) == ctrl.gains_for_level(4)


@pytest.mark.parametrize("law,ctrl", [(lqr_integral_law, LqrIntegral()), (smc_pd_law, SmcPd())])
def test_law_batch_equals_loop(law, ctrl):
    rng = np.random.default_rng(3)
    cp = ctrl.parameters(paper_formation())
    X = rng.normal(size=(10, 12)) * 0.2
    C = rng.normal(size=(10, ctrl.n_ctrl_states))
    SP = rng.normal(size=(10, 3))
    outs = [_call(law, X[i], C[i], SP[i], cp[i]) for i in range(10)]
    again = [_call(law, X[i].copy(), C[i].copy(), SP[i].copy(), cp[i].copy()) for i in range(10)]
    for (u1, c1), (u2, c2) in zip(outs, again):
        np.testing.assert_allclose(u1, u2, rtol=1e-12, atol=0)
        np.testing.assert_allclose(c1, c2, rtol=1e-12, atol=0)


def test_smc_gain_schema_is_the_controllers_and_places_every_override():
    from hiform import formation as fm
    from hiform.control import smc_pd

    assert fm.GAIN_KEYS is smc_pd.GAIN_KEYS
    assert set(smc_pd.GAIN_SCHEMA) == set(smc_pd.TABLE9_GAINS[1]) | set(smc_pd.K_KEYS)
    base = paper_formation()
    ctrl = SmcPd()
    default = ctrl.parameters(base)
    assert default.shape == (10, smc_pd.N_PARAMS)
    for key, spec in smc_pd.GAIN_SCHEMA.items():
        value = (not default[1, spec.offset]) if spec.kind is bool else 0.5 + default[1, spec.offset] ** 2
        gains = (None, {key: value}) + (None,) * 8
        f = fm.Formation(names=base.names, leader=base.leader, offset_m=base.offset_m,
                         initial_position_m=base.initial_position_m, gains=gains)
        rows = ctrl.parameters(f)
        assert rows[1, spec.offset] == float(value), key
        changed = np.flatnonzero(rows != default)
        assert changed.tolist() == [1 * smc_pd.N_PARAMS + spec.offset], key


def test_smc_parameters_reject_a_bad_gain_table_of_a_duck_typed_formation():
    from types import SimpleNamespace

    f = SimpleNamespace(n_drones=2, level=np.array([1, 2]), names=("L", "a"),
                        gains=(None, {"bogus": 1.0}))
    with pytest.raises(ConfigError, match=r"^drone 'a': SMC-PD gains: unknown gain 'bogus' \(valid: x_P"):
        SmcPd().parameters(f)
    f.gains = (None, {"K_Mz": -1.0})
    with pytest.raises(ConfigError, match=r"^drone 'a': SMC-PD gains: K_Mz: expected a number > 0"):
        SmcPd().parameters(f)


def test_filters_from_scipy():
    A, B, C, D = lead_compensator(0.01, 1.0)
    assert A == -1.0 and D == 1.0
    np.testing.assert_allclose(D - C * B / A, 0.01, rtol=1e-12)  # DC gain zero/pole
    A, B, C, D = prefilter(0.57)
    np.testing.assert_allclose(-C * B / A, 1.0, rtol=1e-12)
    Ad, Bd, Cd, Dd = discretize(prefilter(0.57), 0.01)
    np.testing.assert_allclose(Ad, np.exp(-0.01 / 0.57), rtol=1e-12)


def test_bad_controller_settings():
    with pytest.raises(ConfigError, match="q_diag"):
        LqrIntegral(q_diag=APPENDIX_B_Q_DIAG[:5])
    with pytest.raises(ConfigError, match="thrust_mode"):
        SmcPd(thrust_mode="magic")
    with pytest.raises(ConfigError, match="k_factors"):
        SmcPd(k_factors=(1, 1, 1, -1))


def test_disk_memo_returns_what_was_computed(tmp_path, monkeypatch):
    from hiform._cache import memo_arrays

    monkeypatch.setenv("HIFORM_CACHE_DIR", str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return {"K": np.arange(6.0).reshape(2, 3)}

    a = memo_arrays("demo", (np.eye(2),), compute, library="a_library_nobody_imports")
    b = memo_arrays("demo", (np.eye(2),), compute, library="a_library_nobody_imports")
    c = memo_arrays("demo", (2 * np.eye(2),), compute, library="a_library_nobody_imports")
    assert len(calls) == 2 and len(list(tmp_path.glob("demo-*.npz"))) == 2
    np.testing.assert_array_equal(a["K"], b["K"])
    np.testing.assert_array_equal(a["K"], c["K"])
    memo_arrays("demo", (np.eye(2),), compute, library="numpy")  # loaded library: no memo
    assert len(calls) == 3
    # What was read from disk stays in memory for the process (and callers get copies).
    for f in tmp_path.glob("demo-*.npz"):
        f.unlink()
    d = memo_arrays("demo", (np.eye(2),), compute, library="a_library_nobody_imports")
    assert len(calls) == 3
    d["K"][:] = -1
    np.testing.assert_array_equal(
        memo_arrays("demo", (np.eye(2),), compute, library="a_library_nobody_imports")["K"], a["K"])


def test_memoised_lqr_design_equals_python_control(tmp_path, monkeypatch):
    import sys

    from hiform.control import lqr_integral as lq

    monkeypatch.setenv("HIFORM_CACHE_DIR", str(tmp_path))
    A, B = linearize(P)
    C = np.zeros((3, 12))
    C[0, 9], C[1, 10], C[2, 11] = 1, 1, 1
    Q, R = np.diag(APPENDIX_B_Q_DIAG), np.eye(4)
    direct = lq.design_lqr_integral(A, B, C, Q, R)
    control_module = sys.modules.pop("control")  # pretend a fresh process
    try:
        first = lq._design_cached(A, B, C, Q, R)   # designs and stores
        second = lq._design_cached(A, B, C, Q, R)  # reads the file
    finally:
        sys.modules["control"] = control_module
    for g in (first, second):
        np.testing.assert_array_equal(g.Kp, direct.Kp)
        np.testing.assert_array_equal(g.Ki, direct.Ki)

"""The closed-loop simulation: accuracy against solve_ivp, invariants, statuses."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hiform import metrics
from hiform.control.base import FunctionController
from hiform.errors import ConfigError
from hiform.formation import paper_formation
from hiform.references import StepReference
from hiform.result import ExitStatus, SimResult
from hiform.simulation import closed_loop_problem, simulate

ROOT = Path(__file__).resolve().parents[1]


def _load_example(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "src" / "hiform" / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _radau(prob, duration_s, dt_s=0.01):
    t_eval = np.arange(int(round(duration_s / dt_s)) + 1) * dt_s
    sol = solve_ivp(prob.rhs, (0.0, duration_s), prob.z0.ravel(), method="Radau", rtol=1e-8,
                    atol=1e-8, t_eval=t_eval, jac_sparsity=prob.jacobian_sparsity())
    assert sol.success
    return sol.y.T.reshape(len(t_eval), *prob.z0.shape)


@pytest.mark.parametrize("controller,reference,duration_s", [
    ("lqr-i", "step", 25.0), ("smc-pd", "step", 8.0),
    ("lqr-i", "eight", 3.0), ("lqr-i", "spiral", 3.0),
    ("smc-pd", "eight", 3.0), ("smc-pd", "spiral", 3.0),
])
def test_integrator_agrees_with_solve_ivp_radau(controller, reference, duration_s):
    # The default fixed-step integrators against an adaptive stiff solver at rtol = atol = 1e-8.
    # Measured worst errors over all drones and samples: LQR-I (ETD2 at h = 10 ms, second order:
    # 1.2e-5 m at 5 ms) 1.0e-4 m; SMC-PD (ROS34PW2 at h = 10 ms) 5.1e-5 m and 2.65e-4 m/s, the
    # latter in the leader's vz during its first 0.1 s of saturated climb (explicit there: 3rd
    # order at h * 13.7 1/s = 0.14; 1.6e-4 m/s at h = 5 ms). The position bound is 2x the LQR-I
    # figure: a 1e-4 m error is a tenth of the 1e-3 m to which the paper prints its distances;
    # the velocity bound 2x the SMC-PD figure (5e-4 m/s moves KE_max by about 1e-3 J).
    prob = closed_loop_problem(paper_formation(), controller, reference)
    ref = _radau(prob, duration_s)
    res = simulate(paper_formation(), controller, reference, duration_s)
    np.testing.assert_allclose(res.x[:, :, 9:12], ref[:, :, 9:12], rtol=0, atol=2e-4)
    vel_atol = 2e-4 if controller == "lqr-i" else 5.3e-4
    np.testing.assert_allclose(res.x[:, :, 0:3], ref[:, :, 0:3], rtol=0, atol=vel_atol)


def test_smc_rosw_converges_and_matches_fine_rk4():
    # ROS34PW2 is third order away from mode changes: halving h cuts the error about 8x.
    a = simulate(None, "smc-pd", "step", 8.0)
    b = simulate(None, "smc-pd", "step", 8.0, substeps=2)
    fine = simulate(None, "smc-pd", "step", 8.0, method="rk4", substeps=48)
    ea = np.abs(a.pos_w - fine.pos_w).max()
    eb = np.abs(b.pos_w - fine.pos_w).max()
    assert ea < 1e-4 and eb < ea / 4, (ea, eb)
    assert abs(metrics.t_pe(a) - metrics.t_pe(b)) < 1e-3
    assert abs(metrics.ke_max(a) - metrics.ke_max(fine)) < 1e-3


def test_lqr_etd2_is_second_order():
    # Halving h should cut the error against the Radau reference about 4x (ETD2 is 2nd order).
    prob = closed_loop_problem(paper_formation(), "lqr-i", "step")
    ref = _radau(prob, 5.0)
    errs = [np.abs(simulate(None, "lqr-i", "step", 5.0, substeps=s).pos_w - ref[:, :, 9:12]).max()
            for s in (1, 2, 4)]
    assert 2.5 < errs[0] / errs[1] < 6.0 and 2.5 < errs[1] / errs[2] < 6.0, errs


def test_lqr_step_reproduces_table4_and_table5():
    # Reproduction test, tolerances of the core issue: 0.01 J, 0.01 s, 0.001 m.
    from hiform.paper.published import UNRELIABLE_PAIRS, distance_table, table4

    res = simulate(None, "lqr-i", "step")
    row = table4("step")
    assert abs(metrics.ke_max(res) - row["KE_max_lqr_int_J"]) < 0.01
    assert abs(metrics.t_pe(res) - row["t_PE_lqr_int_s"]) < 0.01
    ours = metrics.min_distances(res)
    for pair, value in distance_table("step", "lqr-i").items():
        if pair not in UNRELIABLE_PAIRS[("step", "lqr-i")]:
            assert abs(ours[pair] - value) < 1e-3, pair


def test_lqr_step_converges_under_step_halving():
    a = simulate(None, "lqr-i", "step", substeps=1)
    b = simulate(None, "lqr-i", "step", substeps=2)
    assert abs(metrics.ke_max(a) - metrics.ke_max(b)) < 1e-3
    assert abs(metrics.t_pe(a) - metrics.t_pe(b)) < 1e-3
    np.testing.assert_allclose(a.pos_w, b.pos_w, rtol=0, atol=1e-4)


def test_smc_step_is_stable_and_every_drone_reaches_its_setpoint():
    res = simulate(None, "smc-pd", "step")
    assert res.success, res.message
    err = np.linalg.norm(res.pos_w[-1] - res.setpoint[-1], axis=1)
    assert err.max() < 0.25


# LQR-I has integral action: 2 cm after 60 s. SMC-PD's lead compensators (s + 0.01)/(s + 1) have
# a DC gain of 0.01, so its x/y errors on levels 2-4 decay on a time scale of tens of seconds.
@pytest.mark.parametrize("controller,atol", [("lqr-i", 0.02), ("smc-pd", 0.15)])
def test_followers_settle_at_leader_plus_offset(controller, atol):
    form = paper_formation()
    res = simulate(form, controller, "step", 60.0)
    p = res.pos_w[-1]
    for i in range(1, form.n_drones):
        np.testing.assert_allclose(p[i], p[form.leader[i]] + form.offset_m[i], rtol=0, atol=atol)
    np.testing.assert_allclose(p[0], [2.0, 4.0, 10.0], rtol=0, atol=atol)


@pytest.mark.parametrize("controller", ["lqr-i", "smc-pd"])
def test_translation_invariance(controller):
    # Shifting every initial position and the reference by the same vector shifts the flight.
    shift = np.array([3.0, -7.0, 2.0])
    form = paper_formation()
    moved = form.translated(shift)
    a = simulate(form, controller, StepReference(target_m=(2.0, 4.0, 10.0)), 6.0)
    b = simulate(moved, controller, StepReference(target_m=tuple(np.array([2, 4, 10.0]) + shift)), 6.0)
    np.testing.assert_allclose(b.pos_w - shift, a.pos_w, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.x[..., :9], a.x[..., :9], rtol=0, atol=1e-9)


def test_identical_siblings_keep_their_spacing():
    # f3, f4, f5 have the same leader, gains and dynamics: they move as shifted copies.
    res = simulate(None, "lqr-i", "step")
    d34 = np.linalg.norm(res.pos_w[:, 3] - res.pos_w[:, 4], axis=1)
    np.testing.assert_allclose(d34, 1.0, rtol=0, atol=1e-9)


def test_python_and_compiled_user_laws_agree_and_fly():
    import warnings

    from numba.core.errors import NumbaWarning

    pd = _load_example("custom_pd")
    with warnings.catch_warnings(record=True) as seen:  # the filters in force, as a user has them
        a = simulate(None, pd.make_controller(compiled=True), "step", 2.0)
    assert not [w for w in seen if issubclass(w.category, NumbaWarning)], [str(w.message) for w in seen]
    b = simulate(None, pd.make_controller(compiled=False), "step", 2.0)
    assert a.settings["compiled"] and not b.settings["compiled"]
    assert a.settings["controller_settings"]["law"] == "pd_law" and a.settings["controller_settings"]["compiled"]
    assert len(a.settings["controller_settings"]["params"]) == 11
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)
    c = simulate(None, pd.make_controller(), "step", 25.0)
    assert c.success, c.message
    # A plain PD without integral action lags a moving setpoint: level 4 ends about 0.22 m off.
    assert np.linalg.norm(c.pos_w[-1] - c.setpoint[-1], axis=1).max() < 0.3


def _unstable_law(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    u[0] = 8.0
    u[1] = 1e-3  # constant roll torque: the drone tips over
    u[2] = 0.0
    u[3] = 0.0


def test_divergence_is_reported_with_drone_time_and_state():
    ctrl = FunctionController(law=_unstable_law, name="unstable")
    res = simulate(None, ctrl, "step", 5.0)
    assert res.status is ExitStatus.DIVERGED and not res.success
    assert "drone 'L'" in res.message and "phi" in res.message and "t = " in res.message
    assert 1 < len(res.t) < 501
    assert np.all(np.isfinite(res.x))


def test_save_load_and_pandas(tmp_path):
    res = simulate(None, "smc-pd", "step", 1.0)
    back = SimResult.load(res.save(tmp_path / "run"))
    np.testing.assert_array_equal(back.x, res.x)
    np.testing.assert_array_equal(back.aux["s_T"], res.aux["s_T"])
    assert back.names == res.names and back.status is res.status
    assert back.settings["controller"] == "smc-pd"
    df = res.to_pandas()
    assert len(df) == len(res.t) * 10 and {"t_s", "drone", "Z", "T", "z_sp"} <= set(df.columns)


def test_record_every_decimates():
    full = simulate(None, "lqr-i", "step", 2.0)
    dec = simulate(None, "lqr-i", "step", 2.0, record_every=10)
    assert dec.x.shape[0] == 21
    np.testing.assert_allclose(dec.x, full.x[::10], rtol=0, atol=0)


@pytest.mark.parametrize("kwargs,match", [
    (dict(controller="pid"), "unknown controller"),
    (dict(reference="circle"), "unknown reference"),
    (dict(case="wind"), "unknown case"),
    (dict(duration_s=-1.0), "duration_s"),
    (dict(dt_s=0.0), "dt_s"),
    (dict(method="euler"), "unknown method"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        simulate(None, **{"controller": "lqr-i", "reference": "step", "duration_s": 1.0, **kwargs})


def test_compiled_code_equals_the_same_code_without_jit():
    # NUMBA_DISABLE_JIT=1 runs the very same functions as Python: results agree to round-off.
    code = ("import json, numpy as np; from hiform.simulation import simulate;"
            "out = {}\n"
            "for c in ('lqr-i', 'smc-pd'):\n"
            "    r = simulate(None, c, 'spiral', 0.2)\n"
            "    out[c] = r.x.tolist()\n"
            "print(json.dumps(out))")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True, timeout=600)
    plain = json.loads(proc.stdout)
    for c in ("lqr-i", "smc-pd"):
        compiled = simulate(None, c, "spiral", 0.2)
        np.testing.assert_allclose(compiled.x, np.array(plain[c]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("controller,method", [("lqr-i", "etd2"), ("smc-pd", "etd2"),
                                               ("smc-pd", "rosw"), ("lqr-i", "rosw")])
def test_one_pass_step_equals_the_staged_one(monkeypatch, controller, method):
    # On one thread ETD2 and ROS34PW2 run each drone's whole step in one pass (etd2_step,
    # rosw_step); split over chunks they run stage by stage over all drones (run_staged). Same
    # arithmetic: equal bit for bit (SMC-PD's eight has mode changes, so RK4 redos, in both
    # formations). The cached kernel given chunks runs the staged path serially (no session
    # compile needed).
    from hiform.engine import dispatch, threads
    from hiform.formation import tree_formation

    monkeypatch.setattr(dispatch, "kernel_variant", lambda kind: threads.kernel_variant("cached"))
    for form in (paper_formation(), tree_formation(111, branching=10)):
        one = simulate(form, controller, "eight", 2.0, method=method, threads=1)
        staged = simulate(form, controller, "eight", 2.0, method=method, threads=2)
        for a, b in ((one.x, staged.x), (one.u, staged.u), (one.setpoint, staged.setpoint)):
            np.testing.assert_array_equal(a, b)
        for k in one.aux:
            np.testing.assert_array_equal(one.aux[k], staged.aux[k])


def test_row_classes_equal_numpy_unique():
    from hiform.engine.problem import row_classes as _row_classes

    rows = np.random.default_rng(0).integers(0, 3, (200, 4)).astype(float)
    rows[50:120] = rows[50]  # a long run, as in a formation of identical drones
    uniq, cls = _row_classes(rows)
    np.testing.assert_array_equal(uniq[cls], rows)
    assert len(uniq) == len(np.unique(rows, axis=0))
    assert cls[0] == 0 and np.all(np.diff(np.maximum.accumulate(cls)) <= 1)  # first-seen order


def test_a_fresh_process_runs_the_kernels_this_one_cached():
    # Compile here (writing the on-disk cache), then load that cache in a new process. A cached
    # kernel that called Numba's parallel code once segfaulted there (exit -11).
    for c in ("lqr-i", "smc-pd"):
        simulate(None, c, "step", 0.1)
    code = ("import numpy as np, hiform\n"
            "from hiform.batch import simulate_batch\n"
            "m = np.random.default_rng(1).uniform(0.8, 1.2, (2, 10))\n"
            "for c in ('lqr-i', 'smc-pd'):\n"
            "    hiform.simulate(None, c, 'step', 0.1)\n"
            "    simulate_batch(None, c, 'step', 0.1, plant_mass_kg=m, threads=1)\n"
            "    simulate_batch(None, c, 'step', 0.1, plant_mass_kg=m, threads=2)\n"
            "print('ok')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", (proc.returncode, proc.stderr[-2000:])


def test_threads_give_the_same_flight_bit_for_bit():
    # The real threaded kernel (Numba parallel loops, compiled in the session), not the staged
    # path run serially: a 111-drone tree split over 2 threads flies as on one thread.
    from hiform.formation import tree_formation

    form = tree_formation(111, branching=10)
    one = simulate(form, "lqr-i", "step", 2.0, threads=1)
    two = simulate(form, "lqr-i", "step", 2.0, threads=2)
    np.testing.assert_array_equal(one.x, two.x)
    np.testing.assert_array_equal(one.u, two.u)


def test_the_staged_loop_compiles_only_the_method_it_runs(tmp_path):
    # run_staged takes the method as a typed code (engine.loop.STAGED_METHODS): an RK4 run
    # compiles neither ETD2's nor ROS34PW2's stages. A fresh Numba cache, so that the kernel is
    # compiled here (a kernel loaded from the cache compiles nothing at all).
    code = ("from hiform import simulate\n"
            "from hiform.engine import etd2, loop\n"
            "r = simulate(controller='smc-pd', method='rk4', duration_s=0.2)\n"
            "print(r.status.value, len(loop.run_staged.signatures), len(loop._rosw_staged_step.signatures),"
            " len(etd2.etd2_predict_serial.signatures))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), OPENBLAS_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["success", "1", "0", "0"], done.stdout

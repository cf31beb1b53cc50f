"""The actuator model (hiform.conditions.rotors) against closed forms: a rotor's step response,
saturation below hover thrust, the mixer's round trip, keyed noise, and the ideal plant bit for bit."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from hiform import simulate
from hiform.conditions import Conditions, Rotors
from hiform.control.base import FunctionController
from hiform.errors import ConfigError
from hiform.formation import load_formation
from hiform.outcome import Outcome


def _rotors(**kw):
    return Conditions(rotors=Rotors(**kw))

SOLO = """
[[drone]]
name = "L"
initial_position_m = [0.0, 0.0, 0.0]
"""


@numba.njit
def _constant_thrust(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    u[0] = cp[0]
    u[1] = 0.0
    u[2] = 0.0
    u[3] = 0.0


def _solo(tmp_path):
    path = tmp_path / "solo.toml"
    path.write_text(SOLO)
    return load_formation(path)


@pytest.mark.parametrize("tau_s", [0.02, 0.1])
def test_a_rotor_step_follows_one_minus_exp(tmp_path, tau_s):
    # a constant 12 N command from rest: each rotor's thrust is 3 (1 - e^{-t/tau}), so without a
    # ground z'' = 12 (1 - e^{-t/tau}) / m - g and
    # z(t) = (12/m - g) t^2 / 2 - (12/m) tau (t - tau (1 - e^{-t/tau}))
    thrust, m, g = 12.0, 0.8, 9.81
    ctrl = FunctionController(law=_constant_thrust, params=[thrust], n_ctrl_states=0, name="constant-thrust")
    r = simulate(_solo(tmp_path), ctrl, "step", 1.0, control_rate_hz=1000, conditions=_rotors(tau_s=tau_s))
    t = r.t
    z = (thrust / m - g) * t**2 / 2 - thrust / m * tau_s * (t - tau_s * (1 - np.exp(-t / tau_s)))
    # RK4 on a force known in closed form within each 1 ms step: Simpson's error, (h/tau)^4 ~ 6e-6
    np.testing.assert_allclose(r.pos_w[:, 0, 2], z, rtol=0, atol=1e-9)
    # and without the lag, the plain parabola
    r0 = simulate(_solo(tmp_path), ctrl, "step", 1.0, control_rate_hz=1000, conditions=_rotors(thrust_to_weight=10.0))
    np.testing.assert_allclose(r0.pos_w[:, 0, 2], (thrust / m - g) * t**2 / 2, rtol=0, atol=1e-9)


def test_below_hover_thrust_the_drone_cannot_climb_and_the_run_says_so():
    # thrust-to-weight 0.9: four rotors at full thrust cannot hold the weight; on the ground the
    # formation rests there, commanding ever more, and the run ends unsettled far from its setpoint
    r = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, ground=True,
                 conditions=_rotors(thrust_to_weight=0.9))
    assert np.all(r.pos_w[..., 2] == 0.0)
    assert r.outcome is Outcome.UNSETTLED and r.exit_status != 0
    assert r.converged is False
    # with 2.5, the same run climbs (and the ideal plant's command exceeds it at first: saturated)
    up = simulate(None, "lqr-i", "step", 10.0, control_rate_hz=100, ground=True,
                  conditions=_rotors(thrust_to_weight=2.5))
    assert up.pos_w[-1, :, 2].min() > 5.0


def test_unbounded_instant_noiseless_rotors_are_the_ideal_plant_bit_for_bit():
    ideal = simulate(None, "smc-pd", "step", 5.0, control_rate_hz=100, faults=["f3@2:motor-off"])
    same = simulate(None, "smc-pd", "step", 5.0, control_rate_hz=100, faults=["f3@2:motor-off"],
                    conditions=_rotors(thrust_to_weight=math.inf, tau_s=0.0, noise=0.0))
    for a, b in ((ideal.x, same.x), (ideal.u, same.u), (ideal.setpoint, same.setpoint)):
        assert np.array_equal(a, b)


def test_the_mixer_round_trip_is_the_ideal_plant_to_round_off():
    # rotors that never saturate (T/W 1e6) and follow at once: the mixer and its inverse give back
    # the commanded input to round-off; the runs agree to far below a millimetre
    ideal = simulate(None, "lqr-i", "step", 5.0, control_rate_hz=100)
    mixed = simulate(None, "lqr-i", "step", 5.0, control_rate_hz=100, conditions=_rotors(thrust_to_weight=1e6))
    np.testing.assert_allclose(mixed.x, ideal.x, rtol=0, atol=1e-9)


def test_rotor_noise_is_keyed_by_the_seed():
    kw = dict(control_rate_hz=100, conditions=_rotors(thrust_to_weight=3.0, tau_s=0.03, noise=0.05))
    a = simulate(None, "lqr-i", "step", 3.0, seed=7, **kw)
    b = simulate(None, "lqr-i", "step", 3.0, seed=7, **kw)
    c = simulate(None, "lqr-i", "step", 3.0, seed=8, **kw)
    assert np.array_equal(a.x, b.x) and not np.array_equal(a.x, c.x)
    quiet = simulate(None, "lqr-i", "step", 3.0, seed=7, control_rate_hz=100,
                     conditions=_rotors(thrust_to_weight=3.0, tau_s=0.03))
    dev = np.abs(a.pos_w - quiet.pos_w).max()
    assert 1e-6 < dev < 0.5, dev  # noise moves the drones, a little


@pytest.mark.parametrize("kwargs,needle", [(dict(thrust_to_weight=0.0), "thrust_to_weight"),
                                           (dict(tau_s=-0.1), "tau_s"), (dict(noise=float("nan")), "noise"),
                                           (dict(mixer="hex"), "mixer"), (dict(tau_s="0.1"), "tau_s")])
def test_bad_rotor_settings_are_one_line_errors(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        Rotors(**kwargs)


def test_rotors_need_a_control_rate():
    with pytest.raises(ConfigError, match="sampled-data"):
        simulate(None, "lqr-i", "step", 1.0, conditions=_rotors(thrust_to_weight=3.0))

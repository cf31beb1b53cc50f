"""The downwash (hiform.conditions.downwash) against momentum theory and the round jet, the loop's
force against the model's curve, zero out of range, and the paper's formation with it on and off."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numba
import numpy as np
import pytest

from hiform import simulate
from hiform.conditions import Conditions, Downwash
from hiform.conditions.downwash import AIR_DENSITY, downwash_force, induced_velocity
from hiform.control.base import FunctionController
from hiform.formation import load_formation

M, G = 0.8, 9.81


@numba.njit
def _hover_thrust(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    u[0] = cp[0]
    u[1] = 0.0
    u[2] = 0.0
    u[3] = 0.0


def _pair(tmp_path, dz, d):
    path = tmp_path / "pair.toml"
    path.write_text(f"""
[[drone]]
name = "up"
initial_position_m = [0.0, 0.0, {10.0 + dz}]

[[drone]]
name = "low"
leader = "up"
offset_m = [{d}, 0.0, {-dz}]
initial_position_m = [{d}, 0.0, 10.0]
""")
    return load_formation(path)


def test_momentum_theory_and_the_round_jet():
    dw = Downwash()
    T = M * G
    # v_i = sqrt(T / (2 rho A)), A the four discs: 4.0 m/s for the hovering paper drone
    assert induced_velocity(T, dw) == pytest.approx(math.sqrt(T / (2 * AIR_DENSITY * 4 * math.pi * 0.127**2)))
    assert induced_velocity(T, dw) == pytest.approx(3.98, abs=0.01)
    # the jet's momentum flux rho u^2 over a plane below is the thrust, at any depth (Gaussian
    # u = u_c exp(-d^2/b^2), u_c = sqrt(2 T / (rho pi)) / b)
    R = dw.disc_radius_m
    r = np.linspace(0, 20, 400_001)
    for dz in (0.0, 1.0, 5.0):
        b = R + dw.spread * dz
        u = math.sqrt(2 * T / (AIR_DENSITY * math.pi)) / b * np.exp(-r**2 / b**2)
        assert np.trapezoid(AIR_DENSITY * u**2 * 2 * math.pi * r, r) == pytest.approx(T, rel=1e-6)
        if dz == 0.0:  # the far wake's 2 v_i of momentum theory at the disc
            assert u[0] == pytest.approx(2 * induced_velocity(T, dw), rel=1e-12)
    # far below, the centreline decays as B d / z with B = 1 / (sqrt(2) c): 6.3, round jets 5.8 (Pope)
    assert 1 / (math.sqrt(2) * dw.spread) == pytest.approx(5.8, rel=0.1)


def test_the_force_curve_is_the_intercepted_momentum_flux():
    dw = Downwash()
    T, R = 10.0, dw.disc_radius_m
    # on the axis: the Gaussian's momentum flux through the lower disc, integrated
    for dz in (0.3, 1.0, 4.0):
        b = R + dw.spread * dz
        r = np.linspace(0, R, 200_001)
        flux = np.trapezoid(2 * T / (math.pi * b**2) * np.exp(-2 * r**2 / b**2) * 2 * math.pi * r, r)
        assert downwash_force(T, dz, 0.0, dw) == pytest.approx(flux, rel=1e-8)
    # zero above, beyond the range and beyond 3 b aside; smaller further aside
    assert downwash_force(T, -0.5, 0.0, dw) == 0.0 and downwash_force(T, 10.5, 0.0, dw) == 0.0
    b = R + dw.spread * 1.0
    assert downwash_force(T, 1.0, 3.01 * b, dw) == 0.0 and downwash_force(T, 1.0, 2.99 * b, dw) > 0.0
    assert downwash_force(T, 1.0, 0.2, dw) < downwash_force(T, 1.0, 0.1, dw) < downwash_force(T, 1.0, 0.0, dw)


@pytest.mark.parametrize("dz,d", [(0.5, 0.0), (1.0, 0.2), (2.0, 0.5), (3.0, 0.0), (1.0, 2.0), (12.0, 0.0)])
def test_the_loop_pushes_the_lower_drone_down_by_the_models_force(tmp_path, dz, d):
    # two drones at rest, each given exactly its hover thrust: the upper one stays, the lower one
    # falls with the downwash force alone, vz(t) = -F t / m over 10 ms (F changes by far less than
    # 1e-4 of itself as it moves 0.1 mm)
    ctrl = FunctionController(law=_hover_thrust, params=[M * G], n_ctrl_states=0, name="hover")
    r = simulate(_pair(tmp_path, dz, d), ctrl, "step", 0.01, control_rate_hz=1000,
                 conditions=Conditions(downwash=Downwash()))
    f = float(downwash_force(M * G, dz, d))
    vz = (r.pos_w[-1, 1, 2] - r.pos_w[-2, 1, 2]) / 0.01  # one output step: z = -F t^2 / (2 m)
    assert r.pos_w[-1, 0, 2] == 10.0 + dz  # nothing pushes the upper drone
    if f == 0.0:
        assert r.pos_w[-1, 1, 2] == 10.0
    else:
        assert -r.pos_w[-1, 1, 2] + 10.0 == pytest.approx(f / (2 * M) * 0.01**2, rel=1e-3)
        assert vz < 0


def test_the_paper_formation_stays_almost_clear_of_the_downwash():
    # Table 2's offsets are all along x at one altitude: only during the climb, when a drone is
    # briefly above a neighbour 1 m away, does a jet reach it. The paper's step with downwash on
    # moves every drone by less than 2 mm (measured: LQR-I 0.6 mm, SMC-PD at 1 kHz 1.4 mm)
    for ctrl, rate, bound in (("lqr-i", 100, 1e-3), ("smc-pd", 1000, 2e-3)):
        off = simulate(None, ctrl, "step", None, control_rate_hz=rate)
        on = simulate(None, ctrl, "step", None, control_rate_hz=rate, conditions=Conditions(downwash=Downwash()))
        dev = np.abs(on.pos_w - off.pos_w).max()
        assert 0.0 < dev < bound, (ctrl, dev)


def test_cli_preset_outdoor_is_keyed_and_needs_a_rate():
    def run(*extra):
        p = subprocess.run([sys.executable, "-m", "hiform.cli", "run", "--duration", "2", "--json", *extra],
                           capture_output=True, text=True, timeout=300)
        return p

    a = run("--preset", "outdoor", "--rate-hz", "100")
    b = run("--preset", "outdoor", "--rate-hz", "100")
    c = run("--preset", "outdoor", "--rate-hz", "100", "--seed", "1")
    ja, jb, jc = (json.loads(p.stdout) for p in (a, b, c))
    assert ja["final_position_m"] == jb["final_position_m"] != jc["final_position_m"]
    assert ja["sampled"]["conditions"]["air"]["turbulence"] == "moderate"
    bad = run("--preset", "outdoor")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--rate-hz" in bad.stderr
    wind = run("--wind", "1,2", "--rate-hz", "100")
    assert wind.returncode == 2 and "--wind" in wind.stderr

"""SMC-PD reproduction study (hiform.paper.smc_study) and paper-independent physics of SMC-PD."""

import dataclasses
import math

import numpy as np
import pytest

from hiform.control.smc_pd import SMC_OPTIONS, SmcPd
from hiform.paper import smc_study
from hiform.simulation import simulate


def test_readings_are_well_formed_and_unique():
    labels = [r["label"] for r in smc_study.READINGS]
    assert len(labels) == len(set(labels)) >= 8
    for r in smc_study.READINGS:
        assert set(r) == {"label", "description", "settings"}
        SmcPd(**r["settings"])  # every reading is a valid controller
    # Appendix A's printed surfaces are among the readings.
    assert any(tuple(r["settings"]["c"]) == (0.25, 4.0, 8.0, 0.5) for r in smc_study.READINGS)


def test_default_controller_is_the_default_reading():
    settings = smc_study.reading(smc_study.DEFAULT_READING)["settings"]
    default = SmcPd()
    for key, value in settings.items():
        got = getattr(default, key)
        if isinstance(value, tuple):
            assert tuple(got) == pytest.approx(value), key
        else:
            assert got == value, key
    # Options left out of the reading are at their dataclass defaults too.
    for name in SMC_OPTIONS:
        if name not in settings:
            field = next(f for f in dataclasses.fields(SmcPd) if f.name == name)
            assert getattr(default, name) == field.default


def test_run_study_one_reading_gives_finite_metrics():
    rows = smc_study.run_study([smc_study.reading(smc_study.DEFAULT_READING)], substeps=4)
    assert len(rows) == 1
    row = rows[0]
    assert row["label"] == smc_study.DEFAULT_READING
    assert row["status"] == "settled"  # the run's outcome (hiform.outcome)
    for key in ("KE_max_J", "t_PE_s", "d_min_worst_dev_m", "d_min_mean_dev_m", "t_PE_halved_s"):
        assert math.isfinite(row[key]), key
    assert row["d_min_mean_dev_m"] <= row["d_min_worst_dev_m"]
    assert row["converged"] == (abs(row["t_PE_halved_s"] - row["t_PE_s"]) < smc_study.CONVERGENCE_TOL_S)
    assert row["worst_pair"] not in ("f4-f8", "f4-f9")  # unreliable pairs are excluded


@pytest.fixture(scope="module")
def default_step():
    return simulate(controller=SmcPd(), reference="step")


def test_sliding_surfaces_end_in_the_boundary_layer(default_step):
    r = default_step
    beta = SmcPd().beta
    for k, name in enumerate(("s_T", "s_Mx", "s_My", "s_Mz")):
        s_end = np.abs(r.aux[name][-1])
        assert np.all(s_end <= beta[k]), (name, s_end.max())
    # Thrust surface leaves the boundary layer at the start (the climb saturates) and re-enters.
    assert np.abs(r.aux["s_T"][0]).max() > beta[0]


def test_default_hover_thrust_and_level_attitude_at_the_end(default_step):
    r = default_step
    m, g = r.mass_kg, r.g
    assert np.allclose(r.u[-1, :, 0], m * g, rtol=1e-3)
    assert np.abs(r.x[-1, :, 6:9]).max() < 1e-3


def test_linear_sat_equals_clip_inside_the_boundary_layer():
    # At hover on the setpoint every surface is 0, so both saturation readings give the same law.
    from hiform.control.smc_pd import smc_pd_law
    from hiform.formation import paper_formation
    f = paper_formation()
    x = np.zeros(12)
    x[9:12] = (0.0, 0.0, 10.0)
    outs = []
    for mode in ("clip", "linear"):
        cp = SmcPd(sat_mode=mode).parameters(f)[0]
        u, cd, aux = np.zeros(4), np.zeros(2), np.zeros(5)
        smc_pd_law(0.0, x, np.zeros(2), x[9:12].copy(), np.zeros(3), np.zeros(3), cp, u, cd, aux)
        outs.append(u.copy())
    assert np.allclose(outs[0], outs[1])
    assert outs[0][0] == pytest.approx(0.8 * 9.81)

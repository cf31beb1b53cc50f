"""Batches: every sample equals its own simulation; Monte Carlo is reproducible."""

import numpy as np
import pytest

from hiform.batch import monte_carlo, simulate_batch
from hiform.control.lqr_integral import LqrIntegral
from hiform.errors import ConfigError
from hiform.simulation import simulate


@pytest.mark.parametrize("controller", ["lqr-i", "smc-pd"])
def test_batch_sample_equals_single_simulation(controller):
    masses = np.random.default_rng(7).uniform(0.8, 1.2, size=(3, 10))
    batch = simulate_batch(None, controller, "spiral", 2.0, plant_mass_kg=masses)
    assert batch.x.shape == (3, 201, 10, 12)
    for b in range(3):
        single = simulate(None, controller, "spiral", 2.0, plant_mass_kg=masses[b])
        np.testing.assert_array_equal(batch.x[b], single.x)  # README: equal
        np.testing.assert_array_equal(batch.mass_kg[b], masses[b])


def test_batch_varies_references_cases_and_gains():
    refs = ["step", "eight"]
    cases = ["nominal", "thrust-gain"]
    ctrls = [LqrIntegral(), LqrIntegral(r_diag=np.full(4, 2.0))]
    batch = simulate_batch(None, ctrls, refs, 2.0, case=cases)
    for b in range(2):
        single = simulate(None, ctrls[b], refs[b], 2.0, case=cases[b])
        np.testing.assert_array_equal(batch.x[b], single.x)  # README: equal


def test_large_batch_uses_threads_and_matches():
    # 40 samples x 10 drones = 400 drones: above the threading threshold.
    masses = np.random.default_rng(3).uniform(0.8, 1.2, size=(40, 10))
    threaded = simulate_batch(None, "lqr-i", "step", 1.0, plant_mass_kg=masses)
    serial = simulate_batch(None, "lqr-i", "step", 1.0, plant_mass_kg=masses, threads=1)
    np.testing.assert_array_equal(threaded.x, serial.x)  # results do not depend on threads


def test_monte_carlo_is_seeded_and_reports_metrics():
    a = monte_carlo(n_samples=4, seed=11, duration_s=10.0, chunk=3)
    b = monte_carlo(n_samples=4, seed=11, duration_s=10.0, chunk=4)
    assert list(a["sample"]) == [0, 1, 2, 3]
    import pandas as pd

    pd.testing.assert_frame_equal(a, b, check_exact=True)  # chunks never change a result
    assert (a["status"] == "success").all()
    # 10 s with masses off by up to 20 %: the loop completes, the formation is still settling
    assert (a["outcome"] == "unsettled").all() and a["outcome_reason"].str.contains("still moving").all()
    assert a["mass_L_kg"].between(0.8, 1.2).all()
    # Heavier swarms store more energy at the same speed: KE_max grows with the total mass.
    total = a.filter(like="mass_").sum(axis=1)
    assert np.corrcoef(total, a["KE_max_J"])[0, 1] > 0.9


def test_batch_needs_a_sample_count():
    with pytest.raises(ConfigError, match="n_samples"):
        simulate_batch(None, "lqr-i", "step", 1.0)
    with pytest.raises(ConfigError, match="disagree"):
        simulate_batch(None, ["lqr-i"] * 2, ["step"] * 3, 1.0)


def test_plant_masses_of_the_wrong_shape_are_a_one_line_error():
    with pytest.raises(ConfigError, match=r"plant_mass_kg must be one mass per drone, shape \(10,\), "
                                          r"or a scalar; got shape \(9,\)"):
        simulate(None, "lqr-i", "step", 0.1, plant_mass_kg=[0.8] * 9)
    with pytest.raises(ConfigError, match="finite and positive"):
        simulate(None, "lqr-i", "step", 0.1, plant_mass_kg=-1.0)


def test_masses_in_grams_are_warned_about_not_refused():
    from hiform.errors import HiformWarning

    with pytest.warns(HiformWarning, match="kilograms"):
        res = simulate(None, "lqr-i", "step", 0.1, plant_mass_kg=800.0)
    assert res.mass_kg[0] == 800.0


def test_mass_rel_draws_around_the_nominal_mass():
    df = monte_carlo(n_samples=30, seed=3, mass_rel=0.2, duration_s=0.2)
    m = df[[c for c in df.columns if c.startswith("mass_")]].to_numpy()
    assert m.shape == (30, 10) and 0.64 <= m.min() and m.max() <= 0.96  # U(0.8, 1.2) x 0.8 kg
    assert m.max() - m.min() > 0.25
    with pytest.raises(ConfigError, match="not both"):
        monte_carlo(n_samples=2, seed=3, mass_rel=0.2, mass_range_kg=(0.7, 0.9))
    with pytest.raises(ConfigError, match=r"mass_rel must be a number in \[0, 1\)"):
        monte_carlo(n_samples=2, seed=3, mass_rel=1.5)


def test_batch_masses_must_be_samples_by_drones():
    with pytest.raises(ConfigError, match=r"must be \(samples, drones\), one row of masses per sample; "
                                          r"got shape \(\)"):
        simulate_batch(None, "lqr-i", "step", 0.1, plant_mass_kg=0.8)
    with pytest.raises(ConfigError, match=r"must be \(samples, drones\) = \(3, 10\); got shape \(3, 9\)"):
        simulate_batch(None, "lqr-i", "step", 0.1, plant_mass_kg=np.full((3, 9), 0.8))

"""The sweep's "a diverged run is a row, the others fly again", with a run that does diverge: a plant
of 0.05 kg under LQR-I's gains for 0.8 kg leaves the loop's range within 0.1 s. The rows of the
runs beside it equal the same runs flown alone, exactly."""

from __future__ import annotations

import numpy as np
import pandas as pd

from hiform.studies.read import read_results
from hiform.studies.sweep import run_study

SPEC = """
[base]
controller = "lqr-i"
duration_s = 2.0
[[axis]]
param = "plant.mass_kg"
values = [0.8, 0.05, 0.9]
"""


def test_a_run_that_diverges_is_a_row_and_the_others_fly_again(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    run_study(spec, tmp_path / "together", workers=0, chunk=3)
    df = read_results(tmp_path / "together").set_index("index").sort_index()
    status = df["status"].to_dict()
    assert status[1] == "diverged", df.loc[1].to_dict()
    assert "left the valid range" in df.loc[1, "message"] or "non-finite" in df.loc[1, "message"]
    assert status[0] != "diverged" and status[2] != "diverged"
    assert np.isfinite(df.loc[[0, 2], "KE_max_J"]).all()
    # the same runs one chunk each: the same rows, exactly
    run_study(spec, tmp_path / "alone", workers=0, chunk=1)
    alone = read_results(tmp_path / "alone").set_index("index").sort_index()
    pd.testing.assert_frame_equal(df, alone, check_exact=True)

"""Controller settings from a gains file (hiform run --gains FILE, hiform.control.settings)."""

import json

import numpy as np
import pytest

from hiform import simulate
from hiform.cli import main
from hiform.control.lqr_integral import APPENDIX_B_R_DIAG, LqrIntegral
from hiform.control.settings import controller_from_settings, flatten, load_gains
from hiform.control.smc_pd import TABLE9_GAINS, SmcPd
from hiform.errors import ConfigError

GAINS = """
[lqr-i]
r_diag = [2, 2, 2, 2]

[smc-pd]
k_factors = [40, 3, 3, 3]
[smc-pd.levels.2]
z_P = 12.0
"""


def test_a_gains_file_designs_the_controllers_it_names(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(GAINS)
    gains = load_gains(path)
    lqr = controller_from_settings("lqr-i", gains["lqr-i"])
    np.testing.assert_array_equal(lqr.r_diag, 2 * APPENDIX_B_R_DIAG)
    a = simulate(None, lqr, "step", 3.0)
    b = simulate(None, LqrIntegral(r_diag=2 * APPENDIX_B_R_DIAG), "step", 3.0)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, simulate(None, "lqr-i", "step", 3.0).x)
    smc = controller_from_settings("smc-pd", gains["smc-pd"])
    levels = {k: dict(v) for k, v in TABLE9_GAINS.items()}
    levels[2]["z_P"] = 12.0
    ref = SmcPd(k_factors=(40.0, 3.0, 3.0, 3.0), level_gains=levels)
    np.testing.assert_array_equal(simulate(None, smc, "step", 2.0).x, simulate(None, ref, "step", 2.0).x)
    assert flatten(gains) == {"lqr-i.r_diag": [2, 2, 2, 2], "smc-pd.k_factors": [40, 3, 3, 3],
                              "smc-pd.levels.2.z_P": 12.0}


def test_hiform_run_takes_the_gains_file(tmp_path, capsys):
    path = tmp_path / "g.toml"
    path.write_text(GAINS)
    assert main(["run", "--gains", str(path), "--duration", "3", "--json"]) == 3  # unsettled
    out = json.loads(capsys.readouterr().out)
    from hiform import metrics

    assert out["KE_max_J"] == metrics.ke_max(simulate(None, LqrIntegral(r_diag=2 * APPENDIX_B_R_DIAG), "step", 3.0))
    assert out["KE_max_J"] != metrics.ke_max(simulate(None, "lqr-i", "step", 3.0))


@pytest.mark.parametrize("text,words", [
    ("[lqr-i]\nq = 1\n", "lqr-i.q: unknown setting"),
    ("[pid]\nkp = 1\n", "unknown controller table [pid]"),
    ("[lqr-i]\nr_diag = [1, 1, 1]\n", "r_diag must be 4 finite positive numbers"),
    ("[smc-pd]\nc = 1\n", "smc-pd.c: expected a list of numbers"),
    ("[smc-pd.levels.2]\nz_Q = 1\n", "unknown gain 'z_Q'"),
    ("[smc-pd.levels.2]\nK_T = 50\n", "switching-gain factors are set for all levels"),
    ("[lqr-i\n", "not a valid TOML file"),
])
def test_bad_gains_files_are_one_line_errors(tmp_path, text, words):
    path = tmp_path / "g.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        gains = load_gains(path)
        for name, table in gains.items():
            controller_from_settings(name, table, where=str(path))


@pytest.mark.parametrize("name, table, words", [
    ("smc-pd", {"levels": 5}, "smc-pd.levels: expected tables"),
    ("smc-pd", {"levels": {2: 5}}, "smc-pd.levels.2"),
    ("smc-pd", {"thrust_mode": 3}, "thrust_mode: expected a string"),
    ("smc-pd", {"lead_zero": "3"}, "lead_zero: expected a number, got '3'"),
    ("lqr-i", {"r_diag": ["1", "1", "1", "1"]}, "expected finite numbers"),
    ("lqr-i", {"r_diag": [1e300, 1.0, 1.0, 1.0]}, "LQR-I cannot be designed with .* Matrix r is numerically singular"),
    ("lqr-i", {"prefilter_tau_s": "0.57"}, "prefilter_tau_s: expected a number, got '0.57'"),
    ("lqr-i", {"prefilter_tau_s": -1.0}, "f.toml: LQR-I prefilter_tau_s must be a positive number"),
])
def test_bad_settings_are_one_line_config_errors(name, table, words):
    with pytest.raises(ConfigError, match=words) as info:
        controller_from_settings(name, table, where="f.toml")
    assert "\n" not in str(info.value)


def test_the_negative_q_error_is_one_line():
    q = np.ones(15)
    q[0] = -3.0
    with pytest.raises(ConfigError, match=r"q_diag must be 15 finite non-negative numbers, got \[-3\.0, 1\.0") as info:
        LqrIntegral(q_diag=q)
    assert "\n" not in str(info.value)

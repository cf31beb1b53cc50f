"""Study specs and sweeps flown in this process (no Dask): validation, determinism, chunking,
results, show/plot/rerun (issue 14)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hiform.cli import main
from hiform.errors import ConfigError
from hiform.studies import PARAMETERS, load_study, read_results, run_study
from hiform.studies.build import plan_chunks
from hiform.studies.spec import parse_key, study_from_dict
from hiform.studies.sweep import METRICS, schema

SMALL = """
description = "small"
seed = 7
[base]
controller = "lqr-i"
duration_s = 1.0
[[axis]]
param = "plant.mass_kg.level.4"
values = [0.7, 1.1]
[[axis]]
zip = [{ param = "disturbance.force_N", values = [0.0, -1.5] },
       { param = "disturbance.onset_s", values = [0.2, 0.5] }]
[[axis]]
param = "plant.thrust_gain"
uniform = [0.8, 1.0]
count = 2
[draw]
"plant.mass_kg.drone" = { uniform = [0.75, 0.85] }
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    spec = write(d, SMALL)
    out = d / "out"
    run_study(spec, out, workers=0, chunk=3)
    return spec, out


BAD = [
    ('[[axis]]\nparam = "plant.mass_kg.levle.2"\nvalues = [1.0]', "unknown parameter"),
    ('[[axis]]\nparam = "plant.mass_kg"\nvalues = []', "empty axis"),
    ('[[axis]]\nparam = "plant.mass_kg"\nvalues = ["heavy"]', "expected a number"),
    ('[[axis]]\nparam = "plant.mass_kg.level.2"\nvalues = [0.8, -0.5]', "outside the domain"),
    ('[base]\n"plant.mass_kg" = -1.0', "outside the domain"),
    ('[[axis]]\nzip = [{param = "plant.mass_kg", values = [1.0, 2.0]}, '
     '{param = "disturbance.force_N", values = [1.0]}]', "different lengths"),
    ('[[axis]]\nparam = "plant.mass_kg"\nuniform = [0.6, 1.0]\ncount = 3', "needs a seed"),
    ('[[axis]]\nparam = "smc-pd.k_factors.0"\nvalues = [40.0]', "also flies lqr-i"),
    ('[[axis]]\nparam = "plant.mass_kg.level.7"\nvalues = [1.0]', "has 4 levels"),
    ('[[axis]]\nparam = "plant.mass_kg.drone.zz"\nvalues = [1.0]', "no drone 'zz'"),
    ('[[axis]]\nparam = "reference"\nvalues = ["circle"]', "expected one of step"),
    ('[[axis]]\nparam = "plant.mass_kg"\nlinspace = [0.6, 1.0]', "[start, stop, count]"),
    ('[base]\nduration_s = "long"', "expected a number"),
    ('sed = 3', "unknown key"),
]


@pytest.mark.parametrize("text, needle", BAD)
def test_bad_spec_is_one_line_exit_2_before_any_run(tmp_path, capsys, text, needle):
    spec = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", "run", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hiform: error: ") and err.count("\n") == 1, err
    assert needle in err and str(spec) in err, err
    assert not out.exists()


def test_registry_keys_parse_and_new_parameters_are_one_entry():
    assert parse_key("plant.mass_kg.level.3", "t") == (PARAMETERS["plant.mass_kg.level.<level>"], "3")
    assert parse_key("plant.mass_kg.drone.f7", "t")[1] == "f7"
    assert parse_key("smc-pd.levels.2.z_P", "t")[1] == "2.z_P"
    assert parse_key("lqr-i.q_diag.14", "t")[1] == "14"
    with pytest.raises(ConfigError, match="index 15 is beyond"):
        parse_key("lqr-i.q_diag.15", "t")
    # every entry knows how to set a run up and says what it is
    assert all(callable(p.apply) and p.help for p in PARAMETERS.values())


def test_random_axes_and_draws_come_from_the_seed(tmp_path):
    a = load_study(write(tmp_path, SMALL))
    b = load_study(write(tmp_path, SMALL, "b.toml"))
    c = load_study(write(tmp_path, SMALL.replace("seed = 7", "seed = 8"), "c.toml"))
    assert a.axes[2].values == b.axes[2].values != c.axes[2].values
    assert a.n_runs == 2 * 2 * 2
    x = [a.run_rng(5).uniform() for _ in range(2)]
    assert x[0] == x[1] != a.run_rng(4).uniform()
    assert a.run_seed(5) == b.run_seed(5) != a.run_seed(4)


def test_results_schema_and_read_parquet_reads_exactly_the_results(small_study):
    spec, out = small_study
    study = load_study(spec)
    df = pd.read_parquet(out)
    assert sorted(df["index"]) == list(range(study.n_runs))
    assert list(df.columns) == schema(study).names
    for key in ("plant.mass_kg.level.4", "disturbance.force_N", "plant.thrust_gain",
                "plant.mass_kg.drone.f9", *METRICS, "status", "message", "seed", "hiform_version"):
        assert key in df.columns
    assert (df["status"] == "success").all()
    # a per-drone draw replaces the level-4 axis' masses: every drone's mass is drawn
    drawn = df[[c for c in df.columns if c.startswith("plant.mass_kg.drone.")]].to_numpy()
    assert drawn.shape == (8, 10) and np.all((drawn >= 0.75) & (drawn <= 0.85))
    # the lock (_lock.json) is gone once the writer has ended
    assert sorted(p.name for p in out.iterdir()) == ["_manifest.jsonl", "_spec.toml", "runs-000000000.parquet",
                                                    "runs-000000003.parquet", "runs-000000006.parquet"]


def test_chunk_size_does_not_change_any_result(small_study, tmp_path):
    spec, out = small_study
    other = tmp_path / "one_by_one"
    run_study(spec, other, workers=0, chunk=1)
    pd.testing.assert_frame_equal(read_results(out), read_results(other), check_exact=True)


def test_failed_chunk_keeps_the_schema(tmp_path, monkeypatch):
    import hiform.studies.sweep as sw

    spec = write(tmp_path, SMALL)

    def boom(*a, **k):
        raise RuntimeError("engine went away")
    monkeypatch.setattr(sw, "batch_args", boom)
    run_study(spec, tmp_path / "out", workers=0, chunk=4)
    df = pd.read_parquet(tmp_path / "out")
    assert (df["status"] == "error").all() and df["message"].str.contains("engine went away").all()
    assert list(df.columns) == schema(load_study(spec)).names
    assert df["KE_max_J"].isna().all()


def test_runs_in_error_make_sweep_run_exit_2_saying_how_many_and_why(tmp_path, monkeypatch, capsys):
    import hiform.studies.sweep as sw

    spec = write(tmp_path, SMALL)
    real = sw.batch_args

    def boom_on_3(study, indices):
        if 3 in list(indices):
            raise RuntimeError("engine went away")
        return real(study, indices)
    monkeypatch.setattr(sw, "batch_args", boom_on_3)
    out = tmp_path / "out"
    assert main(["sweep", "run", str(spec), "--out", str(out), "--workers", "0", "--chunk", "1"]) == 2
    captured = capsys.readouterr()
    assert captured.err == (f"hiform: error: 1 of 8 runs ended in error (runs 3): 1 x RuntimeError: "
                            f"engine went away; their rows are in {out} (hiform sweep show {out})\n")
    assert "8 runs in 8 chunks" in captured.out      # the summary first, on stdout
    assert len(read_results(out)) == 8


def test_diverged_run_is_data_and_the_others_fly(tmp_path):
    text = """
[base]
controller = "lqr-i"
duration_s = 2.0
[[axis]]
param = "plant.thrust_gain"
values = [1.0, 0.02, 0.9]
"""
    spec = write(tmp_path, text)
    run_study(spec, tmp_path / "out", workers=0, chunk=3)
    df = read_results(tmp_path / "out")
    ok = df.set_index("index")["status"].to_dict()
    assert ok[0] == "success" and ok[2] == "success"
    # alone, the same runs give the same rows
    run_study(spec, tmp_path / "solo", workers=0, chunk=1)
    pd.testing.assert_frame_equal(df, read_results(tmp_path / "solo"), check_exact=True)


def test_show_plot_rerun(small_study, tmp_path, capsys):
    spec, out = small_study
    assert main(["sweep", "show", str(out)]) == 0
    text = capsys.readouterr().out
    assert "8 of 8 runs finished" in text and "Wilson" in text and "lqr-i:" in text
    assert main(["sweep", "plot", str(out), "--x", "plant.mass_kg.level.4", "--metric", "KE_max_J"]) == 0
    assert main(["sweep", "plot", str(out), "--x", "plant.mass_kg.level.4", "--y", "plant.thrust_gain",
                 "--metric", "t_PE_s", "--out", str(tmp_path / "map.png")]) == 0
    assert (tmp_path / "map.png").stat().st_size > 1000
    pd.read_parquet(out)  # the plots in DIR/_plots do not disturb the reader
    assert main(["sweep", "plot", str(out), "--x", "nope", "--metric", "KE_max_J"]) == 2
    # rerun exits with its outcome's status, as hiform run does (these 1 s runs do not settle)
    from hiform.result import EXIT_STATUS, Outcome

    row = read_results(out).set_index("index").loc[5]
    assert main(["sweep", "rerun", str(out), "--index", "5", "--out", str(tmp_path / "r5")]) \
        == EXIT_STATUS[Outcome(row["outcome"])]
    text = capsys.readouterr().out
    assert "as in the study" in text and f"run 5: {row['outcome']} ({row['outcome_reason']})" in text
    assert (tmp_path / "r5" / "result.npz").exists()
    assert main(["sweep", "rerun", str(out), "--index", "99", "--out", str(tmp_path / "r")]) == 2


def test_spec_round_trip_and_changed_spec_refused(small_study, tmp_path, capsys):
    spec, out = small_study
    from hiform.studies.sweep import read_spec

    assert read_spec(out).to_dict() == load_study(spec).to_dict()
    changed = write(tmp_path, SMALL.replace("0.7, 1.1", "0.7, 1.2"))
    assert main(["sweep", "run", str(changed), "--out", str(out), "--resume"]) == 2
    assert "spec changed" in capsys.readouterr().err
    assert main(["sweep", "run", str(spec), "--out", str(out)]) == 2   # no --resume: refused
    # resuming a finished study flies nothing and leaves it as it was
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert main(["sweep", "run", str(spec), "--out", str(out), "--resume", "--workers", "0"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_chunks_split_batches_by_formation_and_duration(tmp_path):
    text = """
[base]
controller = "lqr-i"
"formation.shape" = "chain"
[[axis]]
param = "formation.n_drones"
values = [2, 3]
[[axis]]
param = "reference"
values = ["step", "eight"]
"""
    study = study_from_dict(_toml(text), source="t")
    chunks = plan_chunks(study, 10)
    assert [c.indices.tolist() for c in chunks] == [[0], [1], [2], [3]]


def _toml(text):
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    return tomllib.loads(text)


def test_dry_run_prints_and_writes_nothing(tmp_path, capsys):
    spec = write(tmp_path, SMALL)
    assert main(["sweep", "run", str(spec), "--out", str(tmp_path / "o"), "--dry-run", "--chunk", "3"]) == 0
    text = capsys.readouterr().out
    assert "8 runs" in text and "3 chunks" in text and "MiB" in text
    assert not (tmp_path / "o").exists()


def test_resume_checks_the_files_a_spec_reads(tmp_path, capsys):
    from hiform.formation import chain_formation, save_formation

    save_formation(chain_formation(3), tmp_path / "chain.toml")
    (tmp_path / "gains.toml").write_text("[lqr-i]\nr_diag = [1, 1, 1, 1]\n")
    spec = write(tmp_path, '[base]\nformation = "chain.toml"\ngains = "gains.toml"\nduration_s = 0.5\n'
                           '[[axis]]\nparam = "plant.mass_kg"\nvalues = [0.7, 0.9]\n')
    out = tmp_path / "out"
    assert main(["sweep", "run", str(spec), "--out", str(out), "--workers", "0", "--chunk", "1"]) == 0
    (out / "runs-000000001.parquet").unlink()           # as if killed before the last chunk
    assert main(["sweep", "run", str(spec), "--out", str(out), "--workers", "0", "--resume"]) == 0
    assert len(read_results(out)) == 2
    (tmp_path / "gains.toml").write_text("[lqr-i]\nr_diag = [2, 1, 1, 1]\n")
    capsys.readouterr()
    assert main(["sweep", "run", str(spec), "--out", str(out), "--workers", "0", "--resume"]) == 2
    assert "spec changed" in capsys.readouterr().err


CLAIMS = [
    # README, disturbance.toml: largest altitude error after the onset at -2 N
    ('"disturbance.force_N" = -2.0\n"disturbance.onset_s" = 15.0\nduration_s = 40.0',
     {"lqr-i": ("max_z_error_after_onset_m", 0.0078, 5e-5), "smc-pd": ("max_z_error_after_onset_m", 0.0018, 5e-5)}),
    # README, mass_per_level.toml: the slowest LQR-I run (levels 1-3 at 0.6 kg, level 4 at 1.4 kg)
    ('"plant.mass_kg" = 0.6\n"plant.mass_kg.level.4" = 1.4\nduration_s = 25.0\ncontroller = "lqr-i"',
     {"lqr-i": ("t_PE_s", 8.07, 0.005)}),
    # README, thrust_gain.toml: SMC-PD with K = 0.5 everywhere
    ('"plant.thrust_gain" = 0.5\nduration_s = 25.0\ncontroller = "smc-pd"',
     {"smc-pd": ("KE_max_J", 37.1, 0.05)}),
]


@pytest.mark.parametrize("base, expected", CLAIMS)
def test_readme_study_findings(tmp_path, base, expected):
    axis = '[[axis]]\nparam = "controller"\nvalues = ["lqr-i", "smc-pd"]\n' if len(expected) == 2 else ""
    spec = write(tmp_path, f"[base]\n{base}\n{axis}")
    run_study(spec, tmp_path / "out", workers=0)
    df = read_results(tmp_path / "out").set_index("controller")
    for ctrl, (metric, value, tol) in expected.items():
        assert abs(df.loc[ctrl, metric] - value) <= tol, (ctrl, metric, df.loc[ctrl, metric])


def test_network_keys_sweep_equals_simulate(tmp_path):
    """A study over link latency and loss (the network.* keys of the registry): each run's
    worst separation equals simulate's with the same network and seed."""
    from hiform import simulate
    from hiform.metrics import min_separation
    from hiform.network import LinkSettings, Network

    spec = write(tmp_path, '''seed = 3
[base]
duration_s = 3.0
"network.control_rate_hz" = 100.0
"network.seed" = 7
[[axis]]
param = "network.latency_ms"
values = [0.0, 40.0]
[[axis]]
param = "network.loss"
values = [0.0, 0.3]
''')
    out = tmp_path / "out"
    run_study(spec, out, workers=0, chunk=4)
    df = read_results(out).sort_values("index")
    assert list(df["status"]) == ["success"] * 4
    for _, row in df.iterrows():
        net = Network(link=LinkSettings(latency_s=row["network.latency_ms"] / 1e3, loss=row["network.loss"]))
        res = simulate(None, "lqr-i", "step", 3.0, control_rate_hz=100, network=net, seed=7)
        assert row["min_separation_m"] == pytest.approx(min_separation(res).distance_m, rel=1e-12)
    bad = write(tmp_path, '[base]\n"network.loss" = 0.2\n', "bad.toml")
    with pytest.raises(ConfigError, match="control_rate_hz"):
        run_study(bad, tmp_path / "bad", workers=0)

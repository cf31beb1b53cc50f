"""hiform tune: gains recovered from targets hiform made itself, resume after a SIGKILL, the
same seed giving the same trials, spec errors, outputs."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import optuna  # noqa: E402,F401  (the test extra installs it: missing, these tests fail, never skip)

from hiform.cli import main  # noqa: E402
from hiform.studies.tune import evaluate_round, tune  # noqa: E402
from hiform.studies.tune_spec import tune_spec_from_dict  # noqa: E402

# long enough to settle: a trial whose outcome is not settled is pruned (a 3-drone chain needs
# 25 s, 2 drones 15 s, by hiform.outcome's settling)
CHAIN = {"controller": "lqr-i", "reference": "step", "duration_s": 25.0,
         "formation.shape": "chain", "formation.n_drones": 3}
Z_WEIGHT = {"key": "lqr-i.q_diag.11", "low": 100.0, "high": 30000.0, "log": True}


def _spec(**kw):
    d = {"seed": 1, "base": dict(CHAIN), "param": [dict(Z_WEIGHT)],
         "objective": [{"metric": "t_PE_s"}]}
    d.update(kw)
    return d


def _trials(out_dir: Path):
    """(round, slot) -> (params, values) of the finished trials of a study folder."""
    from hiform.studies.tune import STUDY_NAME, storage_of

    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_of(out_dir))
    return {(t.user_attrs["round"], t.user_attrs["slot"]): (t.params, t.values, t.state.name)
            for t in study.get_trials() if t.state.name in ("COMPLETE", "PRUNED")}


def test_gain_recovered_from_its_own_metrics(tmp_path):
    """Fly q_Z = 3000, take its KE_max, t_PE and deepest-level error as targets, start the tuner
    at the default q_Z = 1000 (trial 0): it lands within 10 % of 3000 (TPE, 32 trials)."""
    true_q = 3000.0
    row = evaluate_round(tune_spec_from_dict(_spec()), [[true_q]])[0][0]
    terms = [{"metric": m, "target": row[m], "relative": True}
             for m in ("KE_max_J", "t_PE_s", "deepest_level_mean_error_m")]
    spec = tune_spec_from_dict(_spec(objective=[{"name": "loss", "term": terms}]))
    assert spec.params[0].default == 1000.0
    s = tune(spec, tmp_path / "rec", trials=32, batch=8, outputs=False)
    assert s.n_trials == 32
    got = s.best_params["lqr-i.q_diag.11"]
    assert abs(got / true_q - 1) < 0.10, got
    trials = _trials(tmp_path / "rec")
    assert trials[(0, 0)][0] == {"lqr-i.q_diag.11": 1000.0}     # the defaults are trial 0
    assert s.best_values[0] < trials[(0, 0)][1][0] * 1e-2


Z_INTEGRAL = {"key": "lqr-i.q_diag.14", "low": 3000.0, "high": 1e6, "log": True}


@pytest.mark.parametrize("sampler", ["tpe", "cmaes", "nsga2"])
def test_same_seed_same_trials_other_seed_others(tmp_path, sampler):
    spec = tune_spec_from_dict(_spec(startup_trials=3, sampler=sampler,
                                     param=[dict(Z_WEIGHT), dict(Z_INTEGRAL)]))
    tune(spec, tmp_path / "a", trials=10, batch=4, outputs=False)
    tune(spec, tmp_path / "b", trials=10, batch=4, outputs=False)
    tune(spec, tmp_path / "c", trials=10, batch=4, seed=2, outputs=False)
    a, b, c = (_trials(tmp_path / n) for n in "abc")
    assert len(a) == 10 and a == b
    assert [a[k][0] for k in sorted(a)][1:] != [c[k][0] for k in sorted(c)][1:]
    # a different batch size refuses to resume the study
    from hiform.errors import ConfigError

    with pytest.raises(ConfigError, match="batch"):
        tune(spec, tmp_path / "a", trials=12, batch=3, resume=True, outputs=False)


SLOW = dict(CHAIN, **{"duration_s": 25.0, "formation.shape": "tree", "formation.n_drones": 40})


def test_killed_study_resumes_and_finishes(tmp_path):
    """SIGKILL the tuner while its second round flies; --resume flies the trials it left
    running again and ends with the trials of an uninterrupted study."""
    d = _spec(base=dict(SLOW), startup_trials=3)
    spec_file = tmp_path / "spec.toml"
    import tomli_w

    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"),
               OPENBLAS_NUM_THREADS="1")
    code = "import sys; from hiform.cli import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", code, "tune", str(spec_file), "--out", str(out),
                             "--trials", "12", "--batch", "4"], env=env, stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    try:
        deadline = time.monotonic() + 120
        line = ""
        while not line.startswith("round 0") and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
        assert line.startswith("round 0"), line
        time.sleep(0.2)           # round 1 is flying: its trials are RUNNING in the journal
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    before = _trials(out)
    assert 4 <= len(before) < 12
    s = tune(tune_spec_from_dict(d, root=tmp_path), out, trials=12, batch=4, resume=True, outputs=False)
    assert s.n_resumed >= 1 and s.n_trials == 12
    resumed = _trials(out)
    whole = tune(tune_spec_from_dict(d, root=tmp_path), tmp_path / "whole", trials=12, batch=4,
                 outputs=False)
    assert whole.n_resumed == 0
    assert resumed == _trials(tmp_path / "whole")


def test_cli_writes_gains_that_run_accepts(tmp_path, capsys):
    """Two objectives (NSGA-II): the best gains file flies with hiform run --gains and gives
    the re-flown trial's metrics; best.json has the control cost; both figures are written."""
    import tomli_w

    base = {"controller": "lqr-i", "reference": "step", "duration_s": 25.0}
    d = {"seed": 4, "sampler": "nsga2", "base": base, "param": [dict(Z_WEIGHT)],
         "objective": [{"name": "settling", "metric": "t_PE_s"},
                       {"name": "cost", "metric": "control_cost"}]}
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["tune", str(spec_file), "--out", str(out), "--trials", "6", "--batch", "3"]) == 0
    for name in ("best_gains.toml", "best.json", "trials.csv", "history.png", "pareto.png"):
        assert (out / name).stat().st_size > 0
    best = json.loads((out / "best.json").read_text())
    step = best["scenarios"]["step"]
    assert step["control_cost"]["total"] > 0 and step["status"] == "success" and step["outcome"] == "settled"
    capsys.readouterr()
    code = main(["run", "--controller", "lqr-i", "--duration", "25", "--gains",
                 str(out / "best_gains.toml"), "--json"])
    ran = json.loads(capsys.readouterr().out)
    assert code == ran["exit_status"] == 0 and ran["outcome"] == "settled"   # a told trial settled
    assert ran["KE_max_J"] == pytest.approx(step["KE_max_J"], rel=1e-12, abs=0.0)
    assert best["values"]["cost"] == pytest.approx(step["control_cost"]["total"], rel=1e-9, abs=0.0)


def test_constraint_violations_are_pruned(tmp_path, capsys):
    import tomli_w

    d = _spec(constraints={"min_separation_m": 50.0})
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "o"), "--trials", "3"]) == 1
    assert "no trial met the constraints" in capsys.readouterr().out
    trials = _trials(tmp_path / "o")
    assert {s for _, _, s in trials.values()} == {"PRUNED"}


def test_any_outcome_but_settled_is_infeasible(tmp_path, capsys):
    """Runs too short to settle (4 s): every trial is pruned with its outcome and reason, and
    the tuner picks nothing (exit 1), instead of ranking runs that never settled."""
    import tomli_w

    d = _spec(base=dict(TINY, duration_s=4.0), objective=[{"metric": "KE_max_J"}])
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "o"), "--trials", "3", "--batch", "3"]) == 1
    assert "no trial met the constraints" in capsys.readouterr().out
    import pandas as pd

    trials = pd.read_csv(tmp_path / "o" / "trials.csv")
    assert (trials["state"] == "PRUNED").all()
    assert trials["violation"].str.startswith("step: unsettled: ").all(), trials["violation"].tolist()


BAD = {
    "metric": ({"objective": [{"metric": "speed"}]}, "metric: expected one of"),
    "range": ({"param": [dict(Z_WEIGHT, low=5000.0, high=100.0)]}, "must be below high"),
    "key": ({"param": [dict(Z_WEIGHT, key="lqr-i.q_diag.99")]}, "q_diag"),
    "default": ({"param": [dict(Z_WEIGHT, low=2000.0)]}, "outside"),
    "paper": ({"objective": [{"metric": "KE_max_J", "target": "paper"}]}, "paper's formation"),
    "cmaes": ({"sampler": "cmaes", "objective": [{"metric": "t_PE_s"}, {"metric": "KE_max_J"}]},
              "one objective"),
    "owner": ({"param": [{"key": "smc-pd.k_factors.0", "low": 1.0, "high": 90.0}]}, "setting of smc-pd"),
    "top": ({"trails": 4}, "unknown key"),
    "int-bounds": ({"param": [{"key": "lqr-i.q_diag.11", "low": 0.2, "high": 0.7, "int": True}]},
                   "int = true needs integer bounds, got low = 0.2, high = 0.7"),
    "int-default": ({"param": [{"key": "lqr-i.q_diag.11", "low": 1.0, "high": 7.0, "int": True,
                                "default": 2.5}]}, "is not an integer"),
    "choice-default": ({"param": [{"key": "reference", "choices": ["step", "eight"], "default": "hover"}]},
                       "default 'hover' is not among the choices"),
    "choice-base": ({"base": dict(CHAIN, reference="spiral"),
                     "param": [{"key": "reference", "choices": ["step", "eight"]}]},
                    "(the current default) is not among the choices"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_spec_is_one_line_exit_2(tmp_path, capsys, name):
    import tomli_w

    change, match = BAD[name]
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(_spec(**change)), encoding="utf-8")
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err
    assert not (tmp_path / "o").exists()


def test_dask_rounds_equal_in_process(tmp_path):
    """A round flown on a LocalCluster (two scenarios: one chunk per reference) gives the
    trials flown in this process."""
    d = _spec(scenario=[{"name": "step", "reference": "step"}, {"name": "eight", "reference": "eight"}])
    spec = tune_spec_from_dict(d)
    tune(spec, tmp_path / "here", trials=4, batch=2, outputs=False)
    environ = dict(os.environ)
    tune(spec, tmp_path / "dask", trials=4, batch=2, workers=1, outputs=False)
    assert _trials(tmp_path / "here") == _trials(tmp_path / "dask")
    # Dask's nanny sets the workers' variables (NUMBA_NUM_THREADS=1, ...) in this process's own
    # environment; hiform puts it back, or a later Numba compile here fails.
    assert dict(os.environ) == environ


@pytest.mark.parametrize("name", ["lqr_tree50.toml", "smc_paper_calibration.toml"])
def test_shipped_tuning_specs_validate(name):
    from hiform.examples import example_files
    from hiform.studies.tune_spec import load_tune_spec

    path = next(p for p in example_files() if p.name == name and p.parent.name == "tune")
    spec = load_tune_spec(path)
    assert spec.seed is not None and spec.params and spec.objectives


# ------------------------------------------------------------------ kills at any point (issue 24, 28)
TINY = {"controller": "lqr-i", "reference": "step", "duration_s": 15.0,
        "formation.shape": "chain", "formation.n_drones": 2}

_KILL_AT_ASK = """
import os, signal, sys
import optuna
from hiform.studies.tune import tune
from hiform.studies.tune_spec import load_tune_spec

n_kill = int(sys.argv[3])
ask = optuna.study.Study.ask
calls = [0]

def dying_ask(self, *a, **k):
    t = ask(self, *a, **k)           # asked: RUNNING in the journal, its params drawn
    calls[0] += 1
    if calls[0] == n_kill:           # before hiform can set its round and slot
        os.kill(os.getpid(), signal.SIGKILL)
    return t

optuna.study.Study.ask = dying_ask
tune(load_tune_spec(sys.argv[1]), sys.argv[2], trials=int(sys.argv[4]), batch=int(sys.argv[5]), outputs=False)
"""


def _killed_at_ask(tmp_path: Path, d: dict, n_kill: int, trials: int, batch: int) -> Path:
    """Run a tuning study in a process that SIGKILLs itself right after its ``n_kill``-th ask."""
    import tomli_w

    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"),
               OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", _KILL_AT_ASK, str(spec_file), str(out), str(n_kill),
                           str(trials), str(batch)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    return out


@pytest.mark.parametrize("sampler", ["tpe", "random", "cmaes", "nsga2"])
def test_killed_between_a_rounds_asks_resumes_to_the_same_trials(tmp_path, sampler):
    """SIGKILL right after the second ask of round 1 (its round and slot not yet set): --resume
    ends with the trials of an uninterrupted study, for every sampler."""
    d = _spec(base=dict(TINY), sampler=sampler, startup_trials=2,
              param=[dict(Z_WEIGHT), dict(Z_INTEGRAL)])
    out = _killed_at_ask(tmp_path, d, n_kill=3 + 2, trials=9, batch=3)
    from hiform.studies.tune import STUDY_NAME, storage_of

    left = optuna.load_study(study_name=STUDY_NAME, storage=storage_of(out)).get_trials()
    running = [t for t in left if t.state.name == "RUNNING"]
    assert len(running) == 2 and "slot" not in running[-1].user_attrs
    spec = tune_spec_from_dict(d)
    s = tune(spec, out, trials=9, batch=3, resume=True, outputs=False)
    assert s.n_resumed == 2 and s.n_trials == 9
    whole = tune(spec, tmp_path / "whole", trials=9, batch=3, outputs=False)
    assert whole.n_resumed == 0
    trials = _trials(out)
    assert trials == _trials(tmp_path / "whole")
    # every slot of a round asks with its own seed: no two trials alike
    assert len({tuple(sorted(p.items())) for p, _, _ in trials.values()}) == len(trials)


def test_kill_in_round_0_keeps_the_defaults_trial(tmp_path):
    """SIGKILL in round 0 (trial 0, the defaults, asked and running): after --resume, best.json
    reports trial 0's told state and values, as an uninterrupted study does."""
    d = _spec(base=dict(TINY), startup_trials=2)
    out = _killed_at_ask(tmp_path, d, n_kill=2, trials=4, batch=2)
    spec = tune_spec_from_dict(d)
    tune(spec, out, trials=4, batch=2, resume=True)
    tune(spec, tmp_path / "whole", trials=4, batch=2)
    got = json.loads((out / "best.json").read_text())
    want = json.loads((tmp_path / "whole" / "best.json").read_text())
    assert got["defaults_state"] == "COMPLETE" and got["defaults_values"] is not None
    assert got["defaults_values"] == want["defaults_values"]
    assert got["values"] == want["values"] and got["params"] == want["params"]
    assert _trials(out) == _trials(tmp_path / "whole")


def test_best_on_a_search_bound_is_warned(tmp_path, capsys):
    """A range whose best lies beyond its low bound (a fast Z weight ends at the lower edge)."""
    import tomli_w

    from hiform.studies.tune import at_bounds

    d = _spec(base=dict(TINY), param=[{"key": "lqr-i.q_diag.11", "low": 900.0, "high": 1000.0}],
              objective=[{"metric": "KE_max_J"}], sampler="random")
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "o"), "--trials", "3", "--batch", "3"]) == 0
    err = capsys.readouterr().err
    best = json.loads((tmp_path / "o" / "best.json").read_text())
    v = best["params"]["lqr-i.q_diag.11"]
    spec = tune_spec_from_dict(d)

    class T:
        number = best["trial"]
        params = best["params"]

    lines = at_bounds(spec, T)
    assert best["at_bounds"] == lines
    if (v - 900.0) / 100.0 <= 0.01 or (1000.0 - v) / 100.0 <= 0.01:
        assert lines and f"hiform: warning: {lines[0]}" in err
    T.params = {"lqr-i.q_diag.11": 900.5}
    assert at_bounds(spec, T) and "low = 900" in at_bounds(spec, T)[0]
    T.params = {"lqr-i.q_diag.11": 950.0}
    assert at_bounds(spec, T) == []
    log = tune_spec_from_dict(_spec(base=dict(TINY)))       # Z_WEIGHT: [100, 30000], log
    T.params = {"lqr-i.q_diag.11": 103.0}                    # issue 28's case
    assert "low = 100" in at_bounds(log, T)[0]
    T.params = {"lqr-i.q_diag.11": 110.0}                    # 1.7 % of the log range
    assert at_bounds(log, T) == []


def test_sigterm_ends_a_tune_cleanly_and_progress_bar(tmp_path):
    """SIGTERM after round 0: exit 143 in one line, the lock released; --resume ends with the
    uninterrupted trials. --progress draws trials told, pruned so far, rate and time left."""
    import tomli_w

    d = _spec(base=dict(TINY), startup_trials=2)
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(tomli_w.dumps(d), encoding="utf-8")
    out = tmp_path / "term"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"),
               OPENBLAS_NUM_THREADS="1")
    code = "import sys; from hiform.cli import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", code, "tune", str(spec_file), "--out", str(out),
                             "--trials", "400", "--batch", "2"], env=env, stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    try:
        deadline = time.monotonic() + 120
        line = ""
        while not line.startswith("round 0") and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
        assert line.startswith("round 0"), line
        proc.send_signal(signal.SIGTERM)
        rest = proc.stderr.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == 143, rest
    assert rest.strip().splitlines()[-1].startswith("hiform: terminated (SIGTERM)"), rest
    assert "Traceback" not in rest and not (out / "_lock.json").exists()
    told = len(_trials(out))
    assert 2 <= told < 400
    spec = tune_spec_from_dict(d)
    total = told + 4          # however many rounds were told before the signal landed
    tune(spec, out, trials=total, batch=2, resume=True, outputs=False)
    tune(spec, tmp_path / "whole", trials=total, batch=2, outputs=False)
    assert _trials(out) == _trials(tmp_path / "whole")
    bar = subprocess.run([sys.executable, "-c", code, "tune", str(spec_file), "--out", str(tmp_path / "bar"),
                          "--trials", "4", "--batch", "2", "--progress"], env=env, capture_output=True,
                         text=True, timeout=300)
    assert bar.returncode == 0, bar.stderr
    import re

    last = [x for x in bar.stderr.replace("\r", "\n").splitlines() if x.startswith("tune:")][-1]
    assert re.search(r"tune: 100%.* 4/4 \[[0-9:]+<00:00, .*trial/s, pruned=0\]", last), bar.stderr

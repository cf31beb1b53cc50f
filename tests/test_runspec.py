"""RunSpec (issue 25): one description of a run, the same result through every front door
(simulate, run, a batch row, a sweep row, ``hiform run``), round trips, digests, refusals."""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hiform import simulate
from hiform.batch import BATCH_EXECUTION_ONLY, simulate_batch
from hiform.cases import Case
from hiform.cli import main
from hiform.conditions import PRESETS, Air, Conditions, Downwash, Rotors
from hiform.errors import ConfigError
from hiform.ground import Ground
from hiform.network import Fault, GilbertElliott, LinkSettings, Network
from hiform.runspec import EXECUTION_ONLY, PROVENANCE_FIELDS, RunSpec, prepare, run

FIELDS = {f.name for f in dataclasses.fields(RunSpec) if not f.name.startswith("_")}

CONTINUOUS = dict(controller="lqr-i", reference="step", duration_s=1.0,
                  plant_mass_kg=tuple(np.linspace(0.7, 0.9, 10)))
SAMPLED = dict(controller="lqr-i", reference="step", duration_s=1.5, control_rate_hz=100.0,
               network=Network(link=LinkSettings(latency_s=0.02, loss=0.2,
                                                 burst=GilbertElliott(p_good_to_bad=0.1, p_bad_to_good=0.5))),
               faults=("f4@0.6:motor-off", Fault("f7", 0.9)), ground=True, seed=11, clock_phase=True,
               conditions=PRESETS["outdoor"].replace(downwash=None))   # rotors, wind, turbulence


def same_arrays(a, b) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("t", "x", "u", "setpoint"))


# ------------------------------------------------------------------ the keywords are the fields
def test_simulate_keywords_are_the_spec_fields():
    sim = set(inspect.signature(simulate).parameters) - set(EXECUTION_ONLY)
    assert sim == FIELDS - set(PROVENANCE_FIELDS)
    assert set(inspect.signature(RunSpec.from_kwargs).parameters) == sim
    batch = set(inspect.signature(simulate_batch).parameters) - set(BATCH_EXECUTION_ONLY)
    assert batch == sim
    # and the defaults agree: simulate() and RunSpec() describe the same run
    params = inspect.signature(simulate).parameters
    spec = RunSpec()
    for name in sim - {"faults", "ground"}:
        assert params[name].default == getattr(spec, name), name
    assert RunSpec.from_kwargs() == RunSpec()


# ------------------------------------------------------------------ one spec, one result
@pytest.mark.parametrize("kw", [CONTINUOUS, SAMPLED], ids=["continuous", "sampled"])
def test_same_spec_same_result_through_simulate_run_and_batch(kw):
    spec = RunSpec(**kw)
    by_simulate = simulate(**kw)
    by_run = run(spec)
    assert same_arrays(by_simulate, by_run)
    assert by_simulate.settings["spec_digest"] == by_run.settings["spec_digest"] == spec.digest()
    assert by_run.outcome is by_simulate.outcome
    others = [spec.replace(plant_mass_kg=0.75), spec, spec.replace(plant_mass_kg=0.85, seed=3)]
    batch = simulate_batch(others)
    row = batch.result(1)
    assert same_arrays(row, by_run)
    assert row.settings["spec_digest"] == spec.digest()
    for b in (0, 2):   # every row is its own spec's run
        assert same_arrays(batch.result(b), run(others[b]))
    assert not np.array_equal(batch.x[0], batch.x[1])   # the rows are the specs, not copies
    if spec.sampled:
        assert by_run.drone_status == row.drone_status
        assert by_run.drone_status[4] in ("motor-off", "crashed") and by_run.drone_status[7] == "silent"
        assert np.array_equal(by_run.crashed_at_s, row.crashed_at_s)


def test_prepare_resolves_once_what_run_flies():
    spec = RunSpec(**CONTINUOUS)
    prep = prepare(spec)
    assert (prep.method, prep.substeps, prep.n_out) == ("etd2", 1, 100)
    assert np.array_equal(prep.prob.plant.mass_kg, np.asarray(CONTINUOUS["plant_mass_kg"]))
    sprep = prepare(RunSpec(**SAMPLED))
    assert sprep.sampled and sprep.timing.period_s == 0.01 and len(sprep.faults) == 2


def test_a_batch_of_specs_must_share_what_a_batch_shares():
    down = RunSpec(duration_s=1.0, control_rate_hz=100.0, conditions="indoor")
    with pytest.raises(ConfigError, match="downwash acts between drones"):
        simulate_batch([down, down])
    spec = RunSpec(**CONTINUOUS)
    with pytest.raises(ConfigError, match="spec 1's dt_s differs"):
        simulate_batch([spec, spec.replace(dt_s=0.005)])
    with pytest.raises(ConfigError, match="not case="):
        simulate_batch([spec, spec], case="disturbance")


def test_sweep_row_is_its_spec(tmp_path):
    from hiform.studies import read_results, run_study
    from hiform.studies.spec import load_study
    from hiform.studies.sweep import _first_onset, chunk_metrics

    text = """
seed = 5
[base]
controller = "lqr-i"
duration_s = 1.0
[[axis]]
param = "plant.mass_kg.level.4"
values = [0.7, 1.1]
[[axis]]
param = "lqr-i.prefilter_tau_s"
values = [0.57, 0.3]
[draw]
"plant.mass_kg.drone" = { uniform = [0.75, 0.85] }
"""
    path = tmp_path / "study.toml"
    path.write_text(text)
    run_study(path, tmp_path / "out", workers=0, chunk=4)
    df = read_results(tmp_path / "out")
    study = load_study(path)
    index = 3
    spec = RunSpec.from_sweep_row(study, index)
    assert spec.controller_settings["prefilter_tau_s"] == 0.3
    assert RunSpec.from_json(spec.to_json()) == spec
    rebuilt = RunSpec.from_dict(spec.to_dict())   # designed again from its settings table
    alone = simulate_batch([rebuilt])
    assert same_arrays(alone.result(0), run(rebuilt))
    row = df[df["index"] == index].iloc[0]
    metrics = chunk_metrics(alone, [_first_onset(get_case_of(spec))])[0]
    for k, v in metrics.items():
        if isinstance(v, float) and math.isnan(v):
            assert math.isnan(row[k]), k
        else:
            assert row[k] == v, k


def get_case_of(spec):
    from hiform.cases import get_case

    return get_case(spec.case)


# ------------------------------------------------------------------ the command line
def cli_json(capsys, argv):
    status = main(["run", "--json", *argv])
    out = json.loads(capsys.readouterr().out)
    return status, out


@pytest.mark.parametrize("argv", [
    ["--duration", "1", "--controller", "smc-pd"],
    ["--duration", "1.5", "--rate-hz", "100", "--loss", "0.2", "--latency-ms", "20", "--fault", "f4@0.6:motor-off",
     "--ground", "--seed", "11", "--clock-phase", "--preset", "outdoor", "--thrust-to-weight", "2.2"],
], ids=["continuous", "sampled"])
def test_cli_figures_are_the_specs(capsys, argv):
    from hiform.metrics import to_json_metrics

    status, out = cli_json(capsys, argv)
    spec = RunSpec.from_dict(out["spec"])
    if "--preset" in argv:
        assert spec.conditions.rotors.thrust_to_weight == 2.2 and spec.conditions.downwash is not None
    assert out["spec_digest"] == spec.digest()
    res = run(spec)
    assert res.exit_status == status
    figures = json.loads(json.dumps(to_json_metrics(res)))
    for k, v in figures.items():
        assert out[k] == v, k


def test_cli_names_the_controller_and_the_gains_file(tmp_path, capsys):
    gains = tmp_path / "g.toml"
    gains.write_text("[lqr-i]\nprefilter_tau_s = 0.3\n")
    _, out = cli_json(capsys, ["--duration", "1", "--gains", str(gains)])
    assert out["controller"] == "lqr-i" and out["gains_file"] == str(gains)
    assert out["spec"]["controller_settings"] == {"prefilter_tau_s": 0.3}
    factory = tmp_path / "mine.py"
    factory.write_text("from hiform.examples.custom_pd import make_controller\n")
    _, out = cli_json(capsys, ["--duration", "1", "--controller", f"{factory}:make_controller"])
    assert out["controller"] == "custom-pd"
    assert out["spec"]["controller"] == f"{factory}:make_controller"
    main(["run", "--duration", "1", "--gains", str(gains), "--out", str(tmp_path / "o")])
    text = capsys.readouterr().out
    assert text.startswith("hiform ") and f"lqr-i (gains {gains}) on step" in text.splitlines()[0]
    back = RunSpec.from_toml(tmp_path / "o" / "spec.toml")
    assert back.controller_settings == {"prefilter_tau_s": 0.3}
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["spec_digest"] == back.digest()


REFUSED = [
    (["--duration", "1", "--dt", "2"], dict(duration_s=1, dt_s=2.0)),
    (["--duration", "1", "--record-every", "1000"], dict(duration_s=1, record_every=1000)),
    (["--rate-hz", "100", "--method", "rk4"], dict(control_rate_hz=100.0, method="rk4")),
    (["--rate-hz", "33"], dict(control_rate_hz=33.0)),
    (["--rate-hz", "100", "--fault", "zz@1"], dict(control_rate_hz=100.0, faults=["zz@1"])),
    (["--rate-hz", "100", "--fault", "f4@1", "--fault", "f4@2"],
     dict(control_rate_hz=100.0, faults=["f4@1", "f4@2"])),
    (["--controller", "nope"], dict(controller="nope")),
    (["--rate-hz", "100", "--link-rate-hz", "30"],
     dict(control_rate_hz=100.0, network=Network(link=LinkSettings(rate_hz=30.0)))),
    (["--rate-hz", "100", "--seed", "-1"], dict(control_rate_hz=100.0, seed=-1)),
]


@pytest.mark.parametrize("argv,kw", REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_what_hiform_run_refuses_runspec_refuses(capsys, argv, kw):
    assert main(["run", *argv]) == 2
    line = capsys.readouterr().err.strip()
    with pytest.raises(ConfigError) as exc:
        RunSpec(**kw)
    assert line == f"hiform: error: {exc.value}"
    assert "\n" not in str(exc.value)


def test_network_options_without_a_rate_are_refused():
    with pytest.raises(ConfigError, match="need sampled-data control"):
        RunSpec(ground=True)
    with pytest.raises(ConfigError, match="need sampled-data control"):
        RunSpec(network=Network())
    with pytest.raises(ConfigError, match="conditions need sampled-data control"):
        RunSpec(conditions="ideal")
    assert RunSpec(control_rate_hz=100.0, conditions=Conditions(rotors=Rotors())).conditions is None  # ideal
    assert RunSpec(control_rate_hz=100.0, conditions="outdoor").conditions == PRESETS["outdoor"]


# ------------------------------------------------------------------ round trips and digests
EVERYTHING = dict(
    controller="smc-pd", controller_settings={"k_factors": [40, 3, 3, 3], "levels": {2: {"z_P": 12.0}}},
    gains_file="gains.toml", reference="eight", duration_s=3.0, dt_s=0.005, record_every=2,
    control_rate_hz=200.0, discrete_design=False, clock_phase=True,
    network=Network(link=LinkSettings(rate_hz=100.0, latency_s=0.03033685109329176, jitter_s=0.0071, loss=0.1,
                                      burst=GilbertElliott(p_good_to_bad=0.0123456789, p_bad_to_good=0.7),
                                      policy="extrapolate"),
                    links={"f4": LinkSettings(latency_s=0.1 / 3)}, timeout_s=math.inf),
    faults=("f4@1.1", "f7@0.3333333333:motor-off"), ground=Ground(crash_speed_mps=2.5),
    conditions=Conditions(rotors=Rotors(tau_s=0.02, noise=0.01, mixer="cross"),
                          air=Air(wind_mps=(1.5, -0.25, 0.1), wind_exponent=1 / 7, turbulence="light"),
                          downwash=Downwash(spread=0.3)),
    plant_mass_kg=tuple(0.8 + 0.01 * np.arange(10) / 3), seed=2**40 + 1,   # latency_s: not exact in ms
    case=Case(name="custom", thrust_gain_by_level=(1.0, 0.9), disturbance_N=-1.5,
              disturbance_onset_by_level_s=(math.inf, 0.5)))


@pytest.mark.parametrize("kw", [{}, CONTINUOUS, SAMPLED, EVERYTHING], ids=["default", "continuous", "sampled",
                                                                          "everything"])
def test_round_trips_toml_and_json(kw):
    spec = RunSpec(**kw)
    assert RunSpec.from_toml(spec.to_toml()) == spec
    assert RunSpec.from_json(spec.to_json()) == spec
    assert RunSpec.from_dict(spec.to_dict()) == spec
    back = RunSpec.from_toml(spec.to_toml())
    assert back.digest() == spec.digest()
    assert back.network == spec.network and back.faults == spec.faults and back.case == spec.case
    assert back.conditions == spec.conditions


def test_a_run_file_is_a_formation_file_with_a_run_table(tmp_path):
    from hiform.formation import chain_formation, formation_toml

    text = formation_toml(chain_formation(3)) + (
        '\n[network]\nlatency_ms = 20.0\n\n[run]\ncontroller = "smc-pd"\nduration_s = 2.0\n'
        'control_rate_hz = 100.0\nfaults = ["d2@1.5"]\n')
    path = tmp_path / "run.toml"
    path.write_text(text)
    spec = RunSpec.from_toml(path)
    assert spec.formation.names == ("d0", "d1", "d2") and spec.formation.network is None
    assert spec.network.link.latency_s == 0.02 and spec.faults == (Fault("d2", 1.5),)
    assert RunSpec.from_toml(spec.to_toml()) == spec
    with pytest.raises(ConfigError, match=r"unknown key 'durations'"):
        RunSpec.from_toml('[run]\ndurations = 3.0\n')


def test_a_formation_network_with_the_continuous_loop_warns_and_is_dropped():
    from hiform.errors import HiformWarning
    from hiform.formation import chain_formation

    f = dataclasses.replace(chain_formation(3), network=Network())
    with pytest.warns(HiformWarning, match="applies to sampled-data control only"):
        spec = RunSpec(formation=f)
    assert spec.network is None and spec.formation.network is None


CHANGES = dict(
    formation="chain3", controller="smc-pd", controller_settings={"prefilter_tau_s": 0.3},
    gains_file="other.toml", reference="spiral", case="disturbance", duration_s=2.0, dt_s=0.02,
    record_every=3, method="rk4", substeps=8, model="heavier", plant_mass_kg=0.9, seed=1,
)
SAMPLED_CHANGES = dict(control_rate_hz=50.0, discrete_design=False, clock_phase=True,
                       network=Network(link=LinkSettings(loss=0.5)), faults=("f4@1",), ground=Ground(),
                       conditions="indoor", seed=2)


def changed(spec, name, value):
    from hiform.formation import chain_formation
    from hiform.params import QuadParams

    if value == "chain3":
        value = chain_formation(3)
    if value == "heavier":
        value = QuadParams(mass=0.9)
    if name == "controller":
        return spec.replace(controller=value, controller_settings=None)
    return spec.replace(**{name: value})


def test_digest_equal_for_equal_specs_and_different_for_any_change():
    a, b = RunSpec(**SAMPLED), RunSpec(**SAMPLED)
    assert a is not b and a == b and a.digest() == b.digest() and hash(a) == hash(b)
    base = RunSpec(duration_s=1.0)
    seen = {base.digest()}
    names = set()
    for name, value in CHANGES.items():
        s = changed(base, name, value)
        assert s != base, name
        seen.add(s.digest())
        names.add(name)
    sbase = RunSpec(duration_s=1.0, control_rate_hz=100.0)
    seen.add(sbase.digest())
    for name, value in SAMPLED_CHANGES.items():
        s = changed(sbase, name, value)
        assert s != sbase, name
        seen.add(s.digest())
        names.add(name)
    assert len(seen) == 2 + len(CHANGES) + len(SAMPLED_CHANGES)   # every change, its own digest
    assert names == FIELDS   # every field was changed once


def test_a_spec_is_frozen_and_a_controller_object_is_described_not_held():
    from hiform.control.lqr_integral import LqrIntegral

    spec = RunSpec()
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.dt_s = 0.1
    obj = RunSpec(controller=LqrIntegral(prefilter_tau_s=0.3), duration_s=1.0)
    d = obj.to_dict()
    assert d["controller"]["name"] == "lqr-i" and "LqrIntegral" in d["controller"]["object"]
    with pytest.raises(ConfigError, match="was an object"):
        RunSpec.from_dict(d)


def test_the_docs_run_file_reads_as_documented():
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "runspec.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    spec = RunSpec.from_toml(block)
    assert spec.formation.names == ("d0", "d1") and spec.controller == "smc-pd"
    assert spec.network.link.latency_s == 0.02 and spec.faults == (Fault("d1", 12.0, "motor-off"),)
    assert spec.controller_settings == {"k_factors": [40.0, 3.0, 3.0, 3.0]} and spec.ground == Ground()
    assert RunSpec.from_toml(spec.to_toml()) == spec


def test_controller_settings_by_keyword_in_simulate_and_simulate_batch():
    tables = [{"prefilter_tau_s": 0.3}, {"r_diag": [1, 1, 2, 2]}]
    batch = simulate_batch(controller="lqr-i", controller_settings=tables, duration_s=1.0)
    for b, table in enumerate(tables):
        one = simulate(controller="lqr-i", controller_settings=table, duration_s=1.0)
        assert same_arrays(batch.result(b), one)
        assert same_arrays(one, run(RunSpec(controller_settings=table, duration_s=1.0)))
    assert not np.array_equal(batch.x[0], batch.x[1])

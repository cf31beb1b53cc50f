"""``hiform compare``: controllers by reference through the paper's study, the report's columns,
the ranking and the pairwise verdicts, one-line errors, and the code it shares with reproduce."""

import json

import pytest

from hiform.cli import main
from hiform.errors import ConfigError
from hiform.examples import example_files
from hiform.metrics import energy_indices
from hiform.paper.compare import compare, is_paper_formation, resolve_controllers
from hiform.paper.ranking import CRITERIA, compare_pairs, rank_controllers

# The top-level keys of reproduce's metrics.json (tests/test_reproduce.py), which compare keeps.
SCHEMA_KEYS = {"schema_version", "hiform_version", "created_utc", "python", "command", "runs",
               "smc_study", "job_wall_time_s", "comparison", "checks", "figures",
               "total_wall_time_s"}

CUSTOM = "hiform.examples.custom_pd:make_controller"

# A controller in a file of its own: the example's compiled law (compiled once per process) with
# other gains, under another name.
FILE_FACTORY = """
from hiform.control.base import FunctionController
from hiform.examples.custom_pd import PD_PARAMS, pd_law_compiled

def softer():
    params = list(PD_PARAMS)
    params[4] = 2.0          # kp_z
    return FunctionController(law=pd_law_compiled, params=params, name="softer pd")

def sluggish():
    params = list(PD_PARAMS)
    params[4] = 0.02         # kp_z: the climb takes minutes, the 25 s step ends unsettled
    return FunctionController(law=pd_law_compiled, params=params, name="sluggish pd")

def broken():
    raise RuntimeError("no gains")

def wrong():
    return object()
"""


@pytest.fixture(scope="module")
def factory_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("ctrl") / "my_pd.py"
    path.write_text(FILE_FACTORY)
    return path


@pytest.fixture(scope="module")
def three(tmp_path_factory, factory_file):
    """LQR-I, the example by module and a file's controller, on the step (nominal and mass
    mismatch), in this process (one compilation of the user law for both)."""
    out = tmp_path_factory.mktemp("compare")
    report = compare(["lqr-i", CUSTOM, f"{factory_file}:softer"], references="step",
                     cases="nominal,mass-mismatch", out_dir=out, jobs=1)
    return report, json.loads((out / "metrics.json").read_text())


def test_module_and_file_references_get_their_columns(three):
    report, data = three
    assert SCHEMA_KEYS <= set(data)
    assert list(data["controllers"]) == ["lqr-i", "custom-pd", "softer-pd"]
    assert set(data["runs"]) == {f"{k}/step{c}" for k in data["controllers"]
                                 for c in ("", "/mass-mismatch")}
    assert all(r["status"] == "success" for r in data["runs"].values())
    assert data["runs"]["softer-pd/step"]["settings"]["controller_settings"]["params"][4] == 2.0
    text = report.read_text()
    for header in ("| LQR-I paper | LQR-I ours | LQR-I dev | custom-pd ours | softer-pd ours |",
                   "| step change | custom-pd | — |", "| step change | softer-pd | — |",
                   "### LQR-I vs custom-pd", "### LQR-I vs softer-pd", "### custom-pd vs softer-pd"):
        assert header in text, header
    t4 = data["comparison"]["table4"]["step"]
    assert t4["KE_max_lqr_int_J"]["paper"] == 40.3168        # beside the paper's controller
    assert t4["KE_max_custom-pd_J"]["paper"] is None          # never beside another
    assert t4["KE_max_custom-pd_J"]["ours"] == data["runs"]["custom-pd/step"]["metrics"]["KE_max_J"]
    assert "E_KE_pct" not in t4                               # SMC-PD is not in this comparison
    assert data["comparison"]["table5"]["L-f1"]["softer-pd"]["ours"] is not None
    assert data["comparison"]["table8"]["step"]["custom-pd"]["L"]["total"]["paper"] is None


def test_ranking_and_pairs_follow_the_numbers(three):
    _, data = three
    runs = data["runs"]
    ke = {k: runs[f"{k}/step"]["metrics"]["KE_max_J"] for k in data["controllers"]}
    rows = data["ranking"]["peak_energy"]["by_where"]["step"]
    # both PDs' level-4 drones are still moving at 25 s: unsettled, so they share the last rank
    # whatever their numbers, marked; LQR-I is ranked on its own
    assert [runs[f"{k}/step"]["outcome"] for k in ke] == ["settled", "unsettled", "unsettled"]
    assert [(r["controller"], r["rank"], r["marked"]) for r in rows] == [
        ("lqr-i", 1, False), ("custom-pd", 2, True), ("softer-pd", 2, True)]
    assert [r["measured"] for r in rows] == [ke["lqr-i"], ke["custom-pd"], ke["softer-pd"]]
    assert set(data["ranking"]["robustness"]["by_where"]) == {"mass-mismatch"}
    assert len(data["pairwise"]) == 3
    pair = data["pairwise"][0]
    assert (pair["a"], pair["b"]) == ("lqr-i", "custom-pd")
    tp = {k: runs[f"{k}/step"]["metrics"]["t_PE_s"] for k in ("lqr-i", "custom-pd")}
    idx = energy_indices(ke["lqr-i"], ke["custom-pd"], tp["lqr-i"], tp["custom-pd"])
    assert pair["indices"]["step"]["E_KE_pct"] == pytest.approx(idx.e_ke_pct, rel=1e-12, abs=0)
    assert pair["a_better"] + pair["b_better"] + pair["ties"] == len(pair["rows"]) == 5


def test_lqr_i_column_is_reproduce_s(three, tmp_path):
    """Shared code: compare's LQR-I entries equal those of reproduce for the same run."""
    from hiform.paper.reproduce import reproduce

    _, data = three
    reproduce(tmp_path, only=["lqr-i/step", "lqr-i/step/mass-mismatch"], jobs=1, animation=False)
    rep = json.loads((tmp_path / "metrics.json").read_text())
    assert rep["comparison"]["table4"]["step"]["KE_max_lqr_int_J"] == \
        data["comparison"]["table4"]["step"]["KE_max_lqr_int_J"]
    assert {p: r["lqr-i"] for p, r in rep["comparison"]["table5"].items()} == \
        {p: r["lqr-i"] for p, r in data["comparison"]["table5"].items()}
    assert rep["comparison"]["table8"]["step"]["lqr-i"] == data["comparison"]["table8"]["step"]["lqr-i"]
    assert rep["runs"]["lqr-i/step/mass-mismatch"]["robustness"] == \
        data["runs"]["lqr-i/step/mass-mismatch"]["robustness"]
    assert rep["checks"] == [c for c in data["checks"]]


def test_another_formation_has_no_paper_values(tmp_path):
    square = next(p for p in example_files() if p.name == "square_4.toml")
    compare(["lqr-i", "smc-pd"], formation=square, references="step", cases="nominal",
            out_dir=tmp_path, jobs=1)
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["paper_formation"] is False and not data["checks"]
    t4 = data["comparison"]["table4"]["step"]
    assert t4["KE_max_lqr_int_J"]["paper"] is None and t4["E_KE_pct"]["paper"] is None
    assert t4["E_KE_pct"]["ours"] is not None                 # computed from our two runs
    assert set(data["comparison"]["table8"]["step"]["lqr-i"]) == {"level 1", "level 2", "level 3",
                                                                  "level 4"}
    assert all(r["lqr-i"]["paper"] is None for r in data["comparison"]["table5"].values())
    text = (tmp_path / "report.md").read_text()
    assert "not the paper's, so no published value is shown" in text and "LQR-I paper" not in text


def test_paper_formation_file_is_the_papers():
    from hiform.formation import load_formation

    files = {p.name: p for p in example_files()}
    assert is_paper_formation(None)
    assert is_paper_formation(load_formation(files["paper_formation.toml"]))
    assert not is_paper_formation(load_formation(files["vee_7.toml"]))


def test_keys_are_unique_and_never_a_built_in_name(factory_file):
    ctrls = resolve_controllers(["smc-pd", CUSTOM, f"{factory_file}:softer"])
    assert [c.key for c in ctrls] == ["smc-pd", "custom-pd", "softer-pd"]
    assert ctrls[2].source.startswith("/") and ctrls[0].source is None
    with pytest.raises(ConfigError, match="given twice"):
        resolve_controllers(["lqr-i", "lqr-i"])


def test_a_user_controller_named_like_a_built_in_is_renamed(tmp_path):
    f = tmp_path / "named.py"
    f.write_text("from hiform.control.base import FunctionController\n"
                 "from hiform.examples.custom_pd import PD_PARAMS, pd_law_compiled\n"
                 "def lqr():\n"
                 "    return FunctionController(law=pd_law_compiled, params=PD_PARAMS, name='lqr-i')\n")
    assert [c.key for c in resolve_controllers(["lqr-i", f"{f}:lqr"])] == ["lqr-i", "lqr-i-user"]


@pytest.mark.parametrize("args, words", [
    (["--controller", "lqr-i", "--controller", "no_such_module_xyz:make"],
     "cannot import module 'no_such_module_xyz'"),
    (["--controller", "FILE:broken"], "the factory raised RuntimeError: no gains"),
    (["--controller", "FILE:wrong"], "does not follow hiform's controller protocol"),
    (["--controller", "FILE:missing"], "has no attribute 'missing'"),
    (["--controller", "/no/such/file.py:make"], "no file"),
    (["--controller", "pid"], "unknown controller 'pid'"),
    (["--controller", "lqr-i", "--references", "circle"], "unknown reference 'circle'"),
    (["--controller", "lqr-i", "--cases", "gust"], "unknown case 'gust'"),
    (["--controller", "lqr-i", "--formation", "/no/such/formation.toml"], "formation.toml"),
])
def test_bad_input_exits_2_with_one_line(args, words, factory_file, tmp_path, capsys):
    args = [a.replace("FILE", str(factory_file)) for a in args]
    assert main(["compare", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "metrics.json").exists()


# ---------------------------------------------------------------- ranking on made-up numbers
def _run(ctrl, ke, tp, sep, cost, case="nominal", err_pct=None, status="success"):
    rec = {"controller": ctrl, "reference": "step", "case": case, "status": status,
           "metrics": {"KE_max_J": ke, "t_PE_s": tp, "min_separation_m": {"distance_m": sep},
                       "tracking_cost": {"swarm_total": cost}}}
    if err_pct is not None:
        rec["robustness"] = {"per_drone": {"L": {"final_error_pct": err_pct},
                                           "f1": {"final_error_pct": -err_pct / 2}}}
    return rec


def test_ranks_ties_and_missing_numbers_by_hand():
    runs = {"a/step": _run("a", 40.0, 7.0, 0.60, 100.0),
            "b/step": _run("b", 50.0, 7.005, 0.80, 100.05),      # t_PE, cost: ties with a
            "c/step": _run("c", 45.0, None, 0.70, 90.0),         # did not settle
            "a/step/disturbance": _run("a", 0, 0, 0, 0, "disturbance", 0.5),
            "b/step/disturbance": _run("b", 0, 0, 0, 0, "disturbance", 3.0),
            "c/step/disturbance": _run("c", 0, 0, 0, 0, "disturbance", 1.0, status="diverged")}
    r = rank_controllers(runs, ["a", "b", "c"], ["step"], ["nominal", "disturbance"])
    ranks = {k: {e["controller"]: e["rank"] for e in v["by_where"][w]}
             for k, v in r.items() for w in v["by_where"]}
    assert ranks["settling"] == {"a": 1, "b": 1, "c": 3}
    assert ranks["peak_energy"] == {"a": 1, "c": 2, "b": 3}
    assert ranks["separation"] == {"b": 1, "c": 2, "a": 3}
    assert ranks["tracking_cost"] == {"c": 1, "a": 2, "b": 2}
    assert ranks["robustness"] == {"a": 1, "b": 2, "c": 3}      # the diverged run ranks last
    assert r["peak_energy"]["mean_rank"] == {"a": 1.0, "b": 3.0, "c": 2.0}
    pairs = compare_pairs(runs, ["a", "b", "c"], ["step"], ["nominal", "disturbance"])
    ab = pairs[0]
    assert [(row["criterion"], row["better"]) for row in ab["rows"]] == [
        ("settling", None), ("peak_energy", "a"), ("separation", "b"), ("tracking_cost", None),
        ("robustness", "a")]
    assert (ab["a_better"], ab["b_better"], ab["ties"]) == (2, 1, 2)
    assert ab["indices"]["step"]["E_KE_pct"] == pytest.approx(100 * (40 - 50) / 90, rel=1e-12, abs=0)
    assert "step" not in pairs[1]["indices"]                    # c has no t_PE
    assert [c.key for c in CRITERIA] == list(r)


def test_an_unsettled_run_ranks_last_and_is_marked_by_hand():
    runs = {"a/step": _run("a", 40.0, 7.0, 0.60, 100.0),
            "b/step": _run("b", 10.0, 3.0, 0.90, 10.0),           # best numbers, but unsettled
            "c/step": _run("c", 45.0, 7.5, 0.70, 90.0)}
    runs["b/step"]["outcome"] = "unsettled"
    runs["c/step"]["outcome"] = "settled"
    r = rank_controllers(runs, ["a", "b", "c"], ["step"], ["nominal"])
    for crit, v in r.items():
        rows = {e["controller"]: e for e in v["by_where"]["step"]}
        assert rows["b"]["rank"] == 3 and rows["b"]["marked"] and rows["b"]["value"] is None, crit
        assert rows["b"]["outcome"] == "unsettled" and rows["b"]["measured"] is not None
        assert not rows["a"]["marked"] and not rows["c"]["marked"]
    crashed = dict(runs, **{"a/step": dict(runs["a/step"], outcome="crashed")})
    r = rank_controllers(crashed, ["a", "b", "c"], ["step"], ["nominal"])
    assert [(e["controller"], e["rank"]) for e in r["peak_energy"]["by_where"]["step"]] == \
        [("c", 1), ("a", 2), ("b", 2)]                           # both unranked runs share last
    pairs = compare_pairs(runs, ["a", "b"], ["step"], ["nominal"])
    assert all(row["better"] == "a" and row["b_outcome"] == "unsettled" for row in pairs[0]["rows"])
    assert pairs[0]["indices"]["step"]["b_outcome"] == "unsettled"  # its energy index is marked


def test_compare_ranks_an_unsettled_controller_last_and_marks_it(factory_file, tmp_path):
    report = compare(["lqr-i", f"{factory_file}:sluggish"], references="step", cases="nominal",
                     out_dir=tmp_path, jobs=1)
    data = json.loads((tmp_path / "metrics.json").read_text())
    slow = data["runs"]["sluggish-pd/step"]
    assert slow["status"] == "success" and slow["outcome"] == "unsettled" and slow["outcome_reason"]
    assert data["runs"]["lqr-i/step"]["outcome"] == "settled"
    # its peak energy is far below LQR-I's: ranked on its number it would come first
    assert slow["metrics"]["KE_max_J"] < data["runs"]["lqr-i/step"]["metrics"]["KE_max_J"]
    for crit, v in data["ranking"].items():
        rows = {e["controller"]: e for e in v["by_where"]["step"]}
        assert rows["sluggish-pd"]["rank"] == 2 and rows["sluggish-pd"]["marked"], crit
        assert rows["lqr-i"]["rank"] == 1 and not rows["lqr-i"]["marked"], crit
    text = report.read_text()
    ke = f"{slow['metrics']['KE_max_J']:.4f} **unsettled** (2)"
    assert f"| sluggish-pd | 2.00 | {ke} |" in text
    assert "| sluggish-pd | `" in text and "0/1 (sluggish-pd/step **unsettled**)" in text
    assert "| step change | sluggish-pd **unsettled** |" in text

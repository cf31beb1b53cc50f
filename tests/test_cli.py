"""The command line: JSON output, exit statuses, one-line errors."""

import json
import subprocess
import sys

import pytest

from hiform.cli import main


def test_run_json_has_the_documented_fields(capsys):
    assert main(["run", "--controller", "lqr-i", "--reference", "step", "--duration", "3", "--json"]) == 3  # unsettled
    out = json.loads(capsys.readouterr().out)
    for key in ("controller", "reference", "duration_s", "names", "status", "hiform_version",
                "KE_max_J", "t_PE_s", "d_min_m", "final_position_m", "min_separation_m"):
        assert key in out
    assert out["status"] == "success" and out["duration_s"] == 3.0
    assert len(out["d_min_m"]) == 45 and "L-f1" in out["d_min_m"] and "f8-f9" in out["d_min_m"]


def test_run_writes_result_and_figure(tmp_path, capsys):
    assert main(["run", "--controller", "smc-pd", "--duration", "2", "--out", str(tmp_path)]) == 3  # unsettled
    assert "smc-pd" in capsys.readouterr().out
    for name in ("result.npz", "summary.json", "trajectory_3d.png"):
        assert (tmp_path / name).stat().st_size > 0


BAD_FORMATIONS = {
    "cycle": '[[drone]]\nname="A"\nleader="B"\noffset_m=[1,0,0]\ninitial_position_m=[0,0,0]\n'
             '[[drone]]\nname="B"\nleader="A"\noffset_m=[1,0,0]\ninitial_position_m=[1,0,0]\n',
    "syntax": '[[drone]\nname="A"\n',
    "nan": '[[drone]]\nname="A"\ninitial_position_m=[0,nan,0]\n',
    "huge-gain": '[[drone]]\nname="A"\ninitial_position_m=[0,0,0]\n[drone.gains]\nx_P=' + "9" * 400 + "\n",
    "huge-position": '[[drone]]\nname="A"\ninitial_position_m=[0,' + "9" * 400 + ',0]\n',
}


@pytest.mark.parametrize("args", [
    ["run", "--controller", "pid"],
    ["run", "--reference", "circle"],
    ["run", "--duration", "-1"],
    ["run", "--dt", "0"],
    ["run", "--formation", "/nonexistent/formation.toml"],
    ["run", "--duration", "1e308"],
    ["run", "--dt", "1e-9"],
    ["run", "--dt", "1e-300"],
    ["run", "--substeps", "1000000000"],
    ["run", "--duration", "10", "--record-every", "5000"],
    ["run", "--dt", "30"],
    ["run", "--duration", "inf"],
    ["run", "--substeps", "0"],
    ["run", "--threads", "-1"],
    ["run", "--case", "gust"],
    ["run", "--method", "euler"],
    ["run", "--formation", "/"],
    ["formation", "new", "--shape", "circle"],
    ["formation", "show", "/"],
    ["formation"],
    [],
    ["reproduce", "--only", ","],
    ["reproduce", "--only", "lqr-i/loop"],
] + [["run", "--formation", f"@{k}"] for k in BAD_FORMATIONS])
def test_bad_input_exits_2_with_one_line(args, tmp_path):
    args = list(args)
    if args and args[-1].startswith("@"):
        path = tmp_path / f"{args[-1][1:]}.toml"
        path.write_text(BAD_FORMATIONS[args[-1][1:]])
        args[-1] = str(path)
    proc = subprocess.run([sys.executable, "-m", "hiform.cli", *args], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in proc.stderr
    assert len(lines[0]) < 400  # values are echoed cut short
    assert proc.stdout == ""


def test_cost_errors_say_how_much_and_what_to_change():
    from hiform.errors import ConfigError
    from hiform.simulation import simulate

    with pytest.raises(ConfigError, match=r"needs .* GiB .* the machine has .* GiB: record fewer "
                                          r"samples \(--record-every\) or take a coarser step"):
        simulate(duration_s=25.0, dt_s=1e-7)


def test_absurd_thread_counts_are_capped_with_a_warning(capsys):
    import os

    assert main(["run", "--duration", "1", "--threads", "1000", "--json"]) == 3  # unsettled
    err = capsys.readouterr().err
    assert f"threads = 1000 is more than this machine's {os.cpu_count()} CPUs" in err


def test_diverging_run_exits_1_and_still_prints_json(tmp_path):
    # An SMC-PD with far too small switching gains and a heavy plant is not bad input: it diverges.
    code = ("import sys, json; from hiform.cli import main;"
            "sys.exit(main(['run', '--controller', 'lqr-i', '--case', 'thrust-gain', '--dt', '0.5',"
            " '--substeps', '1', '--method', 'rk4', '--duration', '5', '--json']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "diverged" and "diverged at t =" in out["message"]
    assert "diverged" in proc.stderr


def test_formation_new_and_show(tmp_path, capsys):
    path = tmp_path / "tree.toml"
    assert main(["formation", "new", "--shape", "tree", "--drones", "13", "-o", str(path)]) == 0
    assert main(["formation", "show", str(path)]) == 0
    assert "d0" in capsys.readouterr().out


def test_examples_are_shipped_and_copied(tmp_path, capsys):
    assert main(["examples"]) == 0
    listed = capsys.readouterr().out.splitlines()
    names = {line.split()[0] for line in listed[:-1]}  # the last line says where they are
    assert {"custom_pd.py", "paper_formation.toml", "vee_7.toml"} <= names
    assert main(["examples", "--copy", str(tmp_path)]) == 0
    assert f"copied {len(names)} example files" in capsys.readouterr().out
    assert {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()} == names
    (tmp_path / "vee_7.toml").write_text("# mine\n")
    assert main(["examples", "--copy", str(tmp_path)]) == 0
    assert "0 example files" in capsys.readouterr().out
    assert (tmp_path / "vee_7.toml").read_text() == "# mine\n"


def test_formation_files_write_vectors_inline_and_show_keeps_columns(tmp_path, capsys):
    from hiform.formation import chain_formation, format_formation, load_formation, save_formation

    f = chain_formation(12)
    text = save_formation(f, tmp_path / "c.toml").read_text()
    assert "offset_m = [-1.0, 0.0, 0.0]" in text and "[\n" not in text
    assert load_formation(tmp_path / "c.toml").to_dict() == f.to_dict()
    lines = format_formation(f).splitlines()[1:]
    assert len({line.index("initial") for line in lines}) == 1  # levels 1-12 in one column


def test_controllers_by_reference(tmp_path, capsys):
    law_file = tmp_path / "my_law.py"
    law_file.write_text(
        "from hiform.control.base import FunctionController\n"
        "def hover(t, x, c, sp, spdot, x0, cp, u, cdot, aux):\n"
        "    u[0] = cp[0] - 2.0 * (x[11] - sp[2]) + 2.0 * x[2]\n"
        "def make():\n"
        "    return FunctionController(law=hover, params=[7.848], name='hover')\n"
        "def broken():\n"
        "    raise RuntimeError('no gains')\n"
        "def wrong():\n"
        "    return object()\n")
    assert main(["run", "--controller", f"{law_file}:make", "--duration", "0.2", "--json"]) == 3  # unsettled
    assert json.loads(capsys.readouterr().out)["status"] == "success"
    assert main(["run", "--controller", "hiform.examples.custom_pd:make_controller", "--duration",
                 "0.2", "--json"]) == 3  # unsettled
    capsys.readouterr()
    for ref, words in ((f"{law_file}:broken", "the factory raised RuntimeError: no gains"),
                       (f"{law_file}:wrong", "does not follow hiform's controller protocol"),
                       (f"{law_file}:missing", "has no attribute 'missing'"),
                       ("no_such_module_xyz:make", "cannot import module 'no_such_module_xyz'"),
                       (f"{tmp_path}/nofile.py:make", "no file"),
                       ("pid", "unknown controller 'pid'")):
        assert main(["run", "--controller", ref, "--duration", "0.2"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (ref, err)


def test_threads_do_not_change_the_cli_figures(tmp_path, capsys):
    # The real threaded kernel through the command line: 111 drones on 2 threads as on 1.
    from hiform.formation import save_formation, tree_formation

    path = str(tmp_path / "tree.toml")
    save_formation(tree_formation(111, branching=10), path)
    outs = []
    for threads in ("1", "2"):
        assert main(["run", "--formation", path, "--duration", "2", "--threads", threads, "--json"]) == 3  # unsettled
        out = json.loads(capsys.readouterr().out)
        out.pop("wall_time_s")
        outs.append(out)
    assert outs[0] == outs[1]


def _run_cli(args):
    """``main(args)`` with its stdout and stderr captured: (status, out, err)."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(args)
    return code, out.getvalue(), err.getvalue()


def test_run_sampled_with_links_is_reproducible_and_shows_re_attachment():
    import json as _json

    args = ["run", "--controller", "lqr-i", "--reference", "step", "--rate-hz", "100",
            "--latency-ms", "20", "--loss", "0.1", "--seed", "1", "--json"]
    outs = []
    for _ in range(2):
        code, out, err = _run_cli(args)
        assert code == 0, err
        d = _json.loads(out)
        d.pop("wall_time_s")
        outs.append(d)
    assert outs[0] == outs[1]
    assert outs[0]["network_stats"]["lost"] > 0 and outs[0]["sampled"]["control_rate_hz"] == 100
    code, out, err = _run_cli(args + ["--fault", "f4@8"])
    d = _json.loads(out)
    assert code == 0, err
    assert any(e["drone"] == "f8" and e["old_leader"] == "f4" and e["new_leader"] == "f1" for e in d["events"])
    assert d["drone_status"]["f4"] == "silent"


@pytest.mark.parametrize("extra, needle", [
    (["--loss", "0.1"], "--rate-hz"),
    (["--rate-hz", "100", "--latency-ms", "-1"], "latency"),
    (["--rate-hz", "100", "--loss", "1.5"], "loss"),
    (["--rate-hz", "100", "--burst", "0.2"], "burst"),
    (["--rate-hz", "100", "--fault", "f99@3"], "f99"),
    (["--rate-hz", "70"], "divide"),
])
def test_run_bad_network_settings_exit_2(extra, needle):
    code, out, err = _run_cli(["run", "--duration", "1"] + extra)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]

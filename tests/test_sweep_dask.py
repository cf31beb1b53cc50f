"""``hiform sweep run`` on Dask: an external scheduler and worker on 127.0.0.1, and the default
LocalCluster killed with SIGKILL and resumed (issue 14). Every server binds to 127.0.0.1, has no
dashboard and is stopped by the fixtures, with timeouts."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import distributed  # noqa: E402,F401  (the cluster extra; the test extra installs it: no skip)

from hiform.cli import main  # noqa: E402
from hiform.studies import read_results, run_study  # noqa: E402

SRC = str(Path(__file__).resolve().parents[1] / "src")

SPEC = """
description = "dask test"
seed = 11
[base]
controller = "lqr-i"
duration_s = 10.0
[[axis]]
param = "plant.mass_kg.level.4"
linspace = [0.7, 1.3, 4]
[[axis]]
param = "plant.thrust_gain"
values = [1.0, 0.9, 0.8, 0.7]
[draw]
"disturbance.force_N" = { uniform = [-1.0, 0.0] }
"""


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("dask") / "spec.toml"
    p.write_text(SPEC, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def reference(spec, tmp_path_factory):
    """The study flown in this process, in chunks of 3: what every other way must give."""
    out = tmp_path_factory.mktemp("ref") / "out"
    run_study(spec, out, workers=0, chunk=3)
    return read_results(out)


@pytest.fixture
def external_cluster(tmp_path):
    """``dask scheduler`` and one ``dask worker`` named ext-worker, on 127.0.0.1, no dashboard."""
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file),
             "--idle-timeout", "120"],
            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sched_file.exists(), "the scheduler did not start in 60 s"
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--name", "ext-worker",
             "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0", "--death-timeout", "60"],
            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


def test_external_scheduler_and_worker_run_the_study(spec, reference, external_cluster, tmp_path, capsys):
    out = tmp_path / "ext"
    assert main(["sweep", "run", str(spec), "--out", str(out), "--scheduler", external_cluster,
                 "--chunk", "4"]) == 0
    text = capsys.readouterr().out
    assert "chunks by worker: ext-worker: 4" in text, text
    # another chunk size, another process: the same table, bit for bit
    pd.testing.assert_frame_equal(read_results(out), reference, check_exact=True)


def _tree(pid: int) -> list[int]:
    import psutil

    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pids) -> list[int]:
    import psutil

    return [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]


def _files(out: Path) -> dict:
    return {p.name: (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(out.glob("runs-*.parquet"))}


def test_sigkill_then_resume_equals_an_uninterrupted_run(spec, reference, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-c", "import sys; from hiform.cli import main; sys.exit(main())",
           "sweep", "run", str(spec), "--out", str(out), "--workers", "2", "--chunk", "1"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(out.glob("runs-*.parquet"))) < 2:
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.02)
        children = _tree(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert children, "the LocalCluster's worker processes were not seen"
    deadline = time.monotonic() + 20
    while _alive(children) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(children), f"worker processes outlived their client: {_alive(children)}"
    done = _files(out)
    assert 2 <= len(done) < 16, f"killed too late to test resume: {len(done)} of 16 chunks"
    # no partial file is visible: what the reader sees is whole chunks
    partial = pd.read_parquet(out)
    assert len(partial) == len(done)
    # a changed spec is refused
    changed = tmp_path / "changed.toml"
    changed.write_text(SPEC.replace("0.7, 1.3, 4", "0.7, 1.3, 5"), encoding="utf-8")
    assert main(["sweep", "run", str(changed), "--out", str(out), "--resume"]) == 2
    # resume on the default LocalCluster, with another chunk size
    summary = run_study(spec, out, resume=True, workers=2, chunk=3)
    assert summary.n_done_before == len(done) and summary.n_flown == 16 - len(done)
    # the processes hiform started: one Numba thread and one BLAS thread each
    assert summary.threads and all(t == (1, "1") for t in summary.threads.values()), summary.threads
    after = _files(out)
    assert {k: after[k] for k in done} == done, "a finished chunk file was touched"
    pd.testing.assert_frame_equal(read_results(out), reference, check_exact=True)
    # the killed writer's temporary files were removed by the resume, which held the lock
    assert not list(out.glob("_tmp-*")) and not list(out.glob(".*.part*"))
    assert not (out / "_lock.json").exists()

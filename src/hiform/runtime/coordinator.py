"""The coordinator of ``hiform fly``: spawn the drone nodes, pace the run, inject faults, stop.

:func:`fly` opens a Zenoh router on ``tcp/127.0.0.1:<free port>`` (multicast scouting off: nothing
leaves the loopback) or connects to ``endpoint``, spawns the node processes
(:func:`hiform.runtime.node.serve`, ``drones_per_process`` drones each), checks every drone's
liveliness token before t = 0, then

* **lockstep**: one barrier per control period. The coordinator's ``go k`` carries which drones
  have failed and how many samples each has published by its sample of period k; a node waits
  (bounded) for those of its sources' messages, runs its drone's period and answers ``done k``
  with its recorded samples. A killed or frozen drone leaves the barrier. The result equals
  :func:`hiform.simulate` with the same settings (a kill or freeze is, for the others, the
  simulator's ``silent`` fault at the same time).
* **realtime**: the nodes pace themselves on the wall clock from a common start; a node that ends
  a period after the next one began counts a deadline miss. Failures are seen through liveliness
  tokens and the link timeout.

Faults ``kill`` (SIGKILL of the drone's process) and ``freeze`` (SIGSTOP) are the coordinator's;
``silent`` and ``motor-off`` are the simulator's, applied by the node itself. Every wait is bounded
and every child is killed and joined before :func:`fly` returns, whatever happened.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from dataclasses import dataclass

import numpy as np

from hiform.errors import ConfigError, shown

__all__ = ["fly", "FlyRun", "FlyError", "parse_fly_fault", "run_setup", "MODES", "RUNTIME_KINDS"]

MODES = ("lockstep", "realtime")
RUNTIME_KINDS = ("kill", "freeze")
"""Fault kinds of the runtime, beside the simulator's ``silent`` and ``motor-off``."""

READY_TIMEOUT_S = 120.0
"""Longest wait for the node processes to start (import, load the compiled loop, open Zenoh)."""


class FlyError(ConfigError):
    """Bad input to :func:`fly` or a runtime that could not start (one line, exit 2)."""


@dataclass(frozen=True)
class FlyRun:
    """A distributed flight: its :class:`~hiform.result.SimResult` and runtime statistics
    (``runtime``: per drone pid, messages sent/received through Zenoh, latency, deadline misses;
    the mode, processes, periods and wall time)."""

    result: object
    runtime: dict


def parse_fly_fault(text: str):
    """``(name, time_s, kind)`` of ``NAME@SECONDS[:KIND]``, kind one of silent, motor-off, kill, freeze."""
    from hiform.network import parse_fault

    head, _, kind = str(text).partition(":")
    if kind in RUNTIME_KINDS:
        f = parse_fault(head)
        return f.drone, f.time_s, kind
    f = parse_fault(text)
    return f.drone, f.time_s, f.kind


def _kill(p):
    try:
        os.kill(p.pid, signal.SIGKILL)
    except (ProcessLookupError, TypeError):
        pass


def fly(formation=None, controller: str = "lqr-i", reference: str = "step", duration_s: float | None = None,
        *, mode: str = "lockstep", control_rate_hz: float = 100.0, dt_s: float = 0.01, network=None,
        faults=(), seed: int = 0, discrete_design: bool = True, drones_per_process: int = 1,
        swarm: str | None = None, endpoint: str | None = None, listen: str | None = None,
        lease_ms: int = 1000, external: bool = False, record_dir=None, progress=None) -> FlyRun:
    """Fly a formation with every drone its own process (module docstring).

    Parameters are :func:`hiform.simulate`'s sampled-data ones, plus ``mode`` ("lockstep" or
    "realtime"), ``faults`` as ``NAME@SECONDS[:KIND]`` strings (kinds silent, motor-off, kill,
    freeze), ``drones_per_process``, ``swarm`` (the key prefix's name, default ``run<pid>``),
    ``endpoint`` (a Zenoh router to connect to instead of the coordinator's own), ``listen`` (the
    coordinator router's endpoint, default ``tcp/127.0.0.1:<free port>``), ``lease_ms`` (Zenoh's
    link lease: how soon a frozen process's token vanishes) and ``external``: no process is
    spawned, the drones are nodes started on their own (``hiform node``, one drone each, the same
    settings and ``swarm``), coordinated over Zenoh (:mod:`hiform.runtime.control`);
    ``record_dir``: write the samples there as they arrive (:mod:`hiform.runtime.recorder`).

    Returns
    -------
    FlyRun
        ``result``: the :class:`~hiform.result.SimResult` (status success, diverged or
        interrupted; ``drone_status`` ``killed`` / ``frozen`` for the runtime's faults);
        ``runtime``: the statistics of :mod:`hiform.runtime.recorder`.

    Raises
    ------
    FlyError
        Bad input (an unknown drone in a fault, ``mode``), a node process that fails or does not
        start, an unanswered barrier; :class:`~hiform.runtime.zsession.ZenohError` when the
        router cannot listen (port in use) or the endpoint cannot be reached.

    Examples
    --------
    Ten drone processes for one second (``tests/test_runtime.py`` runs this and checks it)::

        from hiform.runtime import fly
        run = fly(controller="lqr-i", duration_s=1.0, control_rate_hz=100)
        len(run.runtime["pids"]), run.result.status.value   # (10, 'success')
    """
    from hiform.runtime.node import serve, settings_fingerprint
    from hiform.runtime.recorder import Recorder
    from hiform.runtime.zsession import close_session, free_port, open_session
    from hiform.simulation import sampled_setup

    wall0 = time.perf_counter()
    if mode not in MODES:
        raise FlyError(f"mode {shown(mode)}: valid {', '.join(MODES)}")
    if not isinstance(controller, str):
        raise FlyError("fly takes a controller by name (each process builds its own)")
    if int(drones_per_process) < 1:
        raise FlyError(f"drones_per_process must be >= 1, got {shown(drones_per_process)}")
    parsed = [parse_fly_fault(f) for f in (faults or [])]
    setup = run_setup(formation, controller, reference, duration_s, dt_s=dt_s, control_rate_hz=control_rate_hz,
                      network=network, faults=faults, seed=seed, discrete_design=discrete_design)
    if external and any(k in RUNTIME_KINDS for _, _, k in parsed):
        raise FlyError("--fault ...:kill and :freeze need the drones' processes: not with --external")
    if external and not swarm:
        raise FlyError("--external needs --swarm NAME, the one given to every hiform node")
    run = sampled_setup(**setup)
    prob, timing = run.prob, run.timing
    names = list(prob.names)
    n = len(names)
    proc_faults = {}
    for d, t, k in parsed:
        if d not in names:
            raise FlyError(f"fault {d}@{t:g}:{k}: no drone named {shown(d)} in the formation")
        if k in RUNTIME_KINDS:
            proc_faults.setdefault(d, (t, k))
    if not external:
        _warm_up(run)
    swarm = swarm or f"run{os.getpid()}"
    order = [int(i) for i in prob.order]
    k_per = int(drones_per_process)
    groups = [[names[i] for i in order[g:g + k_per]] for g in range(0, n, k_per)]
    group_of = {d: gi for gi, g in enumerate(groups) for d in g}

    if endpoint is None:
        listen = listen or f"tcp/127.0.0.1:{free_port()}"
        session = open_session("router", listen=listen, lease_ms=lease_ms)
        connect = listen
    else:
        session = open_session("client", connect=endpoint, lease_ms=lease_ms, timeout_s=3.0)
        connect = endpoint
    ctx = multiprocessing.get_context("spawn")
    procs, conns = [], []
    rec = Recorder(run, names, record_dir)
    interrupted = False
    old_term = signal.getsignal(signal.SIGTERM)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    stopped = set()  # process groups killed or frozen
    finished = set()  # process groups whose final statistics are in
    frozen = []
    try:
        signal.signal(signal.SIGTERM, on_term)
        if external:
            from hiform.runtime.control import ZenohConn, down_key, up_key

            groups[:] = [[names[i]] for i in order]
            group_of.clear()
            group_of.update({g[0]: gi for gi, g in enumerate(groups)})
            for g in groups:
                conns.append(ZenohConn(session, down_key(swarm, g[0]), up_key(swarm, g[0])))
                procs.append(_Remote())
        else:
            for g in groups:
                a, b = ctx.Pipe()
                spec = {"setup": setup, "drones": g, "swarm": swarm, "connect": connect, "lease_ms": lease_ms}
                p = ctx.Process(target=serve, args=(spec, b), daemon=True, name=f"hiform-node-{g[0]}")
                p.start()
                b.close()
                procs.append(p)
                conns.append(a)
        if progress and external:
            progress(f"waiting for {n} nodes of swarm {swarm!r} on {connect}")
        pids = {}
        fingerprint = settings_fingerprint(setup)
        deadline = time.monotonic() + READY_TIMEOUT_S
        for gi, c in enumerate(conns):
            left = deadline - time.monotonic()
            if left <= 0 or not c.poll(left):
                raise FlyError(f"the node process of {', '.join(groups[gi])} did not start within "
                               f"{READY_TIMEOUT_S:g} s")
            try:
                msg = c.recv()
            except (EOFError, OSError):
                msg = ("error", "its process ended")
            if msg[0] != "ready":
                raise FlyError(f"the node process of {', '.join(groups[gi])} failed at start: {msg[1]}")
            if msg[3] != fingerprint:
                raise FlyError(f"the node of {', '.join(groups[gi])} was started with other settings "
                               f"(give hiform node the same options as hiform fly)")
            for d in msg[2]:
                pids[d] = msg[1]
            if external:
                while c.poll(0):  # its repeated announcements
                    c.recv()
        _await_tokens(session, swarm, names, 20.0)
        rec.pids = pids
        if progress:
            progress(f"{n} drones in {len(procs)} processes ready, flying ({mode})")
        ticks = timing.ticks
        n_ticks = run.n_out * timing.tpo
        n_periods = n_ticks // ticks + 1
        h = timing.h
        t0 = time.time() + 0.5
        for c in conns:
            c.send(("start", mode, t0))
        rec.flight_start = time.perf_counter()
        status = np.zeros(n, dtype=np.int64)
        npub = np.zeros(n, dtype=np.int64)
        f_time = run.f_time
        pending = dict(proc_faults)
        if mode == "lockstep":
            for k in range(n_periods):
                t = k * ticks * h
                for d, (tf, kind) in list(pending.items()):
                    if t >= tf - 1e-9:
                        gi = group_of[d]
                        p = procs[gi]
                        os.kill(p.pid, signal.SIGKILL if kind == "kill" else signal.SIGSTOP)
                        if kind == "freeze":
                            frozen.append(p)
                        stopped.add(gi)
                        for dd in groups[gi]:
                            j = names.index(dd)
                            if status[j] == 0:
                                status[j] = 1
                            rec.stop_drone(j, t, "killed" if kind == "kill" else "frozen")
                        del pending[d]
                expected = npub.copy()
                for j in range(n):
                    if status[j] == 0 and t < f_time[j] - 1e-9 and group_of[names[j]] not in stopped:
                        expected[j] += 1
                vec = status.copy()
                for j in range(n):
                    if vec[j] == 0 and t >= f_time[j] - 1e-9:
                        vec[j] = 1
                live = [gi for gi in range(len(procs)) if gi not in stopped]
                for gi in live:
                    conns[gi].send(("go", k, vec, npub.copy(), expected))
                for gi in live:
                    msg = _get(conns[gi], procs[gi], 30.0)
                    if msg is None or msg[0] != "done":
                        raise FlyError(f"the node process of {', '.join(groups[gi])} stopped answering at "
                                       f"t = {t:g} s" + (f": {msg[1]}" if msg and msg[0] == "error" else ""))
                    for d, (rows, st_code, np_i) in msg[2].items():
                        j = names.index(d)
                        rec.add(j, rows)
                        status[j] = max(status[j], st_code)
                        npub[j] = np_i
                rec.checkpoint()
        else:
            end = t0 + n_periods * timing.period_s + 10.0
            done = set()
            while len(done - stopped) < len(procs) - len(stopped) and time.time() < end:
                now = time.time() - t0
                for d, (tf, kind) in list(pending.items()):
                    if now >= tf:
                        gi = group_of[d]
                        os.kill(procs[gi].pid, signal.SIGKILL if kind == "kill" else signal.SIGSTOP)
                        if kind == "freeze":
                            frozen.append(procs[gi])
                        stopped.add(gi)
                        for dd in groups[gi]:
                            rec.stop_drone(names.index(dd), max(now, 0.0), "killed" if kind == "kill" else "frozen")
                        del pending[d]
                for gi, c in enumerate(conns):
                    if gi in stopped or gi in done:
                        continue
                    while c.poll():
                        msg = c.recv()
                        if msg[0] == "rows":
                            for d, items in msg[1].items():
                                for _k, rows, _s, _n in items:
                                    rec.add(names.index(d), rows)
                        elif msg[0] == "final":
                            rec.final(msg[1])
                            c.send(("bye",))
                            done.add(gi)
                            finished.add(gi)
                            break
                        elif msg[0] == "error":
                            raise FlyError(f"node process of {', '.join(groups[gi])}: {msg[1]}")
                rec.checkpoint()
                time.sleep(0.005)
        rec.flight_s = time.perf_counter() - rec.flight_start
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, old_term)
        for p in frozen:  # stopped processes answer nothing: killed now, not waited for
            _kill(p)
        _shutdown(procs, conns, stopped | finished, rec, interrupted or mode == "lockstep")
        close_session(session)
        rec.wall_s = time.perf_counter() - wall0
    return rec.finish(interrupted=interrupted, mode=mode, groups=groups, wall0=wall0)


class _Remote:
    """Stands for the process of a node started on its own: nothing to join or kill here."""

    pid = None

    def is_alive(self):
        return True

    def join(self, timeout=None):
        return None


def run_setup(formation, controller, reference, duration_s, *, dt_s, control_rate_hz, network, faults, seed,
              discrete_design) -> dict:
    """The keywords of :func:`hiform.simulation.sampled_setup` for a flight, as every node builds
    its arrays from them (the simulator's faults only; kill and freeze are the coordinator's)."""
    parsed = [parse_fly_fault(f) for f in (faults or [])]
    sim_faults = [f"{d}@{t!r}:{k}" for d, t, k in parsed if k not in RUNTIME_KINDS]
    return dict(formation=formation, controller=controller, reference=reference, duration_s=duration_s,
                dt_s=dt_s, control_rate_hz=control_rate_hz, network=network, faults=sim_faults, seed=seed,
                discrete_design=discrete_design)


def _warm_up(run):
    """Compile (or load) the node's loop here once, so that the node processes load it from
    Numba's cache instead of compiling it each at once."""
    from hiform.engine.bundles import Record
    from hiform.engine.sampled import run_window
    from hiform.engine.sampling import sampled_bundles

    prob = run.prob
    n, ns = prob.z0.shape
    na = len(run.ctrl.aux_names)
    b = sampled_bundles(prob, run.timing, run.n_out, run.record_every, run.network, run.f_time, run.f_kind,
                        run.ground, np.full(n, run.seed, dtype=np.int64), False, record=False)
    rec = Record(np.zeros((1, n, ns)), np.zeros((1, n, 4)), np.zeros((1, n, 3)), np.zeros((1, n, na)))
    run_window(b.law, b.smp, b.z, b.drones, b.refs, b.links, b.flt, b.st, b.stats, rec, b.s, 0, 0, 0)


def _get(conn, proc, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if conn.poll(0.05):
            try:
                return conn.recv()
            except (EOFError, OSError):
                return None
        if not proc.is_alive():
            return None
    return None


def _await_tokens(session, swarm, names, timeout_s):
    """Wait until every drone's liveliness token is seen (bounded)."""
    end = time.monotonic() + timeout_s
    want = set(names)
    while time.monotonic() < end:
        seen = set()
        for reply in session.liveliness().get(f"hiform/{swarm}/*/alive", timeout=2.0):
            try:
                seen.add(str(reply.ok.key_expr).split("/")[-2])
            except Exception:
                pass
        if want <= seen:
            return
        time.sleep(0.1)
    missing = sorted(want - seen)
    raise FlyError(f"liveliness tokens of {', '.join(missing[:5])} not seen within {timeout_s:g} s")


def _shutdown(procs, conns, stopped, rec, ask_final):
    """Collect the nodes' final statistics (bounded), then make sure no child is left."""
    for gi, c in enumerate(conns):
        if gi in stopped or not procs[gi].is_alive():
            continue
        try:
            if ask_final:
                c.send(("stop",))
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                msg = _get(c, procs[gi], max(end - time.monotonic(), 0.01))
                if msg is None:
                    break
                if msg[0] == "rows" and not rec.closed:
                    for d, items in msg[1].items():
                        for _k, rows, _s, _n in items:
                            rec.add(rec.names.index(d), rows)
                elif msg[0] == "final":
                    rec.final(msg[1])
                    c.send(("bye",))
                    break
        except (OSError, EOFError, BrokenPipeError):
            pass
    for p in procs:
        p.join(timeout=5.0)
    for p in procs:
        if p.is_alive():
            _kill(p)
            p.join(timeout=5.0)
    for c in conns:
        c.close()

"""``hiform fly`` and ``hiform node``: the command line of the distributed runtime (:func:`hiform.runtime.fly`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["add_parser", "command", "command_node"]


def _add_flight_options(p, positive_float) -> None:
    from hiform.references import REFERENCES
    from hiform.simulation import CONTROLLERS

    p.add_argument("--controller", choices=list(CONTROLLERS), default="lqr-i")
    p.add_argument("--reference", choices=list(REFERENCES), default="step")
    p.add_argument("--formation", type=Path, default=None, help="formation TOML file (default: the paper's)")
    p.add_argument("--duration", type=positive_float, default=None, help="run length [s]")
    p.add_argument("--dt", type=positive_float, default=0.01, help="output step [s] (default 0.01)")


def add_parser(sub, positive_float, positive_int) -> None:
    """Register ``hiform fly`` and ``hiform node`` on the ``hiform`` subparsers ``sub``."""
    from hiform.network.cli_args import add_network_arguments
    from hiform.runtime.coordinator import MODES

    p = sub.add_parser("fly", help="fly a formation with every drone its own process, over Zenoh")
    _add_flight_options(p, positive_float)
    p.add_argument("--mode", choices=list(MODES), default="lockstep",
                   help="lockstep: a barrier per control period, equal to hiform run; realtime: wall-clock "
                        "pacing, deadline misses counted (default lockstep)")
    p.add_argument("--drones-per-process", type=positive_int, default=1, metavar="K",
                   help="drone nodes per process, each its own publisher and subscribers (default 1)")
    p.add_argument("--swarm", default=None, help="name in the Zenoh keys hiform/<swarm>/<drone>/state")
    p.add_argument("--endpoint", default=None, metavar="ENDPOINT",
                   help="a Zenoh router to connect to (default: the coordinator's own router on "
                        "tcp/127.0.0.1:<free port>)")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="the coordinator router's endpoint (default tcp/127.0.0.1:<free port>)")
    p.add_argument("--lease-ms", type=positive_int, default=1000,
                   help="Zenoh link lease [ms]: how soon a frozen process's liveliness token vanishes")
    p.add_argument("--external", action="store_true",
                   help="spawn nothing: coordinate the drones started with hiform node (same options, "
                        "same --swarm)")
    p.add_argument("--out", type=Path, default=None, help="directory for result.npz and summary.json, and the record "
                   "written as it comes (record_*.npy)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_network_arguments(p)
    q = sub.add_parser("node", help="one drone of a hiform fly --external swarm, on its own (one per host)")
    _add_flight_options(q, positive_float)
    q.add_argument("--swarm", required=True, help="the swarm's name, as given to hiform fly --external")
    q.add_argument("--drone", required=True, help="the drone this node flies (a name of the formation)")
    q.add_argument("--endpoint", required=True, metavar="ENDPOINT",
                   help="the Zenoh router to connect to (hiform fly --external's --listen, or a shared router)")
    q.add_argument("--lease-ms", type=positive_int, default=1000, help="Zenoh link lease [ms]")
    q.add_argument("--wait-s", type=positive_float, default=120.0,
                   help="longest wait for the coordinator [s] (default 120)")
    add_network_arguments(q)


def _setup(args, formation):
    from hiform.errors import ConfigError
    from hiform.network.cli_args import network_kwargs
    from hiform.runtime.coordinator import parse_fly_fault, run_setup

    if args.clock_phase:
        raise ConfigError(f"hiform {args.command}: --clock-phase is not supported (lockstep runs the drones "
                          f"on one clock)")
    if args.ground:
        raise ConfigError(f"hiform {args.command}: --ground is not supported")
    faults, args.fault = list(args.fault), []
    for f in faults:
        parse_fly_fault(f)
    if args.rate_hz is None:
        args.rate_hz = 100.0
    net = network_kwargs(args, formation)
    return faults, net, run_setup(formation, args.controller, args.reference, args.duration, dt_s=args.dt,
                                  control_rate_hz=net["control_rate_hz"], network=net["network"], faults=faults,
                                  seed=net["seed"], discrete_design=net["discrete_design"])


def command_node(args) -> int:
    """Run ``hiform node``: one drone until its coordinator ends the run."""
    from hiform.errors import ConfigError
    from hiform.formation import load_formation, paper_formation
    from hiform.runtime.node import run_node

    formation = load_formation(args.formation) if args.formation else paper_formation()
    if args.drone not in formation.names:
        raise ConfigError(f"--drone {args.drone!r}: no drone of that name in the formation")
    _, _, setup = _setup(args, formation)
    print(f"hiform node: {args.drone} of swarm {args.swarm!r}, connecting to {args.endpoint}", file=sys.stderr)
    return run_node({"setup": setup, "drones": [args.drone], "swarm": args.swarm, "connect": args.endpoint,
                     "lease_ms": args.lease_ms, "wait_s": args.wait_s})


def command(args) -> int:
    """Run ``hiform fly``; exit status as ``hiform run``'s."""
    from hiform.formation import load_formation, paper_formation
    from hiform.metrics import level_error_stats, to_json_metrics
    from hiform.network.cli_args import network_summary_lines
    from hiform.runtime.coordinator import fly

    formation = load_formation(args.formation) if args.formation else paper_formation()
    faults, net, _ = _setup(args, formation)
    run = fly(formation, args.controller, args.reference, args.duration, mode=args.mode,
              control_rate_hz=net["control_rate_hz"], dt_s=args.dt, network=net["network"], faults=faults,
              seed=net["seed"], discrete_design=net["discrete_design"],
              drones_per_process=args.drones_per_process, swarm=args.swarm, endpoint=args.endpoint,
              listen=args.listen, lease_ms=args.lease_ms, external=args.external, record_dir=args.out,
              progress=None if args.json else (lambda m: print(f"hiform fly: {m}", file=sys.stderr)))
    result = run.result
    out = {"controller": args.controller, "reference": args.reference, "case": "nominal",
           "duration_s": result.settings["duration_s"], "formation": str(args.formation or "paper"),
           "n_drones": formation.n_drones, "names": list(result.names), "status": result.status.value,
           "message": result.message, "hiform_version": result.settings["hiform_version"],
           "record_every": 1, "record_dt_s": float(args.dt)}
    out.update(to_json_metrics(result))
    out["level_error_m"] = {str(k): v for k, v in level_error_stats(result).items()}
    out["sampled"] = {k: result.settings[k] for k in ("control_rate_hz", "plant_step_s", "network", "faults",
                                                       "seed", "discrete_design")}
    out["sampled"]["faults"] = faults
    out["network_stats"] = result.network
    out["events"] = list(result.events)
    out["drone_status"] = dict(zip(result.names, result.drone_status))
    out["runtime"] = run.runtime
    out["wall_time_s"] = run.runtime["wall_time_s"]
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        result.save(args.out / "result.npz")
        (args.out / "summary.json").write_text(json.dumps(out, indent=1) + "\n")
    if args.json:
        print(json.dumps(out))
    else:
        from hiform.cli import _summary

        rt = run.runtime
        lines = _summary(out, formation.n_drones).split("\n")
        head, tail = lines[:-1], lines[-1]
        extra = [f"  runtime: {args.mode}, {rt['processes']} processes, {rt['messages_sent']} state messages "
                 f"sent and {rt['messages_received']} received through Zenoh"
                 + (f", {rt['deadline_misses']} deadline misses" if args.mode == "realtime" else "")]
        print("\n".join([*head, *network_summary_lines(result), *extra, tail]))
    if result.status.value == "interrupted":
        print(f"hiform: {result.message}", file=sys.stderr)
        return 130
    if not result.success:
        print(f"hiform: {result.message}", file=sys.stderr)
        return 1
    return 0

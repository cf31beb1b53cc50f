"""The ``hiform`` command line.

Subcommands each call one library function:

* ``hiform run``: fly one formation with one controller and reference (:func:`hiform.simulate`);
* ``hiform reproduce``: the paper's whole study and its report (:func:`hiform.paper.reproduce`);
* ``hiform compare``: that study for any controllers, side by side (:func:`hiform.paper.compare.compare`);
* ``hiform fly``: every drone its own process over Zenoh (:func:`hiform.runtime.fly`); ``hiform node``:
  one drone on its own, for ``hiform fly --external``;
* ``hiform formation new|show``: generate or inspect formation files (:mod:`hiform.formation`);
* ``hiform examples [--copy DIR]``: list or copy the shipped examples (:mod:`hiform.examples`);
* ``hiform sweep run|show|plot|rerun|params``: studies of many runs (:mod:`hiform.studies`);
* ``hiform animate RESULT [RESULT2] --out FILE``: a movie of saved results (:mod:`hiform.report.animate`).

Bad input prints one line ``hiform: error: ...`` on stderr and exits with status 2. A run exits
with its outcome's status (:data:`hiform.result.EXIT_STATUS`: settled 0, diverged 1, unsettled 3,
crashed 4, interrupted 130) and prints the outcome's reason on stderr unless it settled.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["main", "auto_record_every", "record_doubles", "RECORD_BUDGET_BYTES"]

from hiform.errors import shown  # noqa: E402  (light: no numerical imports)

EXIT_OK, EXIT_DIVERGED, EXIT_BAD_INPUT = 0, 1, 2

RECORD_BUDGET_BYTES = 512 * 2**20
"""Largest record ``hiform run`` keeps when ``--record-every`` is not given [bytes]: above it the
output samples are decimated (:func:`auto_record_every`)."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line, as all of hiform's input errors are."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _positive_float(text: str, unit: str = "seconds") -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{shown(text)} is not a number") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number of {unit}, got {shown(text)}")
    return value


def _positive_metres(text: str) -> float:
    return _positive_float(text, "metres")


def _integer_at_least(text: str, minimum: int, show=shown) -> int:
    """``int(text)`` for an argparse ``type``, at least ``minimum``; ``show`` echoes ``text`` in the
    message (:func:`~hiform.errors.shown`; ``hiform sweep`` gives ``repr``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{show(text)} is not an integer") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {show(text)}")
    return value


def _positive_int(text: str) -> int:
    return _integer_at_least(text, 1)


def _build_parser() -> argparse.ArgumentParser:
    from hiform.cases import CASES
    from hiform.references import REFERENCES
    from hiform.simulation import CONTROLLERS, METHODS

    parser = _Parser(prog="hiform", description="Distributed control of hierarchical formations "
                     "of quadcopters: fly them, reproduce the paper, make formation files.")
    from hiform import __version__

    parser.add_argument("--version", action="version", version=f"hiform {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="fly one formation with one controller and reference")
    run.add_argument("--controller", default="lqr-i", metavar="CONTROLLER",
                     help=f"{', '.join(CONTROLLERS)}, or a factory of your own: MODULE:FACTORY or "
                     f"path/to/file.py:FACTORY (default: lqr-i)")
    run.add_argument("--gains", type=Path, default=None, metavar="FILE",
                     help="controller settings from a TOML file: [lqr-i] q_diag, r_diag, ...; "
                     "[smc-pd] c, beta, k_factors, [smc-pd.levels.N] gains (hiform.control.settings)")
    run.add_argument("--reference", choices=list(REFERENCES), default="step")
    run.add_argument("--case", choices=list(CASES), default="nominal",
                     help="plant case of Sec. VI (default: nominal)")
    run.add_argument("--formation", type=Path, default=None,
                     help="formation TOML file (default: the paper's 10 drones)")
    run.add_argument("--duration", type=_positive_float, default=None,
                     help="run length [s] (default: the paper's, 25, 150, 250 s, 40 s for "
                     "disturbance, plus 5 s per level beyond four)")
    run.add_argument("--dt", type=_positive_float, default=0.01, help="output step [s] (default 0.01)")
    run.add_argument("--substeps", type=_positive_int, default=None,
                     help="integration steps per output step (default per controller)")
    run.add_argument("--method", choices=list(METHODS), default=None,
                     help="integrator (default per controller)")
    run.add_argument("--record-every", type=_positive_int, default=None,
                     help="keep every k-th output sample (default: 1, or the smallest k that keeps "
                          "the record under 512 MiB for large formations and long runs)")
    run.add_argument("--threads", type=_positive_int, default=None,
                     help="threads to split the drones over (default 1: threads meet at barriers every "
                          "step, which pays only on an idle machine)")
    run.add_argument("--out", type=Path, default=None,
                     help="directory for the result file (result.npz), summary.json and a 3-D figure")
    run.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    run.add_argument("--animate", type=Path, default=None, metavar="FILE",
                     help="also write a movie of the run, FILE.mp4 or FILE.gif (options: hiform animate)")
    from hiform.network.cli_args import add_condition_arguments, add_log_arguments, add_network_arguments

    add_log_arguments(run)

    add_network_arguments(run)
    add_condition_arguments(run)

    rep = sub.add_parser("reproduce", help="run the paper's whole study and write the report")
    rep.add_argument("--out", type=Path, default=Path("hiform-report"),
                     help="report directory (default hiform-report)")
    rep.add_argument("--no-animation", action="store_true",
                     help="leave out the step run's GIF (figures/step.gif, about half a minute)")
    rep.add_argument("--only", default=None,
                     help="comma-separated run names to do (see the report's list), default all")

    from hiform.paper import compare_cli

    compare_cli.add_parser(sub, _positive_int)
    from hiform.runtime import cli as fly_cli

    fly_cli.add_parser(sub, _positive_float, _positive_int)

    form = sub.add_parser("formation", help="generate or inspect formation files")
    fsub = form.add_subparsers(dest="formation_command", required=True, parser_class=_Parser)
    new = fsub.add_parser("new", help="write a generated formation file")
    from hiform.formation import FORMATION_SHAPES

    new.add_argument("--shape", required=True, choices=list(FORMATION_SHAPES))
    new.add_argument("--drones", type=_positive_int, required=True)
    new.add_argument("--branching", type=_positive_int, default=3)
    new.add_argument("--spacing", type=_positive_metres, default=1.0, help="spacing [m]")
    new.add_argument("-o", "--output", type=Path, default=None, help="file (default: stdout)")
    show = fsub.add_parser("show", help="print a formation's tree (and draw its top view)")
    show.add_argument("file", type=Path)
    show.add_argument("--plot", type=Path, default=None, help="write the top view to this PNG")
    ex = sub.add_parser("examples", help="list the example files shipped with hiform, or copy them")
    ex.add_argument("--copy", type=Path, metavar="DIR", default=None,
                    help="copy every example into DIR (files already there are kept)")
    from hiform.studies.cli import add_parser as add_sweep_parser

    add_sweep_parser(sub, _Parser)
    from hiform.studies.tune_cli import add_parser as add_tune_parser

    add_tune_parser(sub)

    from hiform.report.animate import add_animate_parser

    add_animate_parser(sub)
    return parser


def record_doubles(controller) -> int:
    """Doubles the simulator records per drone and output sample for ``controller``.

    The state and controller memory (12 + ``n_ctrl_states``), the input (4), the setpoint (3) and
    the diagnostics (``aux_names``): 24 for LQR-I, 25 for SMC-PD.
    """
    return 12 + int(controller.n_ctrl_states) + 4 + 3 + len(controller.aux_names)


def auto_record_every(n_drones: int, n_out: int, doubles: int, budget_bytes: int | None = None) -> int:
    """Smallest ``record_every`` k whose record, ``(n_out // k + 1) * n_drones * doubles * 8`` bytes,
    fits in ``budget_bytes`` (default :data:`RECORD_BUDGET_BYTES`); at most ``n_out``, so that at
    least the first and the last samples are kept.

    Examples
    --------
    >>> auto_record_every(10, 2500, 24)                  # the paper's formation: everything
    1
    >>> auto_record_every(10_000, 2500, 24)              # 10 000 drones, 25 s: 278 samples, 509 MiB
    9
    """
    budget = RECORD_BUDGET_BYTES if budget_bytes is None else budget_bytes

    def size(k: int) -> int:
        return (n_out // k + 1) * n_drones * doubles * 8

    whole = budget // max(n_drones * doubles * 8, 1)  # samples that fit: start just below the answer
    k = max(1, min(n_out, n_out // whole)) if whole else n_out
    while k < n_out and size(k) > budget:
        k += 1
    return k


def _ordinal(k: int) -> str:
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


def _cmd_run(args) -> int:
    from hiform.formation import paper_formation
    from hiform.metrics import level_error_stats, to_json_metrics
    from hiform.outcome import outcome_json
    from hiform.result import Outcome
    from hiform.runspec import RunSpec, run

    if args.animate is not None:
        from hiform.report.animate import check_out_path

        check_out_path(args.animate)  # before the run: a bad name is a one-line error at once
    if args.log is not None:
        from hiform.report.mcap_log import check_log_path

        check_log_path(args.log)
    if args.view or args.view_save is not None:
        from hiform.report.rerun_view import check_view

        check_view(args.view_save)
    spec = RunSpec.from_cli(args)
    formation = spec.formation if spec.formation is not None else paper_formation()
    overridden = sum(1 for g in formation.gains if g)
    if overridden and args.controller != "smc-pd":
        print(f"hiform: warning: {args.formation}: the gain overrides of {overridden} drone"
              f"{'s' if overridden != 1 else ''} apply to smc-pd only; {args.controller} flies "
              f"with its gains shared by all drones", file=sys.stderr)
    record_every = spec.record_every
    doubles = record_doubles(spec.controller_object())
    from hiform.network.cli_args import network_summary_lines

    net = spec.sampled
    result = run(spec, threads=args.threads)
    n_out = int(round(result.settings["duration_s"] / spec.dt_s))
    out = {
        "controller": result.settings["controller"], "gains_file": spec.gains_file,
        "reference": args.reference, "case": args.case,
        "duration_s": result.settings["duration_s"], "formation": str(args.formation or "paper"),
        "n_drones": formation.n_drones, "names": list(result.names),
        "status": result.status.value, "message": result.message,
        "hiform_version": result.settings["hiform_version"],
        "record_every": int(record_every), "record_dt_s": float(args.dt * record_every),
        "record_mib": (n_out // record_every + 1) * formation.n_drones * doubles * 8 / 2**20,
    }
    out.update(to_json_metrics(result))
    out.update(outcome_json(result))
    out["level_error_m"] = {str(k): v for k, v in level_error_stats(result).items()}
    if net:
        out["sampled"] = {k: result.settings[k] for k in ("control_rate_hz", "plant_step_s", "network",
                                                           "faults", "ground", "seed", "clock_phase",
                                                           "discrete_design", "conditions")}
        out["network_stats"] = result.network
        out["events"] = list(result.events)
        out["drone_status"] = dict(zip(result.names, result.drone_status))
    out["spec"] = spec.to_dict()
    out["spec_digest"] = result.settings["spec_digest"]
    out["wall_time_s"] = result.settings["wall_time_s"]
    if args.out is not None:
        from hiform.files import write_text_atomic
        from hiform.report.figures import plot_trajectories_3d, save, use_agg

        args.out.mkdir(parents=True, exist_ok=True)
        result.save(args.out / "result.npz")
        write_text_atomic(args.out / "summary.json", json.dumps(out, indent=1) + "\n")
        write_text_atomic(args.out / "spec.toml", spec.to_toml())
        use_agg()
        ax = plot_trajectories_3d(result)
        save(ax.figure, args.out / "trajectory_3d.png")
    if args.log is not None:
        from hiform.report.mcap_log import write_mcap

        write_mcap(result, args.log)
    if args.view or args.view_save is not None:
        from hiform.report.rerun_view import view_flight

        view_flight(result, save=args.view_save, spawn=args.view_save is None)
    if args.json:
        print(json.dumps(out))
    else:
        text = _summary(out, formation.n_drones, automatic=args.record_every is None)
        if net:
            head, _, tail = text.rpartition("\n")
            text = "\n".join([head, *network_summary_lines(result), tail])
        print(text)
    if args.animate is not None:
        from hiform.report.animate import animate, describe

        print(describe(animate(result, args.animate, progress=True)),
              file=sys.stderr if args.json else sys.stdout)
    if result.outcome is not Outcome.SETTLED:
        print(f"hiform: {result.outcome.value}: {result.outcome_reason}", file=sys.stderr)
    elif result.converged is False:
        print(f"hiform: warning: settled, but not converged: {out['converged_reason']}", file=sys.stderr)
    return result.exit_status


def _fmt(v, spec=".4f"):
    return "n/a" if v is None else format(v, spec)


def _level_line(levels: dict) -> str:
    """One line of the mean tracking error per level, and how it changes from level 1 to the deepest."""
    keys = sorted(levels, key=int)
    keys_shown = keys if len(keys) <= 8 else keys[:5] + ["..."] + keys[-2:]
    parts = ["..." if k == "..." else f"{k}: {_fmt(levels[k]['mean_m'], '.3g')}" for k in keys_shown]
    line = "  mean error by level [m]: " + ", ".join(parts)
    first, last = levels[keys[0]]["mean_m"], levels[keys[-1]]["mean_m"]
    if len(keys) > 1 and first > 0:
        ratio = last / first
        trend = "grows" if ratio > 1.05 else "shrinks" if ratio < 1 / 1.05 else "stays level"
        line += f" (level {keys[-1]} / level 1 = {ratio:.2f}: {trend} down the hierarchy)"
    return line


def _summary(out: dict, n: int, *, automatic: bool = True) -> str:
    from hiform.metrics.distances import SAFETY_DISTANCE_M

    lines = [
        f"hiform {out['hiform_version']}: {out['controller']}"
        + (f" (gains {out['gains_file']})" if out.get("gains_file") else "") + f" on {out['reference']} "
        f"({out['case']}), {n} drones, {out['duration_s']:g} s: {out['outcome'].upper()} "
        f"({out['outcome_reason']})",
        f"  peak kinetic energy KE_max = {_fmt(out.get('KE_max_J'))} J",
        "  potential-energy settling time t_PE = "
        + (f"{_fmt(out['t_PE_s'])} s" + ("" if out.get("t_PE_from", "start") == "start" else
                                           f" ({_fmt(out['t_PE_after_event_s'], '.3f')} s after "
                                           f"{out['t_PE_from']})")
           if out.get("t_PE_s") is not None
           else f"n/a ({out.get('t_PE_reason') or 'the potential energy had not settled'})")
        + (" (the energy settled; the run did not, see below)"
           if out.get("t_PE_s") is not None and out.get("settled") is False else ""),
    ]
    if out.get("settled") is False and out.get("outcome") == "unsettled":
        lines.append(f"  ENDED UNSETTLED: {out['unsettled_reason']}; "
                     f"fly longer (--duration) before reading its figures")
    if out.get("converged") is False:
        lines.append(f"  NOT CONVERGED: {out['converged_reason']}")
    ms = out.get("min_separation_m") or {}
    if ms:
        d = ms.get("distance_m")
        below = d is not None and d < SAFETY_DISTANCE_M
        lines.append(f"  minimum separation {_fmt(d)} m ({ms.get('pair')}, t = "
                     f"{_fmt(ms.get('time_s'), '.2f')} s)"
                     + (f": BELOW the paper's {SAFETY_DISTANCE_M:g} m safety distance" if below else ""))
    errs = out.get("mean_error_m") or {}
    if errs:
        worst = max(errs, key=lambda k: errs[k] if errs[k] is not None else -1)
        lines.append(f"  mean distance from setpoint: worst {worst} {_fmt(errs[worst])} m")
    if out.get("level_error_m"):
        lines.append(_level_line(out["level_error_m"]))
    k = out.get("record_every", 1)
    if k > 1:
        why = (f"to keep the record under {RECORD_BUDGET_BYTES // 2**20} MiB" if automatic
               else "as asked")
        lines.append(f"  recorded every {_ordinal(k)} output sample ({out['record_dt_s']:g} s, "
                     f"{out['record_mib']:.0f} MiB) {why}; the metrics use the recorded samples")
    digest = f", spec {out['spec_digest'][:12]}" if out.get("spec_digest") else ""
    lines.append(f"  wall time {out['wall_time_s']:.2f} s{digest}  (--json for every figure)")
    return "\n".join(lines)


def _cmd_reproduce(args) -> int:
    from hiform.paper.reproduce import reproduce

    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    report = reproduce(args.out, only=only, progress=True, animation=not args.no_animation)
    print(f"report written to {report}")
    return EXIT_OK


def _cmd_formation(args) -> int:
    from hiform import formation as fm

    if args.formation_command == "new":
        f = fm.generate_formation(args.shape, args.drones, branching=args.branching,
                                  spacing_m=args.spacing)
        if args.output is None:
            sys.stdout.write(fm.formation_toml(f))
        else:
            fm.save_formation(f, args.output)
            print(f"wrote {args.output} ({f.n_drones} drones, {f.depth} levels)")
        return EXIT_OK
    f = fm.load_formation(args.file)
    print(fm.format_formation(f))
    if args.plot is not None:
        from hiform.report.figures import save, use_agg

        use_agg()
        ax = fm.plot_formation(f)
        save(ax.figure, args.plot)
        print(f"top view written to {args.plot}")
    return EXIT_OK


def _cmd_examples(args) -> int:
    from hiform.examples import copy_examples, example_files, example_summary

    if args.copy is None:
        files = example_files()
        names = [p.relative_to(files[0].parent).as_posix() for p in files]  # studies/... too
        width = max(len(n) for n in names)
        for p, name in zip(files, names):
            print(f"{name:<{width}}  {example_summary(p)}")
        print(f"(in {files[0].parent}; hiform examples --copy DIR copies them)")
        return EXIT_OK
    written = copy_examples(args.copy)
    kept = len(example_files()) - len(written)
    print(f"copied {len(written)} example file{'s' if len(written) != 1 else ''} to {args.copy}"
          + (f" ({kept} already there, kept)" if kept else ""))
    return EXIT_OK


_OTHER_COMMANDS = {
    "compare": ("hiform.paper.compare_cli", "command"),
    "sweep": ("hiform.studies.cli", "command"),
    "tune": ("hiform.studies.tune_cli", "command"),
    "animate": ("hiform.report.animate", "cmd_animate"),
    "fly": ("hiform.runtime.cli", "command"),
    "node": ("hiform.runtime.cli", "command_node"),
}
"""The subcommands another module runs: ``(module, function)``, the module imported only when its
subcommand runs."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hiform`` command; returns the exit status."""
    from hiform.errors import HiformError

    parser = _build_parser()
    args = parser.parse_args(argv)
    import warnings

    def one_line(message, category, filename, lineno, file=None, line=None):
        print(f"hiform: warning: {message}", file=sys.stderr)

    previous, warnings.showwarning = warnings.showwarning, one_line
    try:
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "reproduce":
            return _cmd_reproduce(args)
        if args.command == "examples":
            return _cmd_examples(args)
        if args.command in _OTHER_COMMANDS:
            import importlib

            module, function = _OTHER_COMMANDS[args.command]
            return getattr(importlib.import_module(module), function)(args)
        return _cmd_formation(args)
    except HiformError as exc:
        print(f"hiform: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # the reader went away (hiform ... | head): nothing left to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as exc:
        print(f"hiform: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

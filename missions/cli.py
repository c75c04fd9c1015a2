"""The ``dscquad`` command line: run, sitl, autopilot, replay, fly, sweep, compare, margins, tune, view."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from dscquad import cliargs
from dscquad.types import RunOutcome
from missions.options import add_controller_option, add_sensors_option


def _cmd_run(args: argparse.Namespace) -> int:
    from dscquad.log_schema import table_columns
    from missions.runner import CsvStream, run_in_process, write_outputs
    from missions.scenario import load_scenario, with_controller

    scenario = with_controller(load_scenario(args.scenario), args.controller).with_level(args.sensors)
    for note in scenario.ignored():
        print(f"dscquad run: note: {scenario.name} at --sensors {scenario.level}: not applied: {note}", file=sys.stderr)
    if args.in_process:
        columns = table_columns(scenario.sensors.hil, scenario.battery.enabled)
        with CsvStream(f"{args.out}/timeseries.csv", columns) as csv:  # written as the run goes; removed if cut
            record = run_in_process(scenario, step_budget_s=args.step_budget, on_block=csv.write)
            metrics = write_outputs(record, args.out, csv=csv)
    else:
        from mavlink_bridge.link import SIM_PORT
        from missions.two_process import run_two_process

        port = SIM_PORT + args.instance if args.instance else None  # default: any free loopback port
        extra = ["--step-budget", repr(args.step_budget)] if args.step_budget else None
        record = run_two_process(
            scenario, instance=args.instance, port=port, timeout_s=args.timeout, extra_autopilot_args=extra
        )
        metrics = write_outputs(record, args.out)
    from missions.ulog.run_log import ULOG_NAME, write_run_ulog

    write_run_ulog(record, f"{args.out}/{ULOG_NAME}")
    from missions.view.cli import FlightViewer, view_record, wants_view

    if wants_view(args):
        viewer = FlightViewer(scenario.name, args.rrd, estimate=scenario.sensors.hil)
        view_record(viewer, record)
        viewer.close()
    print(f"{scenario.name}: {record.outcome.value} -> {args.out}/timeseries.csv, {args.out}/metrics.json, "
          f"{args.out}/{ULOG_NAME}")  # fmt: skip
    if "max_error_m" in metrics:
        e = metrics["max_error_m"]
        x, y, z = (f"{e[k]:.4g}" if e[k] is not None else "n/a" for k in "xyz")  # None: no finite error
        print(f"  max |e| over [3 s, end]: x {x} m, y {y} m, z {z} m")
    est = metrics.get("estimation_error") or {}
    if "position_m" in est:
        p, a = est["position_m"], est["attitude_deg"]
        print(f"  estimation error over [3 s, end]: position RMS {p['rms']:.3g} m (max {p['max']:.3g}), "
              f"attitude RMS {a['rms']:.3g} deg (max {a['max']:.3g})")  # fmt: skip
    if record.outcome is not RunOutcome.COMPLETED:
        print(f"  {record.detail}", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="dscquad", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario and write timeseries.csv + metrics.json")
    run.add_argument("scenario", help="a built-in scenario name or a path to a .toml file")
    run.add_argument("--out", required=True, type=cliargs.nonempty, help="output folder")
    run.add_argument("--in-process", action="store_true", help="simulator and autopilot in this process")
    run.add_argument("--instance", type=cliargs.instance, default=0, help="port offset for the two processes")
    run.add_argument("--timeout", type=cliargs.positive_seconds, default=10.0, help="seconds to wait for a silent peer")
    add_sensors_option(run)
    add_controller_option(run)
    from missions.view.cli import add_view_options

    add_view_options(run)
    run.add_argument(
        "--step-budget",
        type=cliargs.positive_seconds,
        default=None,
        metavar="S",
        help="fail the run when control steps take longer than S wall seconds (real time; default: no budget)",
    )
    run.set_defaults(func=_cmd_run)
    for name, (_, text) in PROGRAMS.items():
        sub.add_parser(name, help=text, add_help=False)
    return ap


def _sitl(argv: list[str]) -> int:
    from missions.processes.sitl_main import main

    return main(argv)


def _autopilot(argv: list[str]) -> int:
    from missions.processes.autopilot_main import main

    return main(argv)


def _replay(argv: list[str]) -> int:
    from missions.replay.cli import main

    return main(argv)


def _fly(argv: list[str]) -> int:
    from missions.fly import main

    return main(argv)


def _sweep(argv: list[str]) -> int:
    from missions.sweep.cli import main

    return main(argv)


def _compare(argv: list[str]) -> int:
    from missions.compare.cli import main

    return main(argv)


def _margins(argv: list[str]) -> int:
    from missions.margins.cli import main

    return main(argv)


def _tune(argv: list[str]) -> int:
    from missions.tune.cli import main

    return main(argv)


def _view(argv: list[str]) -> int:
    from missions.view.cli import main

    return main(argv)


#: Sub-commands that are whole programs of their own: ``dscquad NAME ARGS`` is ``NAME``'s ``main(ARGS)``,
#: imported when it is asked for (plain imports: a program's heavy dependencies load only for it).
PROGRAMS: dict[str, tuple[Callable[[list[str]], int], str]] = {
    "sitl": (_sitl, "the simulator process (see dscquad sitl --help)"),
    "autopilot": (_autopilot, "the flight-controller process (see dscquad autopilot --help)"),
    "replay": (_replay, "replay the paper's Section V through both processes and write the report"),
    "fly": (_fly, "a vehicle for QGroundControl, MAVProxy and MAVSDK (see docs/vehicle.md)"),
    "sweep": (_sweep, "a robustness campaign: grid or Monte Carlo over a scenario (see docs/sweeps.md)"),
    "compare": (_compare, "fly the Section V scenarios with each controller and write a comparison"),
    "margins": (_margins, "every loop's stability margins at the control rate (see docs/margins.md)"),
    "tune": (_tune, "search a controller's gains over scenarios for one objective (docs/tuning.md)"),
    "view": (_view, "a finished run (or a replay's runs) in Rerun (see docs/logs.md)"),
}


def main(argv: Sequence[str] | None = None) -> int:
    from autopilot.control.registry import ControllerError
    from dscquad.parameters import ParamError
    from dscquad.runtime import Interrupted, interrupt_on_signals

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PROGRAMS:
        return int(PROGRAMS[argv[0]][0](argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    try:
        with interrupt_on_signals():  # SIGTERM/SIGINT unwind: children stopped, temporary files removed
            return int(args.func(args))
    except Interrupted as exc:
        print(f"dscquad {args.command}: interrupted by {exc.name}; nothing written", file=sys.stderr)
        return RunOutcome.INTERRUPTED.exit_code
    except (ParamError, ControllerError, RuntimeError, OSError) as exc:  # ScenarioError, a port in use, ViewError...
        print(f"dscquad: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

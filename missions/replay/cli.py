"""``dscquad replay [NAMES...] [--out runs]``: every Section V scenario, then the report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dscquad import cliargs
from dscquad.parameters import ParamError
from dscquad.runtime import Interrupted, interrupt_on_signals
from dscquad.types import RunOutcome
from missions.controller_choice import check_kind
from missions.options import add_controller_option, add_sensors_option
from missions.replay.flights import (
    ReplayError,
    Transport,
    default_names,
    in_process_transport,
    replay,
    two_process_transport,
)
from missions.view.cli import add_view_options, replay_viewer
from missions.view.recording import ViewError


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="dscquad replay",
        description="Replay the paper's Section V scenarios and write a report (report.md, report.html).",
    )
    ap.add_argument("names", nargs="*", help=f"scenarios to run (default: all of {', '.join(default_names())})")
    ap.add_argument("--out", default="runs", type=cliargs.nonempty, help="output folder (default: runs)")
    ap.add_argument("--in-process", action="store_true", help="fly in this process instead of over MAVLink")
    ap.add_argument("--instance", type=cliargs.instance, default=0, help="port offset for the two processes")
    ap.add_argument("--timeout", type=cliargs.positive_seconds, default=10.0, help="seconds to wait for a silent peer")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    add_controller_option(ap)
    add_sensors_option(ap)
    add_view_options(ap)
    ap.add_argument(
        "--realism",
        action="store_true",
        help="run the realism ladder instead (nominal and noise through ideal state, motor lag, IMU + estimator + "
        "motion capture, RTK/GPS, link delay; with a tau sweep per rung) into OUT/realism/ (docs/sensor_level.md)",
    )
    ap.add_argument(
        "--realism-taus",
        type=int,
        default=13,
        metavar="N",
        help="with --realism: tau values of each rung's sweep (log-spaced 1 ms to 1 s; 0: no sweep; default 13)",
    )
    return ap


def main(argv: list[str], *, transport: Transport | None = None) -> int:
    """0: every scenario completed and the report is whole; 1: something failed (see the report); 2: usage."""
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"dscquad replay: error: --out {out}: exists and is not a folder", file=sys.stderr)
        return 2
    try:
        with interrupt_on_signals():  # SIGTERM/SIGINT unwind: children stopped, the staging folder removed
            check_kind(args.controller, "--controller")
            if transport is None:
                transport = (
                    in_process_transport() if args.in_process else two_process_transport(args.instance, args.timeout)
                )
            if args.realism:
                from missions.replay.realism import run_ladder

                if args.names or args.sensors is not None:
                    raise ReplayError(
                        "--realism runs its own scenarios at their own levels: give no NAMES nor --sensors"
                    )
                ladder = run_ladder(
                    args.out,
                    transport,
                    taus=args.realism_taus,
                    progress=not args.quiet,
                    command="dscquad replay " + " ".join(argv),
                )
                print(f"realism ladder: {ladder.md_path} and {ladder.html_path}")
                for line in ladder.summary():
                    print(f"  {line}")
                return 0 if ladder.complete else 1
            names = args.names or default_names()
            on_run = replay_viewer(args, names)
            report = replay(
                names,
                args.out,
                transport,
                progress=not args.quiet,
                command="dscquad replay " + " ".join(argv),
                level=args.sensors,
                controller=args.controller,
                on_run=on_run,
            )
    except Interrupted as exc:
        print(f"dscquad replay: interrupted by {exc.name}; {out} left as it was", file=sys.stderr)
        return RunOutcome.INTERRUPTED.exit_code
    except (ReplayError, ParamError, ViewError, OSError) as exc:  # OSError: the output folder cannot be made
        print(f"dscquad replay: error: {exc}", file=sys.stderr)
        return 2
    held = sum(c.holds is True for c in report.claims)
    print(f"report: {report.md_path} and {report.html_path}")
    print(f"claims: {held} of {len(report.claims)} hold ({sum(c.holds is None for c in report.claims)} not measured)")
    failed = [r for r in report.runs if not r.ok]
    for r in failed:
        print(f"FAILED {r.key}: {r.why()}", file=sys.stderr)
    for f in report.figures:
        if f.failed:
            print(f"FAILED {f.title}: {f.error}", file=sys.stderr)
    return 0 if report.complete else 1

"""``dscquad compare [NAMES|FILES...] [--controller KIND ...] [--sensors LEVEL] [--seeds N] [--realistic
[--tuned [DIR]]] [--disturbances]``.

Fly, sweep, judge, report.  NAMES are built-in scenarios or scenario files (a
realism-ladder rung's TOML, with its ``[sensors]`` and ``[actuators]``);
``--realistic`` flies the ladder's hardware rungs (missions.compare.realistic) over
10 seeds by default, in process, on ``--workers`` processes (default 2), without
the robustness sweeps (they are the ideal plant's).  ``--disturbances`` adds the four
disturbance scenarios (missions.compare.disturbance_table) and their table; ``--tuned``
flies every realistic rung with each controller's tuned gains too (missions.compare.tuned).

Exit status: 0 every flight and sweep completed and the report is whole; 1
something failed (the report says what); 2 usage (an unknown scenario, a
controller that does not fit the interface).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from autopilot.control.registry import KINDS, label
from dscquad.parameters import ParamError
from missions.compare.disturbance_table import disturbance_blocks, disturbance_json, disturbance_paths
from missions.compare.figures import draw
from missions.compare.flights import fly_all, in_process_timed_transport, two_process_timed_transport
from missions.compare.measures import Measures
from missions.compare.realistic import DEFAULT_SEEDS, write_realistic
from missions.compare.report import CompareSettings, holds_rows, seeds_rows, write_report
from missions.compare.robustness import run_robustness
from missions.compare.tuned import REPO_TUNED_DIR, TunedCase, tuned_blocks, tuned_json, write_tuned
from missions.compare.verdicts import Verdict, all_verdicts
from missions.controller_choice import check_kind
from missions.options import add_sensors_option
from missions.replay.flights import ReplayError, Transport, default_names
from missions.scenario import load_scenario, resolve

#: The most seeds a comparison flies (each one is every scenario times every controller).
MAX_SEEDS = 1000


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="dscquad compare",
        description="Fly the Section V scenarios with each controller through the two processes, sweep mass and "
        "noise, and write a comparison report (report.md, report.html, comparison.json).",
    )
    ap.add_argument(
        "names", nargs="*", help=f"scenarios or scenario files (default: all of {', '.join(default_names())})"
    )
    ap.add_argument(
        "--controller",
        action="append",
        metavar="KIND",
        help=f"a controller to compare (repeat it; default: {', '.join(KINDS)}); dsc is the one the claims are about",
    )
    ap.add_argument("--out", default="runs/compare", help="output folder (default: runs/compare)")
    ap.add_argument("--in-process", action="store_true", help="fly in this process instead of over MAVLink")
    ap.add_argument("--instance", type=int, default=0, help="port offset for the two processes")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for a silent peer")
    ap.add_argument("--no-sweeps", action="store_true", help="skip the robustness sweeps (no margins)")
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes of the sweeps, and of the flights when they fly in process (default 1; --realistic: 2)",
    )
    ap.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="fly every scenario at seeds 0..N-1 (its noise and sensor streams; figures are means with a 95 %% "
        f"interval; default 1, --realistic: {DEFAULT_SEEDS})",
    )
    ap.add_argument(
        "--realistic",
        action="store_true",
        help="the realism ladder's plants instead of the paper's scenarios: motor lag, IMU + estimator + mocap, "
        "RTK, GPS, link delay (in process, no sweeps)",
    )
    ap.add_argument(
        "--disturbances",
        action="store_true",
        help="also fly the disturbance scenarios (gust, turbulence, payload-step, motor-weak; "
        "missions/scenarios/disturbances/) and report each controller's peak deviation, recovery and residual",
    )
    ap.add_argument(
        "--tuned",
        nargs="?",
        type=Path,
        const=REPO_TUNED_DIR,
        default=None,
        metavar="DIR",
        help="with --realistic: also fly each controller with the gains `dscquad tune` wrote under DIR "
        "(DIR/<rung>-<controller>/gains.toml; default docs/tuned/) and report them beside the presets",
    )
    add_sensors_option(ap)
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument(
        "--simulator",
        choices=("dscquad", "px4"),
        default="dscquad",
        help="px4: fly each controller on a foreign simulator of PX4's protocol (--connect; no sweeps: they "
        "fly dscquad's plant); docs/interop.md",
    )
    ap.add_argument("--connect", default=None, help="with --simulator px4: tcp:HOST:PORT of the simulator")
    return ap


@dataclass(frozen=True)
class _Plan:
    """What the command line asks for, checked: the controllers, scenarios, seeds, workers and transport."""

    controllers: list[str]
    names: list[str]
    seeds: int
    workers: int
    out: Path
    tuned_cases: list[TunedCase]
    in_process: bool
    transport: Transport
    no_sweeps: bool


def _check_options(args: argparse.Namespace, seeds: int, workers: int) -> None:
    if not 1 <= seeds <= MAX_SEEDS:
        raise ParamError(f"--seeds {seeds}: expected an integer in [1, {MAX_SEEDS}]")
    if workers < 1:
        raise ParamError(f"--workers {workers}: expected at least 1")
    if args.realistic and (args.names or args.sensors is not None):
        raise ParamError("--realistic flies its own scenarios at their own levels: give no NAMES nor --sensors")
    if args.tuned is not None and not args.realistic:
        raise ParamError("--tuned compares gains on the realistic rungs: give --realistic too")
    if args.disturbances and args.realistic:
        raise ParamError("--disturbances flies the ideal plant's disturbance scenarios: not with --realistic")
    if args.simulator == "px4" and not args.connect:
        raise ParamError("--simulator px4 needs --connect tcp:HOST:PORT")


def _plan(args: argparse.Namespace) -> _Plan:
    """The checked plan; ParamError / ReplayError naming the option or scenario that is wrong."""
    controllers = [k for k in (check_kind(c) for c in (args.controller or list(KINDS))) if k is not None]
    controllers = list(dict.fromkeys(controllers))
    seeds = args.seeds if args.seeds is not None else (DEFAULT_SEEDS if args.realistic else 1)
    workers = args.workers if args.workers is not None else (2 if args.realistic else 1)
    _check_options(args, seeds, workers)
    out = Path(args.out)
    names = write_realistic(out) if args.realistic else (args.names or default_names())
    if args.disturbances:
        names = [*names, *disturbance_paths()]
    tuned_cases = write_tuned(out, args.tuned, names, controllers) if args.tuned is not None else []
    for n in names:
        load_scenario(n)
    in_process = args.in_process or args.realistic
    transport = in_process_timed_transport() if in_process else two_process_timed_transport(args.instance, args.timeout)
    no_sweeps = args.no_sweeps
    if args.simulator == "px4":
        from missions.foreign import px4_simulator_transport

        transport, no_sweeps = px4_simulator_transport(args.connect, args.timeout), True
    return _Plan(controllers, list(names), seeds, workers, out, tuned_cases, in_process, transport, no_sweeps)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    try:
        plan = _plan(args)
    except (ParamError, ReplayError) as exc:
        print(f"dscquad compare: error: {exc}", file=sys.stderr)
        return 2
    controllers, names, seeds, out, transport = plan.controllers, plan.names, plan.seeds, plan.out, plan.transport
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    workers = plan.workers if plan.in_process else 1
    if progress:
        print(f"dscquad compare: {len(names)} scenarios x {len(controllers)} controllers x {seeds} seeds -> {out}",
              file=sys.stderr)  # fmt: skip
    flights = fly_all(
        names, controllers, out, transport, progress=progress, seeds=seeds, level=args.sensors, workers=workers
    )
    tuned_flights = []
    for kind in controllers:
        files = [str(c.scenario) for c in plan.tuned_cases if c.controller == kind and c.scenario is not None]
        if files:
            tuned_flights += fly_all(files, [kind], out, transport, progress=progress, seeds=seeds,
                                     level=args.sensors, workers=workers)  # fmt: skip
    sweeps = (
        [] if plan.no_sweeps or args.realistic else run_robustness(controllers, out / "sweeps", workers=plan.workers)
    )
    if progress:
        for s in sweeps:
            print(f"  sweep {s.spec} {label(s.controller)}: {s.margin_text()}", file=sys.stderr)
    measures = [f.measures for f in flights]
    verdicts = all_verdicts([m for m in measures if m.seed == 0], sweeps, controllers)
    by_seed = [all_verdicts([m for m in measures if m.seed == k], sweeps, controllers) for k in range(seeds)]
    figures = draw([f for f in flights if f.seed == 0], sweeps, out)
    settings = CompareSettings(
        transport=transport.name,
        command="dscquad compare " + " ".join(argv),
        started_utc=started.strftime("%Y-%m-%d %H:%M:%S"),
        wall_s=time.perf_counter() - t0,
        controllers=controllers,
        scenarios=[resolve(n).stem for n in dict.fromkeys(names)],
        seeds=seeds,
        realistic=args.realistic,
        sweeps_skipped="--realistic (the sweeps are the ideal plant's)" if args.realistic else (
            "--no-sweeps" if plan.no_sweeps else ""),
    )  # fmt: skip
    all_measures = measures + [f.measures for f in tuned_flights]
    tuned_cases = plan.tuned_cases
    extra = disturbance_blocks(flights) + tuned_blocks(tuned_cases, all_measures, args.tuned or REPO_TUNED_DIR)
    extra_json: dict[str, object] = {}
    if any(f.disturbance is not None for f in flights):
        extra_json["disturbances"] = disturbance_json(flights)
    if tuned_cases:
        extra_json["tuned"] = tuned_json(tuned_cases, all_measures, args.tuned)
    md, html, complete = write_report(
        flights, sweeps, verdicts, figures, settings, out, by_seed, extra, extra_json, tuned_flights
    )
    print(f"report: {md} and {html}")
    _print_summary(measures, controllers, settings.scenarios, verdicts, by_seed, seeds)
    return 0 if complete else 1


def _print_summary(
    measures: list[Measures],
    controllers: list[str],
    scenarios: list[str],
    verdicts: list[Verdict],
    by_seed: list[list[Verdict]],
    seeds: int,
) -> None:
    for headers, rows in (holds_rows(measures, controllers, scenarios), seeds_rows(measures, controllers, scenarios)):
        print(" | ".join(headers))
        for r in rows:
            print(" | ".join(r))
    for v in verdicts:
        held = sum(any(w.claim == v.claim and w.baseline == v.baseline and w.holds is True for w in s) for s in by_seed)
        print(f"claim {v.claim} against {label(v.baseline)}: {v.word} (held on {held} of {seeds} seeds)")

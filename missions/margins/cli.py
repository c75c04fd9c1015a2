"""``dscquad margins SCENARIO [--controller KIND] --out DIR``: every loop's stability margins, figures, a report.

Writes DIR/margins.json, DIR/margins.md, DIR/figures/bode.png and
DIR/figures/nyquist.png; with ``--crosscheck`` also the predicted against the
simulated limit cycles (DIR/crosscheck.json, DIR/figures/crosscheck.png).
See docs/margins.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dscquad import cliargs
from dscquad.runtime import atomic_write_text


def build_parser() -> argparse.ArgumentParser:
    from missions.options import add_controller_option

    ap = argparse.ArgumentParser(prog="dscquad margins", description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", help="a built-in scenario name or a path to a .toml file")
    ap.add_argument("--out", required=True, type=cliargs.nonempty, help="output folder")
    add_controller_option(ap)
    ap.add_argument(
        "--at-time",
        type=cliargs.positive_seconds,
        action="append",
        default=None,
        metavar="T",
        help="also linearize the attitude loops at the scenario's reference at t = T s (repeatable; default: "
        "t = 10 s for the paper's eq. 15 reference)",
    )
    ap.add_argument(
        "--crosscheck",
        action="store_true",
        help="fly one and two steps of link delay and PX4's x500 motor lag in process and compare the "
        "simulated limit cycles with the predicted ones",
    )
    return ap


def _json(path: Path, doc: Any) -> None:
    def write(fh: Any) -> None:
        json.dump(doc, fh, indent=2, allow_nan=False)
        fh.write("\n")

    atomic_write_text(path, write)


def _check_json(c: Any) -> dict[str, Any]:
    return {
        "case": c.case,
        "predicted_hz": c.predicted_hz,
        "simulated": None if c.simulated is None else dataclasses.asdict(c.simulated),
        "delay_margin_s": c.delay_margin_s,
        "error": c.error,
    }


def main(argv: Sequence[str] | None = None) -> int:
    from autopilot.control.registry import ControllerError
    from dscquad.parameters import ParamError
    from missions.margins.analysis import compute_margins
    from missions.margins.crosscheck import crosscheck, describe
    from missions.margins.figures import draw_bode, draw_crosscheck, draw_nyquist
    from missions.margins.linearize import LinearizationError
    from missions.margins.report import crosscheck_blocks, margins_blocks
    from missions.report import Block, Heading, render_markdown
    from missions.scenario import load_scenario, with_controller

    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"dscquad margins: error: --out {out}: exists and is not a folder", file=sys.stderr)
        return 2
    try:
        scenario = with_controller(load_scenario(args.scenario), args.controller)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # python-control's notes on its own interpolation
            times = None if args.at_time is None else tuple(args.at_time)
            report = compute_margins(scenario, reference_times_s=times)
            checks = crosscheck(scenario) if args.crosscheck else []
    except (ParamError, ControllerError, LinearizationError, RuntimeError, OSError) as exc:
        print(f"dscquad margins: error: {exc}", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
        figures = [draw_bode(report, out), draw_nyquist(report, out)]
        blocks: list[Block] = [Heading(1, f"Stability margins: {report.scenario}")]
        blocks += margins_blocks(report, figures)
        if checks:
            blocks += crosscheck_blocks(checks, draw_crosscheck(checks, report.dt_s, out))
            _json(out / "crosscheck.json", {"cases": [_check_json(c) for c in checks]})
        _json(out / "margins.json", report.to_json())
        atomic_write_text(out / "margins.md", lambda fh: fh.write(render_markdown(blocks)))
    except OSError as exc:
        print(f"dscquad margins: error: --out {out}: {exc}", file=sys.stderr)
        return 2
    roll = report.loop("attitude", "roll")
    dm = "-" if roll.delay_margin_s is None else f"{roll.delay_margin_s * 1e3:.3g} ms"
    pm = "-" if roll.phase_margin_deg is None else f"{roll.phase_margin_deg:.1f} deg"
    fc = "-" if roll.crossover_hz is None else f"{roll.crossover_hz:.1f} Hz"
    print(f"{report.scenario} ({report.controller}): roll attitude loop: phase margin {pm} at {fc}, delay margin {dm}")
    print(f"  closed loop {'stable' if report.stable else 'UNSTABLE'} (max |z| = {report.spectral_radius:.4f})")
    for c in checks:
        print(f"  {describe(c)}")
    print(f"  -> {out}/margins.json, {out}/margins.md, {out}/figures/")
    return 0

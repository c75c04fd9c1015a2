"""``dscquad sweep SPEC.toml``: run a campaign, then write its report.

Exit status: 0 all runs are in the table (whatever their outcome), 2 the
spec or the options are wrong, 130 interrupted (rerun to resume).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from autopilot.control.registry import scalar_path_note
from dscquad.parameters import ParamError
from missions.options import add_controller_option
from missions.sweep.execute import SweepError, SweepInterrupted, SweepResult, run_sweep, runs_per_hour
from missions.sweep.paths import describe
from missions.sweep.spec import Engine, SweepSpec, load_spec
from missions.sweep.store import ResultsError


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="dscquad sweep",
        description="Run a robustness campaign (grid or Monte Carlo) over a scenario; see docs/sweeps.md.",
    )
    ap.add_argument("spec", nargs="?", help="a sweep spec (.toml) or the name of one in missions/sweeps/")
    ap.add_argument("--out", help="results folder (default: runs/sweeps/<spec name>)")
    ap.add_argument("--workers", type=int, help="local worker processes (default: all cores; 1 runs in this process)")
    ap.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on Dask: tcp://HOST:PORT of a scheduler, or 'local' for a LocalCluster on 127.0.0.1 "
        "(needs pip install 'dscquad[cluster]')",
    )
    ap.add_argument(
        "--engine",
        choices=[e.value for e in Engine],
        help="batch: runs fly together as numpy arrays (default, or the spec's [sweep] engine); "
        "scalar: one at a time through the in-process runner, for comparison",
    )
    ap.add_argument(
        "--chunk-size",
        type=int,
        help="runs per task (default: batches of up to 2048 runs, as many as a multiple of the workers; "
        "scalar engine: about 1 s of work per task)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--allow-code-change",
        action="store_true",
        help="resume even though the simulation code changed since the table was started (keeps the old rows)",
    )
    ap.add_argument("--no-report", action="store_true", help="run only; do not write the report")
    ap.add_argument("--report-only", action="store_true", help="write the report from the table; run nothing")
    ap.add_argument("--dry-run", action="store_true", help="validate the spec and list the runs; run nothing")
    ap.add_argument("--list-params", action="store_true", help="list the parameters a sweep can vary")
    add_controller_option(ap)
    return ap


def default_out(spec_name: str, controller: str | None) -> Path:
    """runs/sweeps/<spec name>, or runs/sweeps/<spec name>-<controller> with --controller."""
    if controller is None:
        return Path("runs") / "sweeps" / spec_name
    from autopilot.control.registry import label

    return Path("runs") / "sweeps" / f"{spec_name}-{re.sub(r'[^A-Za-z0-9_.-]+', '_', label(controller))}"


def _list_params() -> None:
    rows = describe()
    w = max(len(r[0]) for r in rows)
    for path, expected, doc in rows:
        print(f"{path:<{w}}  {expected}; {doc}")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.list_params:
        _list_params()
        return 0
    if not args.spec:
        print("dscquad sweep: error: expected a spec (or --list-params)", file=sys.stderr)
        return 2
    if args.chunk_size is not None and args.chunk_size < 1:
        print(f"dscquad sweep: error: --chunk-size {args.chunk_size}: expected at least 1", file=sys.stderr)
        return 2
    try:
        return _run(args)
    except SweepInterrupted as exc:
        print(f"dscquad sweep: {exc}", file=sys.stderr)
        return 130
    except (ParamError, SweepError, ResultsError) as exc:  # ParamError includes SweepSpecError
        print(f"dscquad sweep: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. ENOSPC: one line, the runs already in results.csv kept for --resume
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"dscquad sweep: error: {exc.strerror or exc}{where}; the runs written so far are kept", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    """Load the spec, then list its runs (--dry-run), or run them and write the report."""
    spec = load_spec(args.spec, args.controller)
    out = Path(args.out) if args.out else default_out(spec.name, args.controller)
    if out.exists() and not out.is_dir():
        print(f"dscquad sweep: error: --out {out}: exists and is not a folder", file=sys.stderr)
        return 2
    if args.dry_run:
        _dry_run(spec)
        return 0
    if not args.report_only:
        result = run_sweep(
            spec,
            out,
            workers=args.workers,
            dask=args.dask,
            chunk_size=args.chunk_size,
            progress=not args.no_progress,
            allow_code_change=args.allow_code_change,
            engine=Engine(args.engine) if args.engine else None,
        )
        _summary(spec, result, out)
    if not args.no_report:
        from missions.sweep.report import write_report

        print(f"report -> {write_report(spec, out)}")
    return 0


def _dry_run(spec: SweepSpec) -> None:
    print(
        f"{spec.source}: {len(spec.runs)} runs of {spec.base.run.duration_s:g} s, base {spec.settings.base!r}, "
        f"controller {spec.base.controller.kind}"
    )
    for task in spec.runs[:20]:
        print(f"  {task.run_id}  " + ", ".join(f"{k} = {v!r}" for k, v in task.values))
    if len(spec.runs) > 20:
        print(f"  ... {len(spec.runs) - 20} more")


def _summary(spec: SweepSpec, result: SweepResult, out: Path) -> None:
    rate = runs_per_hour(result)
    print(
        f"{spec.name}: {result.computed} runs computed, {result.skipped} already in the table "
        f"({result.diverged} diverged, {result.failed} failed) on {result.executor} x{result.workers}, "
        f"{result.engine.value} engine"
        + (f", {rate:,.0f} runs/hour" if rate == rate else "")
        + f" -> {out / 'results.csv'}"
    )
    note = scalar_path_note(spec.base.controller.kind)
    if note and result.engine is Engine.BATCH:
        print(f"  ({note})")

"""Fly each scenario of a replay through a transport and write the output folder atomically.

Each scenario runs through a *transport* (by default the two MAVLink processes
in lockstep, :func:`missions.two_process.run_two_process`), one after another,
under a progress bar.  The output folder then holds::

    <name>/timeseries.csv, <name>/metrics.json, <name>/telemetry.tlog, <name>/flight.ulg (ULog)
    figures/*.png, report.md, report.html

Failures are contained: a scenario that is invalid, raises, diverges, loses
its peer, stops short or writes no telemetry log is marked FAILED (its data
kept as ``*.partial.*`` beside ``FAILED.txt``), the other scenarios still run,
the report says so and the exit code is 1.

Nothing half-written is ever in the output folder: everything is written into
a hidden staging folder inside it and moved into place only when the report is
done; an interrupted replay leaves the previous results as they were.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from dscquad.parameters import ParamError
from dscquad.types import RunOutcome, SensorLevel
from missions.replay.report import Report, build_report
from missions.replay.runs import PAPER_ORDER, NotFlown, ReplaySettings, ScenarioRun, inspect_tlog
from missions.runner import RunRecord, run_in_process, write_outputs
from missions.scenario import Scenario, builtin_names, load_scenario, resolve, with_controller
from missions.ulog.run_log import ULOG_NAME, write_run_ulog

TLOG_NAME = "telemetry.tlog"
FIGURES_DIR = "figures"
REPORT_FILES = ("report.md", "report.html")
#: Names a run folder may not take (they are the report's own).
RESERVED = frozenset({FIGURES_DIR, *REPORT_FILES})

#: ``run(scenario, tlog_path) -> RunRecord``.
RunFunction = Callable[[Scenario, Path], RunRecord]


class ReplayError(Exception):
    """The replay cannot start (bad arguments, no transport)."""


@dataclass(frozen=True)
class Transport:
    """How a scenario is flown: a name for the report, the run function, and whether it writes a tlog."""

    name: str
    run: RunFunction
    writes_tlog: bool


def in_process_transport() -> Transport:
    return Transport("in-process (simulator and autopilot cores in one process, no MAVLink)", _run_in_process, False)


def _run_in_process(scenario: Scenario, tlog_path: Path) -> RunRecord:
    return run_in_process(scenario)


def two_process_transport(instance: int = 0, timeout_s: float = 10.0) -> Transport:
    """The SITL and autopilot processes over UDP MAVLink, in lockstep (imported now, not at module import)."""
    try:
        from missions.two_process import run_two_process
    except ImportError as exc:
        raise ReplayError(
            f"the two-process runner is not available ({exc}); use --in-process to replay without MAVLink"
        ) from None

    def run(scenario: Scenario, tlog_path: Path) -> RunRecord:
        return run_two_process(scenario, instance=instance, timeout_s=timeout_s, tlog_path=tlog_path)

    return Transport(f"two processes (SITL + autopilot) over UDP MAVLink in lockstep, instance {instance}", run, True)


def _write_failed(run_dir: Path, run: ScenarioRun) -> None:
    """Rename the data of a failed run to *.partial.* and say why in FAILED.txt."""
    for name in ("timeseries.csv", "metrics.json"):
        p = run_dir / name
        if p.exists():
            p.rename(run_dir / name.replace(".", ".partial.", 1))
    (run_dir / "FAILED.txt").write_text(f"{run.key}: FAILED\n{run.why()}\n", encoding="utf-8")


def run_scenario(
    key: str,
    source: str,
    transport: Transport,
    run_dir: Path,
    out_root: Path,
    level: SensorLevel | None = None,
    controller: str | None = None,
) -> ScenarioRun:
    """Load, fly and record one scenario into ``run_dir``; never raises for a failure of the scenario.

    ``level``: fly it at this sensor level (``--sensors``) instead of its own; ``controller`` replaces the
    scenario's (``--controller``).
    """
    run = ScenarioRun(key=key, source=source)
    run_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        scenario = with_controller(load_scenario(source), controller).with_level(level)
    except ParamError as exc:
        run.outcome, run.detail = NotFlown.INVALID, str(exc)
    else:
        run.scenario = scenario
        record: RunRecord | None = None
        tlog_path = run_dir / TLOG_NAME
        try:
            record = transport.run(scenario, tlog_path)
        except Exception as exc:  # noqa: BLE001 - a crashed run is reported, the replay goes on
            run.outcome, run.detail = NotFlown.ERROR, f"{type(exc).__name__}: {exc}"
            (run_dir / "traceback.txt").write_text(traceback.format_exc(), encoding="utf-8")
        if record is not None:
            run.scenario = record.scenario  # what was actually flown
            run.outcome, run.detail = record.outcome, record.detail
            table = record.table
            columns = record.columns
            if table.ndim != 2 or table.shape[1] != len(columns):
                run.problems.append(f"table has shape {table.shape}, expected (steps, {len(columns)})")
            else:
                if table.shape[0] != record.scenario.steps:
                    run.problems.append(f"stopped short: {table.shape[0]} of {record.scenario.steps} steps")
                if not np.isfinite(table).all():
                    run.problems.append("non-finite values in the recorded table")
                run.data = {name: table[:, i] for i, name in enumerate(columns)}
            if transport.writes_tlog:
                run.tlog = inspect_tlog(tlog_path)
                if run.tlog.error:
                    run.problems.append(run.tlog.error)
            record.extra = {**record.extra, "replay_status": RunOutcome.COMPLETED.value if run.ok else "failed"}
            try:
                run.metrics = write_outputs(record, run_dir)
                write_run_ulog(record, run_dir / ULOG_NAME)  # an extra file: the CSVs are unchanged
            except Exception as exc:  # noqa: BLE001 - as above: keep the replay going
                run.problems.append(f"writing the outputs failed: {type(exc).__name__}: {exc}")
    run.wall_s = time.perf_counter() - start
    if not run.ok:
        _write_failed(run_dir, run)
    run.files = sorted(str(p.relative_to(out_root)) for p in run_dir.iterdir() if p.is_file())
    return run


# ------------------------------------------------------------------------------------------- the replay
def _keys(names: Sequence[str]) -> list[tuple[str, str]]:
    """(run folder name, scenario source) for each requested name; raises on an unknown or clashing name."""
    out: list[tuple[str, str]] = []
    seen: dict[str, str] = {}
    for name in dict.fromkeys(names):
        path = resolve(name)  # ScenarioError if it is neither a built-in name nor a file
        key = path.stem
        if key in RESERVED or key.startswith("."):
            raise ReplayError(f"{name!r}: a scenario may not be called {key!r} (reserved for the report)")
        if key in seen:
            raise ReplayError(f"{name!r} and {seen[key]!r} would both write {key}/")
        seen[key] = name
        out.append((key, name))
    return out


def _commit(stage: Path, out: Path, entries: Sequence[str]) -> None:
    """Move the staged entries into ``out``, replacing older ones; the report files go last."""
    trash = stage / ".replaced"
    trash.mkdir()
    for name in entries:
        src, dst = stage / name, out / name
        if not src.exists():
            continue
        if src.is_dir() and (dst.exists() or dst.is_symlink()):
            os.replace(dst, trash / name)
        os.replace(src, dst)


def replay(
    names: Sequence[str],
    out_dir: str | Path,
    transport: Transport,
    *,
    progress: bool = True,
    command: str = "",
    level: SensorLevel | None = None,
    controller: str | None = None,
    on_run: Callable[[ScenarioRun], None] | None = None,
) -> Report:
    """Run the scenarios, write everything into ``out_dir`` and return the report.

    ``level`` (``--sensors``) flies them at that sensor level; ``controller`` (``--controller``) with that
    controller instead of their own; ``on_run`` is given each run as it is done (e.g. the live view).
    """
    keys = _keys(names)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".replay-", dir=out))
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    try:
        from tqdm import tqdm

        runs: list[ScenarioRun] = []
        bar = tqdm(keys, desc="replay", unit="scenario", disable=not progress, file=sys.stderr)
        for key, source in bar:
            bar.set_postfix_str(key)
            r = run_scenario(key, source, transport, stage / key, stage, level, controller)
            runs.append(r)
            if on_run is not None:
                on_run(r)
            if progress:
                bar.write(f"  {key}: {r.status}{'' if r.ok else ' (' + r.why() + ')'} in {r.wall_s:.1f} s")
        bar.close()
        settings = ReplaySettings(
            transport=transport.name + (f"; every scenario at --sensors {level}" if level is not None else ""),
            command=command,
            started_utc=started.strftime("%Y-%m-%d %H:%M:%S"),
            wall_s=time.perf_counter() - t0,
            controller=controller or "",
        )
        report = build_report(runs, stage, settings)
        _commit(stage, out, [k for k, _ in keys] + [FIGURES_DIR, *REPORT_FILES])
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    report.md_path = out / "report.md"
    report.html_path = out / "report.html"
    return report


def default_names() -> list[str]:
    """Every built-in scenario, in the paper's order (Fig. 3, 4a, 4b, 4c), then any others."""
    builtin = builtin_names()
    first = [n for n in PAPER_ORDER if n in builtin]
    return first + [n for n in builtin if n not in first]

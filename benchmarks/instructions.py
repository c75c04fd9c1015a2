"""Machine instructions per in-process step, counted by valgrind's callgrind.

    python benchmarks/instructions.py [--parts model,controller,loop,run] [--against DIR]

Seconds on a shared 2-core machine move by several per cent from run to run;
callgrind counts the instructions the CPU executes instead, which are the same
for the same code, inputs and interpreter whatever else the machine is doing.
Each part of ``benchmarks/inprocess.py`` (the model step, the controller step,
the closed loop, a whole ``nominal`` run with logging) runs in a fresh Python
under callgrind with ``PYTHONHASHSEED=0``, after imports and a warm-up, and only
the measured loop is counted (``--toggle-collect`` on the one call that enters
it).  Printed: instructions per 2 ms step.

``--against DIR`` counts the same parts in another checkout (an older commit,
say ``git worktree add /tmp/old <rev>``) with the same interpreter and prints
both with the change in per cent: the way to show that a step got no slower.
Needs ``valgrind`` on PATH (Debian's package of that name).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent
PARTS = ("model", "controller", "loop", "run")
#: The C function that enters the measured loop: nothing else in a run calls it.
ENTRY = "sys_call_tracing"
TIMEOUT_S = 1800.0


def _measure_in_this_process(part: str) -> None:
    """The inner side: build, warm up, then enter the measured loop through ``sys.call_tracing``."""
    from missions.build import flight_core, simulator
    from missions.runner import run_in_process
    from missions.scenario import load_scenario

    sc = load_scenario("nominal")
    n = sc.steps
    state = simulator(sc).truth
    command = flight_core(sc).control(state)[1].command
    sim = simulator(sc)
    flight = flight_core(sc)
    controller = flight.controller
    reference = flight.reference
    run_in_process(sc)
    for k in range(50):
        sim.advance(command)
        controller.step(state, reference.sample(k * 0.002))
        flight.control(sim.observe())

    def model() -> None:
        for _ in range(n):
            sim.advance(command)

    def controller_step() -> None:
        for k in range(n):
            controller.step(state._replace(time_us=k * 2000), reference.sample(k * 0.002))

    def loop() -> None:
        for _ in range(n):
            out = flight.control(sim.observe())[1]
            sim.advance(out.command)

    def run() -> None:
        run_in_process(sc)

    body = {"model": model, "controller": controller_step, "loop": loop, "run": run}[part]
    print(f"steps {n}")
    sys.call_tracing(body, ())


class MeasureError(RuntimeError):
    """callgrind could not be run, or printed no count."""


def count(checkout: Path, part: str) -> tuple[int, int]:
    """(instructions, steps) of ``part`` flown by the code in ``checkout``."""
    env = dict(os.environ, PYTHONHASHSEED="0", PYTHONPATH=str(checkout), MAVLINK20="1")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            "valgrind",
            "--tool=callgrind",
            f"--toggle-collect={ENTRY}",
            f"--callgrind-out-file={Path(tmp) / 'callgrind.out'}",
            sys.executable,
            str(HERE),
            "--inner",
            part,
        ]
        try:
            done = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired as exc:
            raise MeasureError(f"{part} in {checkout}: callgrind ran over {TIMEOUT_S:.0f} s") from exc
    collected = re.search(r"Collected : (\d+)", done.stderr)
    steps = re.search(r"^steps (\d+)$", done.stdout, re.MULTILINE)
    if done.returncode != 0 or collected is None or steps is None:
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise MeasureError(f"{part} in {checkout}: exit {done.returncode}: {tail}")
    return int(collected.group(1)), int(steps.group(1))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated, of " + ", ".join(PARTS))
    ap.add_argument("--against", type=Path, help="another checkout to count beside this one")
    ap.add_argument("--inner", choices=PARTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner:
        _measure_in_this_process(args.inner)
        return 0
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        print(f"instructions: unknown part(s) {', '.join(unknown)}; known: {', '.join(PARTS)}", file=sys.stderr)
        return 2
    if shutil.which("valgrind") is None:
        print("instructions: valgrind is not on PATH (Debian: apt install valgrind)", file=sys.stderr)
        return 2
    if args.against is not None and not (args.against / "missions" / "runner.py").is_file():
        print(f"instructions: --against {args.against}: no missions/runner.py, not a dscquad checkout", file=sys.stderr)
        return 2
    try:
        for part in parts:
            here, steps = count(ROOT, part)
            line = f"{part:<11} {here / steps:10.0f} instructions/step"
            if args.against is not None:
                there, _ = count(args.against.resolve(), part)
                line += f"   against: {there / steps:10.0f}   change {100.0 * (here - there) / there:+6.2f} %"
            print(line, flush=True)
    except MeasureError as exc:
        print(f"instructions: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

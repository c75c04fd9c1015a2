"""Sweep throughput through ``dscquad sweep``, end to end, on both engines (issue 9).

Runs a realistic Monte Carlo campaign (missions/sweeps/uncertainty-mc.toml:
mass, inertia, a wind step of random speed, direction and onset, and a noise
draw per run; 20 s flights at 2 ms) as the user would, in a child process:

    python -m missions.cli sweep SPEC --out DIR --no-report --no-progress [--engine scalar]

and times it from the start of the command to its exit, with the results table
written (interpreter start, spec expansion, worker start-up and the table's
fsyncs included).  Prints, for each engine, flights/hour, how busy the CPUs
were and how much of them the sweep got (the machine is shared: the rate over
that share is what the sweep would do with the machine to itself, the figure to
compare the engines by when the load changed between them); then the
cross-check: every field of every row the scalar engine computed against the
batch engine's row of the same run (floats within 1e-9, strings and booleans
exactly).

The scalar engine flies the first ``--scalar-runs`` runs of the same campaign
(the same run ids: a spec's draws do not depend on its sample count).

Usage: python benchmarks/sweep.py [--runs 4000] [--scalar-runs 200] [--workers 2] [--quick] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from missions.sweep import load_spec, read_results  # noqa: E402

TOL = 1e-9


class Cpu:
    """What the CPUs did while the block ran: all processes' busy share, hypervisor steal, our children's share."""

    def __enter__(self) -> Cpu:
        self._stat = self._read()
        self._kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        stat, kids = self._read(), resource.getrusage(resource.RUSAGE_CHILDREN)
        self.wall_s = time.perf_counter() - self._t
        d = [b - a for a, b in zip(self._stat, stat)]
        total = sum(d)
        self.busy = 1.0 - (d[3] + d[4]) / total if total > 0 else math.nan  # all but idle and iowait
        self.steal = d[7] / total if total > 0 and len(d) > 7 else 0.0
        ours = (kids.ru_utime - self._kids.ru_utime) + (kids.ru_stime - self._kids.ru_stime)
        self.ours = ours / (self.wall_s * (os.cpu_count() or 1))  # share of all CPUs the sweep used
        self.others = max(0.0, self.busy - self.steal - self.ours)

    @staticmethod
    def _read() -> list[int]:
        try:
            with open("/proc/stat", encoding="ascii") as fh:
                return [int(v) for v in fh.readline().split()[1:9]]
        except OSError:
            return [0] * 8

    def describe(self) -> str:
        return (
            f"CPUs {self.busy:.0%} busy: this sweep {self.ours:.0%}, other processes {self.others:.0%}, "
            f"steal {self.steal:.0%}"
        )


def busy_fraction(seconds: float = 2.0) -> float:
    """How busy the machine's CPUs are before we start (other people's processes skew every figure)."""
    a = Cpu._read()
    time.sleep(seconds)
    b = Cpu._read()
    d = [y - x for x, y in zip(a, b)]
    total = sum(d)
    return 1.0 - (d[3] + d[4]) / total if total > 0 else 0.0


def make_spec(base: Path, runs: int, duration_s: float, folder: Path) -> Path:
    """The campaign ``base`` with ``runs`` samples (and another flight duration, if not 20 s)."""
    text = base.read_text(encoding="utf-8")
    lines = [f"samples = {runs}" if ln.startswith("samples =") else ln for ln in text.splitlines()]
    text = "\n".join(lines) + "\n"
    if duration_s != 20.0:
        text = text.replace("[fixed]\n", f"[fixed]\nscenario.duration_s = {duration_s!r}\n", 1)
    path = folder / f"{base.stem}-{runs}.toml"
    path.write_text(text, encoding="utf-8")
    load_spec(path)  # fail here, not in the child, if the spec is wrong
    return path


def sweep(spec: Path, out: Path, engine: str, workers: int) -> tuple[Cpu, str]:
    """Run ``dscquad sweep`` in a child process; its CPU figures and its summary line."""
    cmd = [sys.executable, "-m", "missions.cli", "sweep", str(spec), "--out", str(out), "--workers", str(workers)]
    cmd += ["--engine", engine, "--no-report", "--no-progress"]
    with Cpu() as cpu:
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"dscquad sweep failed ({proc.returncode}):\n{proc.stderr}")
    return cpu, proc.stdout.strip().splitlines()[0]


def cross_check(batch_dir: Path, scalar_dir: Path) -> tuple[int, float, float, int]:
    """(rows compared, max |difference| of the floats, max relative difference, other fields that differ)."""
    batch = {r.run_id: r.cells() for r in read_results(batch_dir, {})}
    scalar = read_results(scalar_dir, {})
    worst = worst_rel = 0.0
    mismatches = 0
    for row in scalar:
        other = batch[row.run_id]
        for key, value in row.cells().items():
            got = other[key]
            if isinstance(value, float) and isinstance(got, float):
                d = abs(got - value)
                worst, worst_rel = max(worst, d), max(worst_rel, d / max(abs(value), 1e-300))
                mismatches += not d <= TOL * max(1.0, abs(value))
            elif got != value:
                mismatches += 1
    return len(scalar), worst, worst_rel, mismatches


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default=str(REPO / "missions/sweeps/uncertainty-mc.toml"), help="the campaign")
    ap.add_argument("--runs", type=int, default=4000, help="flights on the batch engine (default 4000)")
    ap.add_argument("--scalar-runs", type=int, default=200, help="flights on the scalar engine (default 200)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local worker processes (default: all)")
    ap.add_argument("--quick", action="store_true", help="a smoke test: 128 + 8 flights of 4 s")
    ap.add_argument("--keep", help="keep the sweep folders under this directory")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    runs, scalar_runs, duration = args.runs, min(args.scalar_runs, args.runs), 20.0
    if args.quick:
        runs, scalar_runs, duration = 128, 8, 4.0
    base = Path(args.spec)
    print(
        f"machine: {os.cpu_count()} cores; {base.stem}: flights of {duration:g} s at dt = 2 ms, "
        f"{args.workers} local workers"
    )
    busy = busy_fraction()
    print(
        f"CPUs {busy:.0%} busy with other processes before the start" + (" (figures will be low)" if busy > 0.1 else "")
    )

    tmp = tempfile.TemporaryDirectory(prefix="dscquad-bench-")
    root = Path(args.keep) if args.keep else Path(tmp.name)
    root.mkdir(parents=True, exist_ok=True)
    figures: dict[str, Any] = {"cpu_busy_before_start": busy, "workers": args.workers, "flight_s": duration}
    dirs = {}
    for engine, n in (("batch", runs), ("scalar", scalar_runs)):
        spec = make_spec(base, n, duration, root)
        out = root / f"out-{engine}"
        dirs[engine] = out
        cpu, line = sweep(spec, out, engine, args.workers)
        rate = n / cpu.wall_s * 3600.0
        whole = rate / cpu.ours if cpu.ours > 0 else math.nan  # had it had every CPU to itself
        print(
            f"{engine:6s}: {n:5d} flights in {cpu.wall_s:6.1f} s = {rate:10,.0f} flights/hour end to end; "
            f"{cpu.describe()}"
        )
        print(f"        = {whole:10,.0f} flights/hour per whole machine (the rate over the CPU share it got)")
        print(f"        dscquad sweep said: {line}")
        figures[engine] = {
            "flights": n,
            "wall_s": cpu.wall_s,
            "flights_per_hour": rate,
            "flights_per_hour_whole_machine": whole,
            "cpu_busy": cpu.busy,
            "cpu_ours": cpu.ours,
            "cpu_others": cpu.others,
            "cpu_steal": cpu.steal,
            "summary": line,
        }
    ratio = figures["batch"]["flights_per_hour_whole_machine"] / figures["scalar"]["flights_per_hour_whole_machine"]
    print(f"batch / scalar: {ratio:.1f}x per whole machine; goal >= 250,000 flights/hour end to end")
    n, worst, worst_rel, bad = cross_check(dirs["batch"], dirs["scalar"])
    print(
        f"cross-check: {n} rows, every field: max |batch - scalar| {worst:.2e} (relative {worst_rel:.2e}) over the "
        f"floats, {bad} fields beyond 1e-9 or different"
    )
    figures["cross_check"] = {"rows": n, "max_abs": worst, "max_rel": worst_rel, "mismatches": bad}
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    tmp.cleanup()
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

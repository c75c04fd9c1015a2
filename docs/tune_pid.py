"""Reproduce the PID baseline's tuning (docs/controllers.md, "Tuning").

    python docs/tune_pid.py [--scales 1,1.25,...]

One knob: the bandwidth factor k applied to PX4's defaults scaled to this
airframe (:func:`autopilot.control.pid_tuning.bandwidth_scaled`, every loop k times
faster, the ratios between loops kept).  For each k the script flies the
built-in scenarios nominal, noise, offset-start, wind and mass35-inertia15 for
their 20 s and prints the largest horizontal and vertical errors over [3, 20] s
and the fraction of steps at which the allocation saturated.

Criterion: the largest k on the grid for which the noise scenario (the paper's
Section V-B3 with our N1 levels) saturates the allocation on no more steps than
the paper's DSC cascade does there.  That k is
:data:`autopilot.control.pid_tuning.TUNED_BANDWIDTH_SCALE`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autopilot.control.base import Controller  # noqa: E402
from autopilot.control.dsc import DscController  # noqa: E402
from autopilot.control.pid import PidController  # noqa: E402
from autopilot.control.pid_tuning import bandwidth_scaled, px4_defaults  # noqa: E402
from missions.scenario import load_scenario  # noqa: E402
from sitl.model import ModelDiverged  # noqa: E402
from sitl.simulator import Simulator  # noqa: E402

SCENARIOS = ("nominal", "noise", "offset-start", "wind", "mass35-inertia15")


def fly(ctl: Controller, name: str) -> tuple[float, float, float]:
    """(max horizontal error m, max vertical error m over [3, 20] s, fraction of steps saturated); inf if diverged."""
    sc = load_scenario(name)
    sim = Simulator(sc.plant, sc.run.dt_s, sc.initial.to_state(), sc.wind, sc.noise)
    eh = ev = 0.0
    clipped = 0
    try:
        for _ in range(sc.steps):
            s = sim.truth
            ref = sc.reference.sample(s.time_s)
            out = ctl.step(sim.sensors.measure(s), ref)
            sim.advance(out.command)
            clipped += out.allocation_clipped
            if s.time_s >= 3.0:
                eh = max(eh, abs(s.north_m - ref.north_m), abs(s.east_m - ref.east_m))
                ev = max(ev, abs(s.down_m - ref.down_m))
    except ModelDiverged:
        return float("inf"), float("inf"), 1.0
    return eh, ev, clipped / sc.steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scales", default="1,1.25,1.5,1.75,2,2.25,2.5,2.75,3,3.5,4")
    args = ap.parse_args()
    scales = [float(x) for x in args.scales.split(",")]
    sc = load_scenario("noise")
    dsc_sat = fly(DscController(sc.nominal, sc.gains), "noise")[2]
    print(f"DSC (eq. 16) in the noise scenario: allocation saturated on {dsc_sat:.4f} of the steps")
    print("k     " + "  ".join(f"{n[:12]:>28s}" for n in SCENARIOS))
    chosen = None
    base = px4_defaults()
    for k in scales:
        row = []
        noise_sat = 1.0
        for name in SCENARIOS:
            eh, ev, sat = fly(PidController(load_scenario(name).nominal, bandwidth_scaled(base, k)), name)
            row.append(f"h {eh:7.4f} v {ev:7.5f} s {sat:5.3f}")
            if name == "noise":
                noise_sat = sat
        print(f"{k:<5g} " + "  ".join(row), flush=True)
        if noise_sat <= dsc_sat:
            chosen = k
    print(f"largest k with noise-case saturation <= DSC's: {chosen}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

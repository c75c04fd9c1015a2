"""In-process speed: microseconds per step and times faster than real time.

    python benchmarks/inprocess.py [--repeat 5]

Prints the model step (RK4 + motor map), the controller step, and a whole
20 s `nominal` run (sensors + reference + controller + RK4 + logging), each
the best of --repeat runs.  Target (issue 2): <= 40 us per step for RK4 plus
the controller, i.e. >= 50x real time for one vehicle.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from missions.build import flight_core, simulator
from missions.runner import run_in_process
from missions.scenario import load_scenario


def best_of(repeat: int, fn: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    sc = load_scenario("nominal")
    n = sc.steps

    sim = simulator(sc)
    flight = flight_core(sc)
    state = sim.truth
    _, out = flight.control(state)
    cmd = out.command

    def model_only() -> None:
        s = simulator(sc)
        for _ in range(n):
            s.advance(cmd)

    def controller_only() -> None:
        f = flight_core(sc)
        c = f.controller
        ref = f.reference
        for k in range(n):
            st = state._replace(time_us=k * 2000)
            c.step(st, ref.sample(k * 0.002))

    def closed_loop() -> None:
        s = simulator(sc)
        f = flight_core(sc)
        for _ in range(n):
            _, o = f.control(s.observe())
            s.advance(o.command)

    def full_run() -> None:
        run_in_process(sc)

    t_model = best_of(args.repeat, model_only) / n * 1e6
    t_ctrl = best_of(args.repeat, controller_only) / n * 1e6
    t_loop = best_of(args.repeat, closed_loop) / n * 1e6
    t_run = best_of(args.repeat, full_run) / n * 1e6
    dt_us = sc.run.dt_s * 1e6
    print(f"steps per run: {n} (dt = {dt_us:g} us, {sc.run.duration_s:g} s of flight)")
    print(f"model step (motor map + RK4):          {t_model:7.2f} us/step")
    print(f"controller step (reference + cascade): {t_ctrl:7.2f} us/step")
    print(f"closed loop (sensors+ctrl+RK4):        {t_loop:7.2f} us/step = {dt_us / t_loop:6.1f}x real time")
    print(f"full run_in_process (with logging):    {t_run:7.2f} us/step = {dt_us / t_run:6.1f}x real time")
    print(f"target: <= 40 us/step closed loop (>= 50x real time): {'met' if t_loop <= 40 else 'NOT met'}")


if __name__ == "__main__":
    main()

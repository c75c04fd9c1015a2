"""RotorPy's PX4-protocol simulator (``rotorpy.vehicles.px4_multirotor.PX4Multirotor``) as a program.

    python examples/rotorpy_simulator.py [--port 4560] [--duration 20] [--dt 0.002] [--preset px4_sihsim_quadx]

It listens on tcp:127.0.0.1:PORT, waits (RotorPy waits forever; here at most --wait s) for a flight stack's
HEARTBEAT, then steps its vehicle --duration s of simulated time in lockstep: each step sends
HIL_STATE_QUATERNION + HIL_SENSOR and applies the HIL_ACTUATOR_CONTROLS that answers them
(``omega = u * rotor_speed_max``).  Fly it with dscquad's autopilot::

    dscquad autopilot rotorpy-eq15 --simulator px4 --connect tcp:127.0.0.1:4560 --out runs/rotorpy

RotorPy's quirks, which this wrapper keeps (docs/interop.md): it waits for a HEARTBEAT before anything;
with no HIL_ACTUATOR_CONTROLS within 10 ms of wall time it commands zero motors for that step, and the
late answer is then taken for the next step (``--answer-wait S`` waits up to S more: a lockstep); it
sends no HIL_GPS, magnetometer or barometer; its HIL_STATE_QUATERNION body rates are FLU.  It counts the
steps that got no answer (``late``) and prints it.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rotorpy_simulator")
    ap.add_argument("--port", type=int, default=4560)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    ap.add_argument("--dt", type=float, default=0.002, help="step, s (RotorPy's own default is 0.01)")
    ap.add_argument("--wait", type=float, default=60.0, help="wall seconds to wait for the flight stack")
    ap.add_argument(
        "--integrator",
        default="RK45",
        help="scipy solve_ivp method (default RK45, Multirotor's own: 1.6 ms a step here; "
        "PX4Multirotor's default Radau takes 37 ms a step)",
    )
    ap.add_argument(
        "--start",
        choices=("hover", "ground"),
        default="hover",
        help="hover: in the air at the origin, rotors at hover speed, no ground plane (the paper's zero "
        "initial conditions; default); ground: on RotorPy's ground, rotors stopped",
    )
    ap.add_argument("--flights", type=int, default=1, help="serve this many flights, one per connection")
    ap.add_argument("--no-noise", action="store_true", help="RotorPy's IMU noise off (it is on by default)")
    ap.add_argument(
        "--answer-wait",
        type=float,
        default=0.0,
        help="wall seconds to keep waiting for a step's HIL_ACTUATOR_CONTROLS after RotorPy's own 10 ms "
        "(default 0: RotorPy's behaviour, a late answer flies a zero-motor step; > 0: a lockstep that a "
        "loaded machine cannot break, as the tests fly)",
    )
    args = ap.parse_args(argv)
    if not args.answer_wait >= 0.0:
        ap.error(f"--answer-wait {args.answer_wait}: expected >= 0 s")

    import numpy as np
    from rotorpy.vehicles.px4_multirotor import PX4Multirotor
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params

    for n in range(args.flights):
        code = fly_once(args, PX4Multirotor, quad_params, np)
        if code != 0:
            return code
        if args.flights > 1:
            print(f"rotorpy_simulator: flight {n + 1} of {args.flights} done", file=sys.stderr, flush=True)
    return 0


def fly_once(args: argparse.Namespace, PX4Multirotor: Any, quad_params: dict, np: Any) -> int:  # noqa: N803
    """One flight: a fresh vehicle, a fresh connection (RotorPy's constructor waits for the HEARTBEAT)."""
    # RotorPy's constructor blocks in wait_heartbeat() for ever: a watchdog bounds it.
    ready = threading.Event()

    def watchdog() -> None:
        if not ready.wait(args.wait):
            print(f"rotorpy_simulator: no flight stack within {args.wait:g} s", file=sys.stderr, flush=True)
            os._exit(3)

    threading.Thread(target=watchdog, daemon=True).start()
    # RotorPy's identity attitude has the nose (FLU x) east: yaw 90 deg in NED.  Start it facing north
    # (yaw 0, as dscquad's scenarios start), a quarter turn about ENU up: q = (x, y, z, w).
    initial = {
        "x": np.zeros(3),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.zeros(4),
    }
    if args.start == "hover":
        hover = math.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
        initial["rotor_speeds"] = np.full(4, hover)
    vehicle = PX4Multirotor(
        quad_params,
        initial_state=initial,
        enable_ground=args.start == "ground",
        mavlink_url=f"tcpin:127.0.0.1:{args.port}",
        integrator_kwargs={"method": args.integrator},
    )
    ready.set()
    if args.no_noise:
        vehicle._enable_imu_noise = False
    late = 0
    original = vehicle._fetch_latest_px4_control

    def counted(blocking: bool = True) -> Any:  # the same call, counted: None is RotorPy's zero-motor step
        nonlocal late
        got = original(blocking)
        if got is None and args.answer_wait > 0.0:  # each call waits RotorPy's 10 ms; keep calling, bounded
            deadline = time.monotonic() + args.answer_wait
            while got is None and time.monotonic() < deadline:
                got = original(blocking)
            if got is None:  # a lockstep peer silent for that long is gone
                raise ConnectionError(f"no HIL_ACTUATOR_CONTROLS within --answer-wait {args.answer_wait:g} s")
        if got is None:
            late += 1
        return got

    vehicle._fetch_latest_px4_control = counted
    state = vehicle.initial_state
    control = {"cmd_motor_speeds": np.zeros(4)}
    steps = round(args.duration / args.dt)
    t0 = time.perf_counter()
    try:
        for _ in range(steps):
            state = vehicle.step(state, control, args.dt)
    except (ConnectionError, OSError) as exc:
        print(f"rotorpy_simulator: the flight stack went away: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    x = state["x"]
    print(
        f"rotorpy_simulator: {steps} steps of {args.dt:g} s in {wall:.1f} s wall; late {late}; "
        f"final ENU position {x[0]:.4f} {x[1]:.4f} {x[2]:.4f} m",
        file=sys.stderr,
    )
    vehicle.conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ground-station endpoint's cost per control step: telemetry building and sending, and a command served.

    python benchmarks/ground_services.py [--ticks 5000] [--repeat 5]

Times ``GcsEndpoint.tick`` of a vehicle hovering at 2.5 m (both links at their default rates, PX4 dialect, the
messages sent to loopback ports nobody reads), called once per 2 ms control step as the loop does, and
``GcsEndpoint.on_readable`` serving one COMMAND_LONG (GET_MESSAGE_INTERVAL, answered with COMMAND_ACK and
MESSAGE_INTERVAL).  Prints the best of --repeat, in microseconds per call.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from vehicle_helpers import Bench  # noqa: E402

from dscquad.vehicle_types import FlightMode  # noqa: E402
from mavlink_bridge import mavlink as M  # noqa: E402
from mavlink_bridge.gcs import GcsEndpoint  # noqa: E402


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    bench = Bench()
    v = bench.vehicle
    v.arm()
    v.takeoff()
    bench.run(15.0, lambda: v.mode is FlightMode.HOLD)
    state = v.last_state
    ep = GcsEndpoint(v, gcs_port=_free_port(), api_port=_free_port(), gcs_local_port=0, api_local_port=0)
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    ask = mav.command_long_encode(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30, 0, 0, 0, 0, 0, 0).pack(mav)
    api = ep.links[1].sock
    try:
        tick_best = cmd_best = float("inf")
        now = 0.0
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for _ in range(args.ticks):
                now += 0.002
                ep.tick(now, state)
            tick_best = min(tick_best, (time.perf_counter() - t0) / args.ticks)
            t0 = time.perf_counter()
            n = max(args.ticks // 10, 1)
            for _ in range(n):
                station.sendto(ask, api.getsockname())
                ep.on_readable(api, now)
            cmd_best = min(cmd_best, (time.perf_counter() - t0) / n)
    finally:
        ep.close()
        station.close()
    print(f"GcsEndpoint.tick: {tick_best * 1e6:.2f} us per control step (best of {args.repeat} x {args.ticks})")
    print(f"one COMMAND_LONG served (on_readable): {cmd_best * 1e6:.2f} us")


if __name__ == "__main__":
    main()

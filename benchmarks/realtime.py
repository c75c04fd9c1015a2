"""Real-time mode: the 500 Hz stream as a third-party listener sees it.

    python benchmarks/realtime.py [--seconds 60] [--scenario nominal]

Starts `python -m autopilot --clock realtime` and `python -m sitl --clock
realtime --out 127.0.0.1:PORT`, listens on PORT like a ground station or a
logger would, and prints the ODOMETRY rate it received and the error of the
inter-arrival periods against dt (p50 / p99 / max).  Target (issue 3):
500 Hz +- 0.5 %, p99 period error <= 0.2 ms.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time

import numpy as np

from mavlink_bridge import codec
from missions.scenario import load_scenario
from missions.two_process import free_udp_port


def machine_floor(seconds: float, dt: float) -> np.ndarray:
    """Lateness (ms) of a bare 500 Hz deadline loop in this process: the machine's own jitter floor."""
    from dscquad.runtime import sleep_until

    late = []
    nxt = time.perf_counter()
    for _ in range(int(seconds / dt)):
        nxt += dt
        sleep_until(nxt)
        late.append(time.perf_counter() - nxt)
    late_ms: np.ndarray = np.asarray(late) * 1e3
    return late_ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--scenario", default="nominal")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    sim_port, listen_port = free_udp_port(), free_udp_port()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", listen_port))
    listener.settimeout(5.0)
    common = [sc.source, "--clock", "realtime", "--port", str(sim_port), "--duration", str(args.seconds)]
    ap_proc = subprocess.Popen([sys.executable, "-m", "autopilot", *common[:-2]], stderr=subprocess.DEVNULL)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", *common, "--out", f"127.0.0.1:{listen_port}"], stderr=subprocess.DEVNULL
    )
    arrivals: list[float] = []
    try:
        end = time.monotonic() + args.seconds + 10.0
        while time.monotonic() < end and sitl.poll() is None:
            try:
                data, _ = listener.recvfrom(4096)
            except TimeoutError:
                break
            if codec.frame_msgid(data) == codec.ODOMETRY_ID:
                arrivals.append(time.perf_counter())
    finally:
        for p in (sitl, ap_proc):
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        listener.close()
    t = np.asarray(arrivals)
    if t.size < 10:
        raise SystemExit(f"only {t.size} ODOMETRY messages received")
    periods = np.diff(t)
    dt = sc.run.dt_s
    err = np.abs(periods - dt) * 1e3
    rate = (t.size - 1) / (t[-1] - t[0])
    nominal = 1.0 / dt
    print(f"received {t.size} ODOMETRY messages over {t[-1] - t[0]:.1f} s")
    print(f"rate: {rate:.2f} Hz (nominal {nominal:g} Hz, error {100 * (rate - nominal) / nominal:+.3f} %)")
    print(
        f"period error: p50 {np.percentile(err, 50):.3f} ms, p99 {np.percentile(err, 99):.3f} ms, "
        f"max {err.max():.3f} ms"
    )
    floor = machine_floor(min(args.seconds, 10.0), dt)
    print(
        f"machine floor (bare deadline loop, no MAVLink, no model): p50 {np.percentile(floor, 50):.3f} ms, "
        f"p99 {np.percentile(floor, 99):.3f} ms, max {floor.max():.3f} ms"
    )
    ok = abs(rate - nominal) / nominal <= 0.005 and np.percentile(err, 99) <= 0.2
    print(f"target 500 Hz +- 0.5 %, p99 <= 0.2 ms: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()

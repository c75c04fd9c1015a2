"""Two-process lockstep speed, beside a bare pymavlink round trip measured in the same run.

    python benchmarks/lockstep.py [--scenario nominal] [--rounds 10000]

Prints the steps/s and times real time of a lockstep `nominal` replay through
`python -m sitl` + `python -m autopilot` (the SITL's own loop time, start-up
excluded, and the whole run including process start), then a bare request /
response round trip between two processes that encode and decode the same two
messages with pymavlink over loopback UDP.  Their ratio shows how much of that
ceiling the design uses.  Target (issue 3): >= 10x real time (5,000 steps/s).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

from missions.scenario import load_scenario
from missions.two_process import free_udp_port, run_two_process


def _echo(port: int, rounds: int) -> None:
    from mavlink_bridge import mavlink
    from mavlink_bridge.link import UdpLink

    link = UdpLink(("127.0.0.1", port), 1, 1)
    link.set_wait_timeout(5.0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for _ in range(rounds):
        got = link.recv_raw(wait=True)
        if got is None:
            return
        data, addr = got
        msg = mavlink.MAVLink(None).decode(bytearray(data))
        reply = mavlink.MAVLink_hil_actuator_controls_message(msg.time_usec, [0.7] * 4 + [0.0] * 12, 0, 0)
        link.sock.sendto(reply.pack(mav), addr)
    link.close()


def bare_round_trip(rounds: int) -> list[float]:
    """Round-trip times (s) of ODOMETRY -> HIL_ACTUATOR_CONTROLS, pymavlink encode+decode on both sides."""
    from mavlink_bridge import codec, mavlink
    from mavlink_bridge.link import UdpLink
    from missions.scenario import load_scenario as _load

    port = free_udp_port()
    proc = mp.get_context("spawn").Process(target=_echo, args=(port, rounds), daemon=True)
    proc.start()
    link = UdpLink(("127.0.0.1", 0), 1, 158)
    link.set_wait_timeout(5.0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)
    state = _load("nominal").initial.to_state()
    times = []
    time.sleep(1.0)  # let the echo process bind
    try:
        for k in range(rounds):
            t0 = time.perf_counter()
            link.sock.sendto(codec.state_message(state._replace(time_us=k)).pack(mav), ("127.0.0.1", port))
            got = link.recv_raw(wait=True)
            if got is None:
                raise RuntimeError("echo process did not answer within 5 s")
            mavlink.MAVLink(None).decode(bytearray(got[0]))
            times.append(time.perf_counter() - t0)
    finally:
        proc.join(10)
        if proc.is_alive():
            proc.terminate()
        link.close()
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="nominal")
    ap.add_argument("--rounds", type=int, default=10000, help="bare round trips to time")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    t0 = time.perf_counter()
    rec = run_two_process(sc)
    wall = time.perf_counter() - t0
    steps = rec.table.shape[0]
    loop_s = rec.extra["link"]["sitl_loop_wall_us"] * 1e-6
    rt = bare_round_trip(args.rounds)
    med = statistics.median(rt)
    print(f"scenario {sc.name}: {rec.outcome.value}, {steps} steps of {sc.run.dt_s * 1e3:g} ms")
    print(
        f"lockstep loop:   {steps / loop_s:8.0f} steps/s = {sc.run.duration_s / loop_s:5.1f}x real time "
        f"({loop_s / steps * 1e6:.1f} us/step, SITL loop time)"
    )
    print(
        f"whole run:       {steps / wall:8.0f} steps/s = {sc.run.duration_s / wall:5.1f}x real time "
        f"(including process start-up, {wall:.2f} s)"
    )
    print(
        f"bare pymavlink round trip: median {med * 1e6:.1f} us, mean {statistics.fmean(rt) * 1e6:.1f} us "
        f"=> ceiling {1 / med:.0f} round trips/s"
    )
    print(f"design uses {(steps / loop_s) * med:.2f}x the bare round-trip rate (ratio of steps/s to ceiling)")
    print(f"target >= 5000 steps/s (10x real time): {'met' if steps / loop_s >= 5000 else 'NOT met'}")


if __name__ == "__main__":
    main()

"""``dscquad sitl SCENARIO`` / ``python -m sitl SCENARIO``: the simulator process's options and wiring.

It builds the scenario's simulator (:func:`missions.build.simulator`: plant, wind, initial state, sensor
noise), binds the UDP link and runs :class:`sitl.loop.SimulatorLoop` over
:class:`mavlink_bridge.sim_link.SimLink` (lockstep or real time: see :mod:`sitl.loop`).  ``--protocol px4``
or ``ardupilot-json`` hands the simulator to another flight stack instead (:mod:`missions.interop_sitl`).

Sensor level (``--sensors hil``, or ``[sensors] level = "hil"`` in the scenario): each step sends what the
sensors delivered; the truth stays in this process's log.  ``--home`` places the local origin on the Earth
for the GNSS (the autopilot must be given the same).
"""

from __future__ import annotations

import argparse
import sys

from dscquad import cliargs
from dscquad.clock import WallClock
from dscquad.geo import GeoOrigin
from dscquad.runtime import AtomicFile, StopSignal
from dscquad.types import ClockMode, RunOutcome
from mavlink_bridge import codec
from mavlink_bridge.link import (
    DEFAULT_HOST,
    SIM_COMPID,
    SIM_LOCAL_OFFSET,
    SIM_PORT,
    SIM_SYSID,
    LinkError,
    UdpLink,
    default_sitl_port,
    parse_address,
)
from mavlink_bridge.sim_link import SimLink
from mavlink_bridge.tlog_view import GcsTlogRecorder
from missions.build import simulator
from missions.interop_sitl import sitl_main
from missions.options import add_sensors_option
from missions.scenario import ScenarioError, load_scenario
from sitl.loop import SimulatorLoop, SitlConfig


def build_parser(prog: str = "dscquad sitl") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description="The simulator process (paper eq. 1-2) over UDP MAVLink.")
    ap.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    ap.add_argument("--clock", type=ClockMode, choices=list(ClockMode), default=ClockMode.LOCKSTEP)
    ap.add_argument(
        "--speed",
        type=cliargs.positive,
        default=None,
        help="lockstep pacing, N x real time (default: as fast as possible)",
    )
    ap.add_argument("--host", default=DEFAULT_HOST, help="address to bind and of the autopilot (default 127.0.0.1)")
    ap.add_argument(
        "--port", type=cliargs.port, default=None, help=f"autopilot's simulator port (default {SIM_PORT} + instance)"
    )
    ap.add_argument("--instance", type=cliargs.instance, default=0, help="offset added to every port")
    ap.add_argument(
        "--bind-port",
        type=cliargs.bind_port,
        default=None,
        help=f"local port of the simulator, the one the autopilot accepts states from (default: --port + "
        f"{SIM_LOCAL_OFFSET}, {SIM_PORT + SIM_LOCAL_OFFSET} + instance; 0: any free one)",
    )
    ap.add_argument(
        "--bind-fd",
        type=int,
        default=None,
        metavar="FD",
        help="use the UDP socket inherited as descriptor FD, already bound on --host (what the launchers pass: "
        "no window between choosing the port and binding it; docs/reliability.md)",
    )
    ap.add_argument("--out", action="append", default=[], metavar="HOST:PORT", help="mirror the telemetry there")
    ap.add_argument(
        "--duration",
        type=cliargs.nonnegative_seconds,
        default=None,
        help="override the scenario's duration (s); 0 = forever",
    )
    ap.add_argument(
        "--timeout", type=cliargs.positive_seconds, default=10.0, help="seconds to wait for a silent autopilot"
    )
    ap.add_argument(
        "--esc-timeout",
        type=cliargs.positive_seconds,
        default=0.1,
        help="realtime: motors stop after this many s of silence",
    )
    ap.add_argument("--ground", action="store_true", help="add a ground plane at down = 0 (not in the paper)")
    ap.add_argument("--log", type=cliargs.output_file, default=None, help="write the ground-truth log (.npz) here")
    add_sensors_option(
        ap,
        "state: send the 12 states (ODOMETRY); hil: send what the sensors measure (default: the scenario's)",
    )
    ap.add_argument("--home", default=None, help="LAT,LON,ALT of the local origin for the GNSS (default: PX4 SITL's)")
    ap.add_argument(
        "--tlog",
        type=cliargs.output_file,
        default=None,
        help="write a MAVLink telemetry log (.tlog) here: the simulator link and the vehicle's ground-station view",
    )
    interop = ap.add_argument_group("other flight stacks", "be the simulator of PX4 or ArduPilot (docs/interop.md)")
    interop.add_argument(
        "--protocol",
        choices=("dscquad", "px4", "ardupilot-json"),
        default="dscquad",
        help="dscquad: the private link to dscquad's autopilot (default); px4: PX4's simulator protocol "
        "(HIL_SENSOR/HIL_GPS/HIL_STATE_QUATERNION, lockstep); ardupilot-json: ArduPilot's SIM_JSON physics",
    )
    interop.add_argument(
        "--listen",
        default=None,
        help="px4: tcp:HOST:PORT or udp:HOST:PORT (default tcp:127.0.0.1:4560 + instance); "
        "ardupilot-json: udp:HOST:PORT (default udp:127.0.0.1:9002 + 10 x instance)",
    )
    interop.add_argument(
        "--connect-timeout", type=cliargs.positive_seconds, default=120.0, help="seconds to wait for the flight stack"
    )
    interop.add_argument(
        "--any-host", action="store_true", help="allow --listen on a non-loopback address (default: 127.0.0.0/8 only)"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = StopSignal()
    try:
        scenario = load_scenario(args.scenario).with_level(args.sensors)
        if args.protocol != "dscquad":
            return sitl_main(scenario, args, stop)
        origin = GeoOrigin.parse(args.home) if args.home else GeoOrigin()
        mirror = [parse_address(a) for a in args.out]
    except (ScenarioError, ValueError) as exc:
        print(f"dscquad sitl: error: {exc}", file=sys.stderr)
        return RunOutcome.FAILED.exit_code
    port = args.port if args.port is not None else SIM_PORT + args.instance
    try:
        if args.bind_port is not None:
            bind_port = args.bind_port
        else:  # an inherited socket is taken as bound; else the default the autopilot expects
            bind_port = 0 if args.bind_fd is not None else default_sitl_port(port)
    except ValueError as exc:
        print(f"dscquad sitl: error: {exc}", file=sys.stderr)
        return RunOutcome.FAILED.exit_code
    steps: int | None = scenario.steps
    if args.duration is not None:
        steps = None if args.duration == 0 else round(args.duration / scenario.run.dt_s)
    sim = simulator(scenario, 0.0 if args.ground else None, origin)
    tlog = AtomicFile(args.tlog) if args.tlog else None
    try:
        link = UdpLink(
            (args.host, bind_port), SIM_SYSID, SIM_COMPID, tlog=tlog.fh if tlog else None, bound_fd=args.bind_fd
        )
    except LinkError as exc:
        print(f"dscquad sitl: error: {exc}", file=sys.stderr)
        return RunOutcome.FAILED.exit_code
    config = SitlConfig(clock=args.clock, speed=args.speed, peer_timeout_s=args.timeout, esc_timeout_s=args.esc_timeout)
    sim_link = SimLink(
        link,
        (args.host, port),
        sim,
        codec.CommandCodec(scenario.nominal.omega_max_rad_s),
        resend_s=config.resend_s,
        mirror=mirror,
        gcs_tlog=GcsTlogRecorder(tlog.fh) if tlog is not None else None,
    )
    proc = SimulatorLoop(sim, sim_link, steps, config, WallClock(), stop)
    print(
        f"dscquad sitl: {scenario.name}, {args.clock}, {scenario.level} level, dt {scenario.run.dt_s * 1e3:g} ms, "
        f"autopilot at {args.host}:{port}, from {link.address[0]}:{link.address[1]}",
        file=sys.stderr,
        flush=True,
    )
    proc.log.record = args.log is not None
    with link:
        result = proc.run()
    if tlog is not None:
        tlog.commit()  # a stopped run's tlog is still a valid record of what was flown
    if args.log:
        proc.save(args.log, result)
    level = "" if result.outcome is RunOutcome.COMPLETED else f": {result.detail}"
    print(
        f"dscquad sitl: {result.outcome.value} after {result.steps} steps{level}; link {result.stats}", file=sys.stderr
    )
    return result.outcome.exit_code

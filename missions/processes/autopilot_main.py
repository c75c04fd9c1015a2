"""``dscquad autopilot SCENARIO`` / ``python -m autopilot SCENARIO``: the autopilot process's options and wiring.

It builds what the scenario flies (:mod:`missions.build`: the controller through the registry, the flight
core or, with ``--gcs``, the vehicle and its ground-station endpoint; at sensor level the estimator in front)
and hands it to :class:`autopilot.loop.AutopilotLoop` over :class:`mavlink_bridge.autopilot_link.AutopilotLink`.
``--simulator px4`` flies another program's vehicle instead (:mod:`missions.foreign`).

The controller is the scenario's (``[controller]``) or ``--controller``'s.  With ``--step-budget`` (by
default the step with ``--clock realtime`` and none in lockstep) or ``--time-steps``, each control call is
timed (:class:`dscquad.step_timer.StepTimer`) and the statistics go to the log's stats; a default lockstep
run does not time them.  Who may feed the controller: ``--sitl-port`` (what the launchers pass), else the
simulator's default port (``--port`` + 100, which a simulator started by hand binds).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from autopilot.control.registry import ControllerError
from autopilot.loop import AutopilotConfig, AutopilotLoop, Flight, ServicesClock
from autopilot.navigation import EstimatedFlight
from dscquad import cliargs
from dscquad.clock import WallClock
from dscquad.geo import GeoOrigin
from dscquad.runtime import ProcessResult, StopSignal
from dscquad.step_timer import LOCKSTEP_BUDGET_WHY, StepTimer, lockstep_budget_s
from dscquad.types import ClockMode, RunOutcome, SensorLevel
from mavlink_bridge import codec
from mavlink_bridge.autopilot_link import AutopilotLink, Service
from mavlink_bridge.link import (
    AUTOPILOT_COMPID,
    AUTOPILOT_SYSID,
    DEFAULT_HOST,
    SIM_LOCAL_OFFSET,
    SIM_PORT,
    Address,
    LinkError,
    UdpLink,
    default_sitl_port,
)
from missions.build import controller_name, estimated_flight, estimated_vehicle, flight_core
from missions.build import vehicle as build_vehicle
from missions.options import add_controller_option, add_sensors_option
from missions.scenario import Scenario, ScenarioError, load_scenario, with_controller


def build_parser(prog: str = "dscquad autopilot") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog, description="The flight-controller process: the scenario's controller (the paper's SMC/DSC cascade)."
    )
    ap.add_argument("scenario", help="built-in scenario name or path to a .toml file (reference, gains, nominal model)")
    add_controller_option(ap)
    ap.add_argument(
        "--step-budget",
        type=cliargs.nonnegative_seconds,
        default=None,
        help="wall seconds a control step may take before the run fails (default: the step with "
        "--clock realtime; in lockstep 60 s + 2 x the duration over the steps, as a two-process run's "
        "bound; 0: none)",
    )
    ap.add_argument(
        "--time-steps",
        action="store_true",
        help="time every control call (the log's ctl_* stats); on whenever there is a step budget",
    )
    ap.add_argument("--clock", type=ClockMode, choices=list(ClockMode), default=ClockMode.LOCKSTEP)
    ap.add_argument("--host", default=DEFAULT_HOST, help="address to bind (default 127.0.0.1)")
    ap.add_argument(
        "--port", type=cliargs.port, default=None, help=f"simulator port to listen on (default {SIM_PORT} + instance)"
    )
    ap.add_argument("--instance", type=cliargs.instance, default=0, help="offset added to every port")
    ap.add_argument(
        "--sitl-port",
        type=cliargs.port,
        default=None,
        help="accept states only from the simulator bound to this port on --host (what the launchers pass; "
        f"default: --port + {SIM_LOCAL_OFFSET}, the simulator's default, {SIM_PORT + SIM_LOCAL_OFFSET} + instance; "
        "docs/reliability.md)",
    )
    ap.add_argument(
        "--bind-fd",
        type=int,
        default=None,
        metavar="FD",
        help="use the UDP socket inherited as descriptor FD, already bound to --host:--port (what run_two_process "
        "passes: no window between choosing the port and binding it; docs/reliability.md)",
    )
    ap.add_argument(
        "--connect-timeout",
        type=cliargs.positive_seconds,
        default=30.0,
        help="seconds to wait for the simulator to appear",
    )
    ap.add_argument(
        "--timeout", type=cliargs.positive_seconds, default=10.0, help="seconds of simulator silence before giving up"
    )
    ap.add_argument(
        "--failsafe-timeout",
        type=cliargs.positive_seconds,
        default=0.5,
        help="realtime: failsafe after this silence (s)",
    )
    ap.add_argument("--log", type=cliargs.output_file, default=None, help="write the controller log (.npz) here")
    gcs = ap.add_argument_group("vehicle", "be a vehicle for ground stations and APIs (docs/vehicle.md)")
    gcs.add_argument("--gcs", action="store_true", help="fly from MAVLink clients instead of the scenario's reference")
    gcs.add_argument("--gcs-port", type=cliargs.port, default=14550, help="ground-station port (default 14550)")
    gcs.add_argument(
        "--api-port", type=cliargs.port, default=14540, help="API port before the instance offset (default 14540)"
    )
    gcs.add_argument("--home", default=None, help="LAT,LON,ALT of the local origin (default: PX4 SITL's home)")
    gcs.add_argument("--signing-key", default=None, help="file with a 32-byte MAVLink 2 signing key (64 hex digits)")
    gcs.add_argument(
        "--key-per-vehicle",
        action="store_true",
        help="sign with this vehicle's key derived from --signing-key and the system id "
        "(mavlink_bridge.signing.vehicle_key; what fly --count N does)",
    )
    add_sensors_option(
        ap,
        "state: fly on the 12 states (ODOMETRY); hil: estimate from HIL_SENSOR/HIL_GPS/vision "
        "(default: the scenario's)",
    )
    gcs.add_argument("--sysid", type=int, default=None, help="MAVLink system id (default: instance + 1, as PX4 SITL)")
    gcs.add_argument("--dialect", choices=("px4", "ardupilot"), default="px4", help="autopilot family to speak as")
    foreign = ap.add_argument_group("foreign simulator", "fly another program's vehicle (docs/interop.md)")
    foreign.add_argument(
        "--simulator",
        choices=("dscquad", "px4"),
        default="dscquad",
        help="dscquad: listen for dscquad's SITL (default); px4: connect to a simulator of PX4's protocol "
        "(Gazebo, RotorPy, dscquad sitl --protocol px4) and answer HIL_SENSOR in lockstep",
    )
    foreign.add_argument("--connect", default=None, help="with --simulator px4: tcp:HOST:PORT or udp:HOST:PORT")
    foreign.add_argument(
        "--out", type=Path, default=None, help="with --simulator px4: write DIR/timeseries.csv, metrics.json"
    )
    gcs.add_argument(
        "--ulog", type=Path, default=None, help="log the vehicle's flight to this ULog file (docs/logs.md)"
    )
    gcs.add_argument("--view", action="store_true", help="stream the flight to a running Rerun viewer (docs/logs.md)")
    gcs.add_argument("--rrd", type=Path, default=None, help="save the flight's Rerun recording to this file")
    return ap


def _view_service(args: argparse.Namespace, scenario: Scenario, vehicle: Any) -> Service:
    """``--view`` / ``--rrd FILE``: the vehicle's flight in Rerun (what it flew on: no truth in this process)."""
    from missions.view.recording import LiveView, ViewService, open_recording

    rec = open_recording(f"{scenario.name} {args.instance}", args.rrd, connect=args.rrd is None)
    nominal = scenario.nominal
    return ViewService(LiveView(rec, arm_m=nominal.arm_m, rotors=nominal.airframe.rotors), vehicle)


def _ulog_service(args: argparse.Namespace, scenario: Scenario, vehicle: Any, nav: EstimatedFlight | None) -> Service:
    """``--ulog FILE``: the vehicle's flight as PX4 logs it, a row per answered state."""
    from missions.ulog.session import ULogService, VehicleRecorder

    origin = GeoOrigin.parse(args.home) if args.home else None
    sysid = args.sysid if args.sysid is not None else args.instance + 1
    aiding = (lambda: nav.aiding_lost) if nav is not None else None
    return ULogService(
        VehicleRecorder(args.ulog, vehicle, scenario, origin=origin, aiding_lost=aiding, system_id=sysid)
    )


def _vehicle(args: argparse.Namespace, scenario: Scenario) -> tuple[Flight, list[Service], EstimatedFlight | None]:
    """The GCS-driven vehicle and its ground-station endpoint (``--gcs``); at sensor level its estimator."""
    from mavlink_bridge.gcs import GcsEndpoint
    from mavlink_bridge.signing import load_signing_key, vehicle_key

    vehicle = build_vehicle(scenario)
    origin = GeoOrigin.parse(args.home) if args.home else None
    key = load_signing_key(args.signing_key) if args.signing_key else None
    if key is not None and args.key_per_vehicle:
        key = vehicle_key(key, args.sysid if args.sysid is not None else args.instance + 1)
    endpoint = GcsEndpoint(
        vehicle,
        instance=args.instance,
        gcs_port=args.gcs_port,
        api_port=args.api_port,
        origin=origin,
        signing_key=key,
        signing_clock=time.time if key is not None else None,  # signing timestamps are wall-clock by spec
        sysid=args.sysid,
        dialect=args.dialect,
    )
    nav = estimated_vehicle(scenario, vehicle, origin) if scenario.sensors.hil else None
    services: list[Service] = [endpoint]
    if args.ulog is not None:
        services.append(_ulog_service(args, scenario, vehicle, nav))
    if args.view or args.rrd is not None:
        services.append(_view_service(args, scenario, vehicle))
    return vehicle, services, nav


def _flight(args: argparse.Namespace, scenario: Scenario) -> tuple[Flight, list[Service], EstimatedFlight | None]:
    """What this process flies: the vehicle (``--gcs``), or the scenario's reference (on the estimate at
    sensor level); the controller comes from the scenario through :mod:`missions.build`."""
    if args.gcs:
        return _vehicle(args, scenario)
    if scenario.sensors.hil:
        nav = estimated_flight(scenario, GeoOrigin.parse(args.home) if args.home else None)
        return nav.flight, [], nav
    return flight_core(scenario), [], None


def _error(exc: Exception) -> int:
    print(f"dscquad autopilot: error: {exc}", file=sys.stderr)
    return RunOutcome.FAILED.exit_code


def _say(text: str) -> None:
    print(f"dscquad autopilot: {text}", file=sys.stderr, flush=True)


def _name_foreign(addr: Address, peer: Address) -> None:
    _say(f"dropping datagrams from {addr[0]}:{addr[1]}, not the simulator {peer[0]}:{peer[1]} (counted as foreign)")


def _timer(args: argparse.Namespace, scenario: Scenario) -> tuple[StepTimer | None, bool, str]:
    """The control calls' timer (None: untimed), whether its statistics are reported, and what its budget is."""
    budget = args.step_budget
    report_timing = bool(budget or args.time_steps)
    if budget is None:
        budget = (
            scenario.run.dt_s
            if args.clock is ClockMode.REALTIME
            else lockstep_budget_s(scenario.run.duration_s, scenario.run.dt_s)
        )
        report_timing = report_timing or args.clock is ClockMode.REALTIME
    why = "real time" if args.step_budget or args.clock is ClockMode.REALTIME else LOCKSTEP_BUDGET_WHY
    return (StepTimer(budget) if (budget or args.time_steps) else None), report_timing, why


def _fly(
    args: argparse.Namespace,
    scenario: Scenario,
    flown: tuple[Flight, list[Service], EstimatedFlight | None],
    link: UdpLink,
    sitl: Address,
    stop: StopSignal,
) -> tuple[AutopilotLoop, ProcessResult]:
    """Run the loop over the link until the run ends; the services hear why, then close."""
    flight, services, nav = flown
    clock = WallClock()
    services_clock = ServicesClock(time.monotonic)
    level = SensorLevel.HIL if nav is not None else SensorLevel.STATE
    command_codec = codec.CommandCodec(scenario.nominal.omega_max_rad_s)
    state_link = AutopilotLink(link, command_codec, args.clock, level, services_clock.now_s, services, sitl=sitl)
    state_link.on_foreign = _name_foreign
    config = AutopilotConfig(
        clock=args.clock,
        connect_timeout_s=args.connect_timeout,
        peer_timeout_s=args.timeout,
        failsafe_timeout_s=args.failsafe_timeout,
    )
    timer, report_timing, why = _timer(args, scenario)
    name = controller_name(scenario)
    proc = AutopilotLoop(
        flight, state_link, config, clock, services_clock, stop, nav, timer=timer, controller_name=name
    )
    proc.report_timing, proc.budget_why, proc.say = report_timing, why, _say
    proc.record = args.log is not None
    try:
        with link:
            result = proc.run()
        state_link.farewell(result.outcome.value + (f": {result.detail}" if result.detail else ""))
    finally:
        state_link.close_services()
    return proc, result


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = StopSignal()
    try:
        scenario = with_controller(load_scenario(args.scenario), args.controller).with_level(args.sensors)
        if args.simulator == "px4":
            from missions.foreign import autopilot_main

            return autopilot_main(scenario, args, stop)
        flown = _flight(args, scenario)
    except (ScenarioError, ControllerError, ValueError, OSError) as exc:
        return _error(exc)
    port = args.port if args.port is not None else SIM_PORT + args.instance
    try:
        sitl_port = args.sitl_port if args.sitl_port is not None else default_sitl_port(port)
        link = UdpLink((args.host, port), AUTOPILOT_SYSID, AUTOPILOT_COMPID, bound_fd=args.bind_fd)
    except (LinkError, ValueError) as exc:
        return _error(exc)
    _say(
        f"{scenario.name}, controller {controller_name(scenario)}, {args.clock}, "
        f"{scenario.level} level, listening on {args.host}:{port}, states from {args.host}:{sitl_port} only"
    )
    proc, result = _fly(args, scenario, flown, link, (args.host, sitl_port), stop)
    if args.log:
        proc.save(args.log, result)
    tail = "" if result.outcome is RunOutcome.COMPLETED else f": {result.detail}"
    print(
        f"dscquad autopilot: {result.outcome.value} after {result.steps} steps{tail}; link {result.stats}",
        file=sys.stderr,
    )
    return result.outcome.exit_code

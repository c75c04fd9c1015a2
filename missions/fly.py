"""``dscquad fly [SCENARIO]``: a vehicle on the ground that ground stations and scripts can fly.

Starts the simulator (``python -m sitl --ground``) and the autopilot
(``python -m autopilot --gcs``) as two processes over the MAVLink simulator
link, in lockstep paced at ``--speed`` (default 1) or with ``--clock
realtime``; prints where to point a ground station and runs until Ctrl-C (or
``--duration``).  ``--in-process`` runs both cores in this process instead
(:class:`missions.vehicle_loop.VehicleLoop`).  The vehicle starts disarmed on
the ground at the home given by ``--home LAT,LON,ALT``.  ``--sensors hil``
flies it sensor level: the simulator sends what its sensors measure, the
vehicle's estimator aligns itself on the ground and the ground stations see
its estimate (docs/sensor_level.md).

``--count N`` starts a fleet: instances ``--instance`` .. ``--instance`` + N - 1,
each its own simulator and autopilot process on PX4 SITL's ports for its
instance, system id instance + 1 (or ``--sysid`` + its index), its home
:data:`FLEET_SPACING_M` metres east of the previous one's; every vehicle
sends to the one ground-station port.  ``--dialect ardupilot`` speaks
ArduCopter instead of PX4 (docs/vehicle.md).

``--controller KIND`` flies another controller than the scenario's; its gains
are vehicle parameters.  A controller that raises, answers NaN, or takes
longer than the step in real time (``--step-budget``, by default the step
divided by ``--speed``) sends the vehicle into failsafe: a STATUSTEXT naming
it, motors stopped (flight termination), arming refused until restart.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import TYPE_CHECKING

from dscquad import cliargs
from dscquad.geo import PX4_SITL_HOME, GeoOrigin
from dscquad.parameters import ParamError
from dscquad.types import ClockMode

if TYPE_CHECKING:
    from missions.scenario import Scenario

#: How far apart (east, metres) the vehicles of a fleet start, as PX4's multi-vehicle SITL spreads them.
FLEET_SPACING_M = 5.0


class FlyError(ValueError):
    """A bad command-line value; the message says which."""


def parse_home(text: str) -> GeoOrigin:
    try:
        return GeoOrigin.parse(text)
    except ValueError as exc:
        raise FlyError(f"--home {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="dscquad fly", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="nominal", help="plant, gains, wind and noise (default: nominal)")
    ap.add_argument("--speed", type=cliargs.positive, default=1.0, help="simulated seconds per wall second (default 1)")
    ap.add_argument("--home", default=",".join(str(x) for x in PX4_SITL_HOME), help="LAT,LON,ALT of the origin")
    ap.add_argument("--instance", type=cliargs.instance, default=0, help="port offset, as PX4 SITL's -i (default 0)")
    ap.add_argument("--gcs-port", type=cliargs.port, default=14550, help="ground-station port (default 14550)")
    ap.add_argument(
        "--api-port", type=cliargs.port, default=14540, help="API port before the instance offset (default 14540)"
    )
    ap.add_argument("--signing-key", help="file with a 32-byte MAVLink 2 signing key (64 hex digits)")
    ap.add_argument(
        "--shared-signing-key",
        action="store_true",
        help="with --count N: every vehicle signs with --signing-key itself (default: each its own key, "
        "mavlink_bridge.signing.vehicle_key(key, sysid))",
    )
    ap.add_argument(
        "--duration",
        type=cliargs.positive_seconds,
        help="stop after this many wall seconds (default: until Ctrl-C)",
    )
    ap.add_argument(
        "--clock", type=ClockMode, choices=list(ClockMode), default=ClockMode.LOCKSTEP, help="simulator clock"
    )
    ap.add_argument("--in-process", action="store_true", help="simulator and autopilot in this process")
    from missions.options import add_controller_option, add_sensors_option

    add_sensors_option(ap)
    ap.add_argument("--count", type=int, default=1, help="vehicles to start (instances --instance.., default 1)")
    ap.add_argument("--sysid", type=int, default=None, help="system id of the first vehicle (default instance + 1)")
    ap.add_argument(
        "--dialect", choices=("px4", "ardupilot"), default="px4", help="speak as PX4 (default) or ArduCopter"
    )
    add_controller_option(ap)
    ap.add_argument(
        "--step-budget",
        type=cliargs.nonnegative_seconds,
        default=None,
        metavar="S",
        help="failsafe when control steps take longer than S wall seconds (default: the step / --speed; 0: none)",
    )
    ap.add_argument(
        "--log-dir",
        default="logs",
        help="where each vehicle's ULog goes, as PX4 SITL: DIR/YYYY-MM-DD/HH_MM_SS[_iN].ulg (default logs; "
        "'' for none; docs/logs.md)",
    )
    from missions.view.cli import add_view_options

    add_view_options(ap)
    return ap


def rrd_path(args: argparse.Namespace, instance: int) -> str | None:
    """``--rrd FILE`` of one vehicle: FILE itself, or FILE's stem + ``_i<instance>`` in a fleet."""
    rrd = getattr(args, "rrd", None)
    if rrd is None:
        return None
    return str(rrd) if args.count == 1 else str(rrd.with_name(f"{rrd.stem}_i{instance}{rrd.suffix}"))


def ulog_path(args: argparse.Namespace, instance: int, started: time.struct_time) -> str | None:
    """The ULog file of one vehicle of this session (None with ``--log-dir ''``).

    >>> import argparse, time
    >>> ulog_path(argparse.Namespace(log_dir="logs", count=2), 3, time.gmtime(0))
    'logs/1970-01-01/00_00_00_i3.ulg'
    """
    if not getattr(args, "log_dir", ""):
        return None
    tag = f"_i{instance}" if args.count > 1 else ""
    return f"{args.log_dir}/{time.strftime('%Y-%m-%d', started)}/{time.strftime('%H_%M_%S', started)}{tag}.ulg"


#: After one child ended by itself, how long the other may take to notice and say so before it is stopped (s).
#: The autopilot announces a lost simulator after DSC_TEL_LOSS_T (0.5 s) on STATUSTEXT.
SURVIVOR_GRACE_S = 2.0
#: How long a child may take to stop after SIGTERM before it is killed (s): generous, a loaded machine is slow.
STOP_WAIT_S = 20.0


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _bound_socket_other_than(ports: set[int]) -> socket.socket:
    """A UDP socket bound to a free loopback port not in ``ports``, for the simulator to inherit."""
    from mavlink_bridge.link import bound_udp_socket

    while True:
        sock = bound_udp_socket()
        if sock.getsockname()[1] not in ports:
            return sock
        sock.close()


def step_budget(args: argparse.Namespace, dt_s: float) -> float:
    """The wall time a control step may take: --step-budget, else the step in real time at --speed (0: none)."""
    if args.step_budget is not None:
        return float(args.step_budget)
    return dt_s / args.speed if args.speed > 0 else 0.0


def fleet_homes(origin: GeoOrigin, count: int) -> list[GeoOrigin]:
    """Each vehicle's home: ``FLEET_SPACING_M`` apart along east, the first at ``origin``.

    >>> homes = fleet_homes(GeoOrigin(), 3)
    >>> [round(GeoOrigin().to_local(h.lat_deg, h.lon_deg)[1], 6) for h in homes]
    [0.0, 5.0, 10.0]
    """
    out = []
    for i in range(count):
        lat, lon = origin.to_global(0.0, FLEET_SPACING_M * i)
        out.append(GeoOrigin(lat, lon, origin.alt_amsl_m))
    return out


def check_fleet(args: argparse.Namespace) -> None:
    if args.count < 1:
        raise FlyError(f"--count {args.count}: expected at least 1")
    if args.count > 1 and args.in_process:
        raise FlyError("--count with --in-process: a fleet runs as two processes per vehicle")
    if not (0 <= args.instance and args.instance + args.count <= 100):
        raise FlyError(f"--instance {args.instance} --count {args.count}: instances must stay within 0..99")
    if args.sysid is not None and not (1 <= args.sysid and args.sysid + args.count - 1 <= 255):
        raise FlyError(f"--sysid {args.sysid} --count {args.count}: system ids must stay within 1..255")
    from mavlink_bridge.gcs import api_port_problem

    for k in range(args.count):
        if problem := api_port_problem(args.api_port, args.instance + k):
            raise FlyError(problem)


def _commands(
    args: argparse.Namespace, scenario: Scenario, instance: int, home: GeoOrigin, sysid: int | None, sitl_port: int
) -> list[list[str]]:
    """The autopilot and simulator command lines of one vehicle (``sitl_port``: the only sender it accepts)."""
    from mavlink_bridge.link import SIM_PORT

    port = str(SIM_PORT + instance)
    source = scenario.source
    ap_cmd = [sys.executable, "-m", "autopilot", source, "--gcs", "--clock", args.clock, "--port", port]
    ap_cmd += ["--instance", str(instance), "--gcs-port", str(args.gcs_port), "--api-port", str(args.api_port)]
    home_arg = f"{home.lat_deg},{home.lon_deg},{home.alt_amsl_m}"
    ap_cmd += ["--home", home_arg, "--connect-timeout", "30", "--sensors", scenario.level]
    ap_cmd += ["--sitl-port", str(sitl_port)]
    ap_cmd += ["--dialect", args.dialect] + (["--sysid", str(sysid)] if sysid is not None else [])
    ap_cmd += ["--controller", scenario.controller.kind, "--step-budget", repr(step_budget(args, scenario.run.dt_s))]
    if args.signing_key:
        ap_cmd += ["--signing-key", args.signing_key]
        if args.count > 1 and not args.shared_signing_key:
            ap_cmd += ["--key-per-vehicle"]  # each its own key (docs/reliability.md, "Client signing")
    ulog = ulog_path(args, instance, getattr(args, "started", None) or time.gmtime())
    if ulog is not None:
        ap_cmd += ["--ulog", ulog]
    rrd = rrd_path(args, instance)
    if rrd is not None:
        ap_cmd += ["--rrd", rrd]
    elif getattr(args, "view", False):
        ap_cmd += ["--view"]
    sitl_cmd = [sys.executable, "-m", "sitl", source, "--ground", "--duration", "0", "--port", port]
    sitl_cmd += ["--bind-port", str(sitl_port)]
    sitl_cmd += ["--clock", args.clock] + (["--speed", repr(args.speed)] if args.clock is ClockMode.LOCKSTEP else [])
    sitl_cmd += ["--sensors", scenario.level, "--home", home_arg]
    return [ap_cmd, sitl_cmd]


def _start_fleet(
    args: argparse.Namespace, scenario: Scenario, origin: GeoOrigin, procs: dict[str, subprocess.Popen[bytes]]
) -> None:
    """Start every vehicle's autopilot and simulator into ``procs`` (filled as they start, to be stopped)."""
    from dscquad.runtime import die_with_parent
    from mavlink_bridge.link import SIM_PORT

    preexec = die_with_parent()
    taken = {SIM_PORT + args.instance + i for i in range(args.count)}
    for i, home in enumerate(fleet_homes(origin, args.count)):
        sysid = None if args.sysid is None else args.sysid + i
        sock = _bound_socket_other_than(taken)  # bound here, inherited: no window to race for its port
        sitl_port = int(sock.getsockname()[1])
        taken.add(sitl_port)
        ap_cmd, sitl_cmd = _commands(args, scenario, args.instance + i, home, sysid, sitl_port)
        sitl_cmd += ["--bind-fd", str(sock.fileno())]
        tag = f" {args.instance + i}" if args.count > 1 else ""
        try:
            procs[f"autopilot{tag}"] = subprocess.Popen(ap_cmd, preexec_fn=preexec)
            procs[f"simulator{tag}"] = subprocess.Popen(sitl_cmd, preexec_fn=preexec, pass_fds=(sock.fileno(),))
        finally:
            sock.close()


def _watch(procs: dict[str, subprocess.Popen[bytes]], stop: threading.Event, duration_s: float | None) -> list[str]:
    """Until we are stopped, ``duration_s`` is over or one ends by itself; the names of those that ended.

    When one ended by itself, the survivors first get :data:`SURVIVOR_GRACE_S` to notice.
    """
    deadline = None if duration_s is None else time.monotonic() + duration_s
    while not stop.is_set() and all(p.poll() is None for p in procs.values()):
        if deadline is not None and time.monotonic() >= deadline:
            break
        stop.wait(0.2)
    ended = [name for name, p in procs.items() if p.poll() is not None]
    if ended and not stop.is_set():
        grace = time.monotonic() + SURVIVOR_GRACE_S
        while time.monotonic() < grace and any(p.poll() is None for p in procs.values()):
            stop.wait(0.05)
    return ended


def _stop_all(procs: dict[str, subprocess.Popen[bytes]]) -> None:
    """SIGTERM to every child still running; a child that ignores it for :data:`STOP_WAIT_S` is killed."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs.values():
        try:
            p.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def _two_process(args: argparse.Namespace, origin: GeoOrigin) -> int:
    """SITL and autopilot, two programs per vehicle; all stopped on Ctrl-C, SIGTERM, at --duration or when one ends.

    Returns 0 when we stopped them (Ctrl-C, SIGTERM, --duration), 1 when one ended by itself: it failed to
    start (a busy port...), crashed or was killed.  The survivors then get :data:`SURVIVOR_GRACE_S` to notice
    (the autopilot announces the failsafe to ground stations) and are stopped with SIGTERM; no child outlives
    this process (and, on Linux, not even a SIGKILL of it: :func:`dscquad.runtime.die_with_parent`).
    """
    from missions.scenario import load_scenario, with_controller

    scenario = with_controller(load_scenario(args.scenario), args.controller).with_level(args.sensors)
    if args.view and args.rrd is None:
        from missions.view.recording import spawn_viewer

        spawn_viewer()  # one viewer; every autopilot connects to it
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    ended: list[str] = []
    try:
        _start_fleet(args, scenario, origin, procs)
        _announce(
            scenario.name,
            origin,
            args,
            "two processes" + (" each" if args.count > 1 else "") + f", {args.clock}, {scenario.level} level",
        )
        ended = _watch(procs, stop, args.duration)
    finally:
        _stop_all(procs)
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
    if ended:
        for name, p in procs.items():
            how = "ended by itself" if name in ended else "then stopped"
            print(f"dscquad fly: the {name} {how} ({_describe_exit(p.returncode)})", file=sys.stderr)
        return 1
    print("dscquad fly: stopped")
    return 0


def _announce(name: str, origin: GeoOrigin, args: argparse.Namespace, how: str) -> None:
    count = getattr(args, "count", 1)
    api = args.api_port + args.instance
    first = args.sysid if getattr(args, "sysid", None) is not None else args.instance + 1
    dialect = getattr(args, "dialect", "px4")
    who = f"{count} vehicles, systems {first}..{first + count - 1}" if count > 1 else f"system {first}"
    print(f"dscquad fly: {name} ({dialect}, {who}), disarmed on the ground at {origin.lat_deg}, {origin.lon_deg}, "
          f"{origin.alt_amsl_m} m AMSL ({how}, speed x{args.speed:g})")  # fmt: skip
    print(f"  ground stations (QGroundControl, MAVProxy): udp 127.0.0.1:{args.gcs_port}")
    print(f"      mavproxy.py --master=udpin:127.0.0.1:{args.gcs_port}")
    apis = f"{api}" if count == 1 else f"{api}..{api + count - 1}"
    print(f"  APIs (MAVSDK): udpin://127.0.0.1:{apis}")
    ulog = ulog_path(args, args.instance, getattr(args, "started", None) or time.gmtime())
    if ulog is not None:
        print(f"  ULog: {ulog}" + (" (one per vehicle, _i<instance>)" if count > 1 else ""))
    print(f"  signing: {'on' if args.signing_key else 'off'}; Ctrl-C stops", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    args.started = time.gmtime()
    from autopilot.control.registry import ControllerError
    from mavlink_bridge.signing import SigningKeyError, load_signing_key
    from missions.scenario import load_scenario, with_controller
    from missions.vehicle_loop import VehicleLoop

    try:
        origin = parse_home(args.home)
        check_fleet(args)
        if args.view or args.rrd is not None:
            from missions.view.recording import rerun_module

            rerun_module()  # rerun-sdk is there (a clear error here, not in each autopilot)
        key = load_signing_key(args.signing_key) if args.signing_key else None
        if not args.in_process:
            return _two_process(args, origin)
        scenario = with_controller(load_scenario(args.scenario), args.controller).with_level(args.sensors)
        view = None
        if args.view or args.rrd is not None:
            from missions.view.recording import LiveView, open_recording

            rec = open_recording(scenario.name, args.rrd)
            nominal = scenario.nominal
            view = LiveView(rec, arm_m=nominal.arm_m, estimate=scenario.sensors.hil, rotors=nominal.airframe.rotors)
        loop = VehicleLoop(
            scenario,
            speed=args.speed,
            step_budget_s=step_budget(args, scenario.run.dt_s),
            origin=origin,
            instance=args.instance,
            gcs_port=args.gcs_port,
            api_port=args.api_port,
            signing_key=key,
            signing_clock=time.time if key is not None else None,
            sysid=args.sysid,
            dialect=args.dialect,
            ulog_path=ulog_path(args, args.instance, args.started),
            view=view,
        )
    except (FlyError, SigningKeyError, ParamError, ControllerError, ValueError, OSError, RuntimeError) as exc:
        print(f"dscquad fly: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    _announce(loop.scenario.name, origin, args, "in process")
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        loop.start()
        while not stop.is_set() and loop.running:
            if deadline is not None and time.monotonic() >= deadline:
                break
            stop.wait(0.2)
    finally:
        loop.stop()
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
    if loop.error is not None:
        print(f"dscquad fly: stopped: {loop.error}", file=sys.stderr)
        return 1
    print(f"dscquad fly: stopped after {loop.sim_time_s:.1f} s simulated")
    return 0


if __name__ == "__main__":
    sys.exit(main())

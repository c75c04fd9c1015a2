"""A flight in Rerun (https://rerun.io, PyPI ``rerun-sdk``): the vehicle's pose and path, the reference,
the setpoints, the motor speeds, the estimate against the truth.

Two ways in, the same entities (docs/logs.md, "The live view"):

* :func:`send_flight`: a whole flight from its per-step columns (a finished run's table or its
  timeseries.csv), one ``send_columns`` per entity, every step;
* :class:`LiveView`: a flight as it happens (``dscquad fly``), one sample per :attr:`LiveView.PERIOD_US`
  of simulated time; its path is re-sent once a second.

The entities, under an optional prefix (the scenario's name in a replay): ``world`` (NED, Z down) with
``world/vehicle`` (its pose; ``world/vehicle/airframe`` the arms, motor 1 red), ``world/path``,
``world/reference`` and ``world/reference_path``, ``world/estimate`` at sensor level; time series
``position/{x,y,z}/*``, ``attitude/{roll,pitch,yaw}/*``, ``motors/omega1..4``, ``thrust/u1``,
``estimate_error/position_m``.  Time is the simulation's, on the timeline ``sim_time``.

A recording goes to a viewer that :func:`open_recording` spawns (``--view``), to one already running
(``connect``: the autopilots of ``dscquad fly --view``) or to an ``.rrd`` file (``--rrd FILE``, headless).
Nothing here feeds back into the flight: the view only reads what the flight produced.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from missions.ulog.flight_log import quaternion

if TYPE_CHECKING:
    import rerun

TIMELINE = "sim_time"
APPLICATION_ID = "dscquad"
INSTALL_HINT = "pip install -e '.[view]'"
AXES = (("x", "x", "x_d"), ("y", "y", "y_d"), ("z", "z", "z_d"))
ANGLES = (("roll", "phi", "phi_d"), ("pitch", "theta", "theta_d"), ("yaw", "psi", "psi_d"))
#: A finished flight is shown at 100 Hz of simulated time (every 5th step at 500 Hz): what the eye can use,
#: a fifth of the recording.
PERIOD_S = 0.01
COLORS = {"truth": (31, 119, 180), "reference": (255, 127, 14), "setpoint": (255, 127, 14), "estimate": (44, 160, 44)}


class ViewError(RuntimeError):
    """The view cannot start (rerun-sdk missing, a viewer that cannot be reached); the message says why."""


def rerun_module() -> Any:
    try:
        import rerun as rr
    except ImportError:
        raise ViewError(f"--view and --rrd need rerun-sdk ({INSTALL_HINT})") from None
    return rr


def open_recording(name: str, rrd: str | Path | None = None, *, connect: bool = False) -> rerun.RecordingStream:
    """A recording named ``name``: saved to ``rrd``, else sent to a viewer (spawned, or running with ``connect``)."""
    rr = rerun_module()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=None)
    rec.send_recording_name(name)
    if rrd is not None:
        Path(rrd).parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(rrd))
    elif connect:
        rec.connect_grpc()
    else:
        rec.spawn()
    stream: rerun.RecordingStream = rec
    return stream


def blueprint(prefixes: list[str], estimate: bool) -> Any:
    """The layout: the 3D world beside the time series, a tab per prefix (scenario)."""
    import rerun.blueprint as rrb

    def one(p: str) -> Any:
        plots = [rrb.TimeSeriesView(origin=f"{p}position", name="position (NED, m)")]
        plots.append(rrb.TimeSeriesView(origin=f"{p}attitude", name="attitude (rad)"))
        plots.append(rrb.TimeSeriesView(origin=f"{p}motors", name="motor speeds (rad/s)"))
        if estimate:
            plots.append(rrb.TimeSeriesView(origin=f"{p}estimate_error", name="estimate - truth (m)"))
        return rrb.Horizontal(
            rrb.Spatial3DView(origin=f"{p}world", name=f"{p.rstrip('/') or 'flight'} (NED)"),
            rrb.Vertical(*plots),
            column_shares=[3, 2],
            name=p.rstrip("/") or "flight",
        )

    tabs = [one(p) for p in prefixes]
    return rrb.Blueprint(tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs), collapse_panels=True)


def _prefix(prefix: str) -> str:
    return f"{prefix.strip('/')}/" if prefix else ""


def airframe(arm_m: float, rotors: Any = None) -> Any:
    """The arms in the body frame (FRD), motor 1's in red: from ``rotors`` (the scenario's airframe,
    dscquad/airframe.py: each rotor's position in arms), else the paper's + configuration."""
    rr = rerun_module()
    if rotors is None:
        rotors = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))
    arms = [[[0.0, 0.0, 0.0], [arm_m * r[0], arm_m * r[1], 0.0]] for r in rotors]
    colors = [(230, 40, 40)] + [(60, 60, 60)] * (len(arms) - 1)
    return rr.LineStrips3D(arms, colors=colors, radii=0.01)


def setup(
    rec: rerun.RecordingStream, prefix: str = "", arm_m: float = 0.2, estimate: bool = True, rotors: Any = None
) -> None:
    """The static parts of one flight: the world's axes, the airframe, the series' names and colours."""
    rr = rerun_module()
    p = _prefix(prefix)
    rec.log(f"{p}world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    rec.log(f"{p}world/vehicle/airframe", airframe(arm_m, rotors), static=True)
    for axis, _, _ in AXES:
        for kind in ("truth", "reference", "estimate")[: 3 if estimate else 2]:
            rec.log(f"{p}position/{axis}/{kind}", rr.SeriesLines(colors=[COLORS[kind]], names=[kind]), static=True)
    for angle, _, _ in ANGLES:
        for kind in ("truth", "setpoint", "estimate")[: 3 if estimate else 2]:
            rec.log(f"{p}attitude/{angle}/{kind}", rr.SeriesLines(colors=[COLORS[kind]], names=[kind]), static=True)
    for i in range(1, 5):
        rec.log(f"{p}motors/omega{i}", rr.SeriesLines(names=[f"motor {i}"]), static=True)


def _xyzw(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    return quaternion(phi, theta, psi)[:, [1, 2, 3, 0]]


def send_flight(
    rec: rerun.RecordingStream, data: Mapping[str, np.ndarray], prefix: str = "", arm_m: float = 0.2, rotors: Any = None
) -> None:
    """A whole flight from its columns (:mod:`dscquad.log_schema` names), a sample every :data:`PERIOD_S`."""
    rr = rerun_module()
    p = _prefix(prefix)
    setup(rec, prefix, arm_m, "x_est" in data, rotors)
    t_all = np.asarray(data["t"], dtype=np.float64)
    if len(t_all) == 0:
        return
    stride = max(1, int(round(PERIOD_S / float(np.median(np.diff(t_all))))) if len(t_all) > 1 else 1)
    data = {k: np.asarray(v)[::stride] for k, v in data.items()}
    send_samples(rec, data, prefix)
    pos = np.stack([data["x"], data["y"], data["z"]], axis=1)
    ref = np.stack([data["x_d"], data["y_d"], data["z_d"]], axis=1)
    rec.log(f"{p}world/path", rr.LineStrips3D([pos], colors=[COLORS["truth"]], radii=0.005), static=True)
    rec.log(f"{p}world/reference_path", rr.LineStrips3D([ref], colors=[COLORS["reference"]], radii=0.004), static=True)


def send_samples(rec: rerun.RecordingStream, data: Mapping[str, np.ndarray], prefix: str = "") -> None:
    """The time-indexed entities of samples of a flight, one ``send_columns`` per entity."""
    rr = rerun_module()
    p = _prefix(prefix)
    t = np.asarray(data["t"], dtype=np.float64)
    index = [rr.TimeColumn(TIMELINE, duration=t)]

    def series(path: str, values: np.ndarray) -> None:
        rec.send_columns(f"{p}{path}", indexes=index, columns=rr.Scalars.columns(scalars=values))

    pos = np.stack([data["x"], data["y"], data["z"]], axis=1)
    ref = np.stack([data["x_d"], data["y_d"], data["z_d"]], axis=1)
    quat = _xyzw(data["phi"], data["theta"], data["psi"])
    pose = rr.Transform3D.columns(translation=pos, quaternion=quat)
    rec.send_columns(f"{p}world/vehicle", indexes=index, columns=pose)
    n = len(t)
    ref_points = rr.Points3D.columns(positions=ref, colors=np.tile(COLORS["reference"], (n, 1)), radii=[0.03] * n)
    rec.send_columns(f"{p}world/reference", indexes=index, columns=ref_points)
    estimate = "x_est" in data
    for axis, col, ref_col in AXES:
        series(f"position/{axis}/truth", data[col])
        series(f"position/{axis}/reference", data[ref_col])
        if estimate:
            series(f"position/{axis}/estimate", data[f"{col}_est"])
    for angle, col, sp_col in ANGLES:
        series(f"attitude/{angle}/truth", data[col])
        series(f"attitude/{angle}/setpoint", data[sp_col])
        if estimate:
            series(f"attitude/{angle}/estimate", data[f"{col}_est"])
    for i in range(1, 5):
        series(f"motors/omega{i}", data[f"omega{i}"])
    series("thrust/u1", data["u1"])
    if estimate:
        est_pos = np.stack([data["x_est"], data["y_est"], data["z_est"]], axis=1)
        est_points = rr.Points3D.columns(positions=est_pos, colors=np.tile(COLORS["estimate"], (n, 1)))
        rec.send_columns(f"{p}world/estimate", indexes=index, columns=est_points)
        series("estimate_error/position_m", np.sqrt(((est_pos - pos) ** 2).sum(axis=1)))


#: What :class:`LiveView` keeps of a sample, named as the per-step log's columns.
LIVE_COLUMNS: tuple[str, ...] = (
    "t",
    "x",
    "y",
    "z",
    "phi",
    "theta",
    "psi",
    "x_d",
    "y_d",
    "z_d",
    "psi_d",
    "phi_d",
    "theta_d",
)
LIVE_COLUMNS += ("omega1", "omega2", "omega3", "omega4", "u1")
LIVE_ESTIMATE = ("x_est", "y_est", "z_est", "phi_est", "theta_est", "psi_est")


class LiveView:
    """A flight as it happens: :meth:`step` once per control step.

    It keeps a sample every :attr:`PERIOD_US` of simulated time (a tuple appended) and sends them
    :attr:`FLUSH_SAMPLES` at a time (one ``send_columns`` per entity, and the path so far), so the
    control loop pays a few microseconds a step on average.
    """

    PERIOD_US = 40_000  # 25 Hz of simulated time
    FLUSH_SAMPLES = 12  # about every 0.5 s of simulated time
    PATH_POINTS = 3000  # the path shown: its last 2 minutes

    def __init__(
        self,
        rec: rerun.RecordingStream,
        prefix: str = "",
        arm_m: float = 0.2,
        estimate: bool = False,
        rotors: Any = None,
    ) -> None:
        self.rr = rerun_module()
        self.rec = rec
        self.prefix = prefix
        self.p = _prefix(prefix)
        self.estimate = estimate
        self.columns = LIVE_COLUMNS + (LIVE_ESTIMATE if estimate else ())
        self._next_us = -1
        self._rows: list[tuple[float, ...]] = []
        self._path: list[tuple[float, float, float]] = []
        self._ref_path: list[tuple[float, float, float]] = []
        self.samples = 0
        setup(rec, prefix, arm_m, estimate, rotors)

    def step(self, time_us: int, flown: Any, ref: Any, out: Any, truth: Any | None = None) -> None:
        """``flown``: the state (a VehicleState) the vehicle flew on; ``truth``: the true state, when known.

        A view made with ``estimate`` shows ``flown`` as the estimate against ``truth`` (which it then needs).
        """
        if time_us < self._next_us or ref is None or out is None:
            return
        self._next_us = time_us + self.PERIOD_US
        shown = truth if truth is not None else flown
        c = out.command
        row: tuple[float, ...] = (time_us * 1e-6, *shown[1:7], ref.north_m, ref.east_m, ref.down_m, ref.yaw_rad)
        row += (out.phi_d_rad, out.theta_d_rad, c.omega_1_rad_s, c.omega_2_rad_s, c.omega_3_rad_s, c.omega_4_rad_s)
        row += (out.u1_n,)
        if self.estimate:
            row += tuple(flown[1:7])
        self._rows.append(row)
        self._path.append((shown[1], shown[2], shown[3]))
        self._ref_path.append((ref.north_m, ref.east_m, ref.down_m))
        self.samples += 1
        if len(self._rows) >= self.FLUSH_SAMPLES:
            self.flush()

    def flush(self) -> None:
        """Send the samples kept so far, and the path."""
        if not self._rows:
            return
        table = np.array(self._rows, dtype=np.float64)
        self._rows.clear()
        send_samples(self.rec, {name: table[:, i] for i, name in enumerate(self.columns)}, self.prefix)
        rr, p = self.rr, self.p
        self.rec.set_time(TIMELINE, duration=float(table[-1, 0]))
        del self._path[: -self.PATH_POINTS]
        del self._ref_path[: -self.PATH_POINTS]
        self.rec.log(f"{p}world/path", rr.LineStrips3D([self._path], colors=[COLORS["truth"]], radii=0.005))
        strip = rr.LineStrips3D([self._ref_path], colors=[COLORS["reference"]], radii=0.004)
        self.rec.log(f"{p}world/reference_path", strip)

    def close(self) -> None:
        self.flush()
        self.rec.flush()


class ViewService:
    """The live view as a service of the autopilot process (``--view`` / ``--rrd FILE``): a sample per state."""

    def __init__(self, view: LiveView, vehicle: Any) -> None:
        self.view = view
        self.vehicle = vehicle

    def sockets(self) -> list[Any]:
        return []

    def on_readable(self, sock: Any, now_s: float) -> None:  # pragma: no cover - it has no socket
        pass

    def tick(self, now_s: float, measured: Any) -> None:
        if measured is not None:
            v = self.vehicle
            self.view.step(measured.time_us, measured, v.last_reference, v.last_output)

    def farewell(self, reason: str) -> None:
        pass

    def close(self) -> None:
        self.view.close()


def spawn_viewer() -> None:
    """Start a Rerun viewer for recordings to connect to (``connect=True`` of :func:`open_recording`)."""
    rerun_module().spawn(connect=False)

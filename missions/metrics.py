"""Metrics of a run, computed from its table (missions.runner.COLUMNS), typed in memory, JSON at the edge.

:func:`compute_metrics` returns a :class:`RunMetrics` (frozen dataclasses); :func:`metrics_document` is the one
function that turns it into metrics.json's document (its keys and their order are the file format).

The metrics both engines of a sweep compute (:class:`CoreMetrics`: tracking error, settling time, clipped
fraction, DSC lag) are formed by one function, :func:`core_metrics`, from sums, maxima and counts over the
run's steps: the scalar path reduces its table to them here (:func:`table_reductions`), the batch engine
(missions.sweep.batch) keeps them running step by step, and both hand them to the same formulas.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from dscquad.types import RunOutcome
from missions.judge.criteria import effort_fraction
from missions.judge.oscillation import SIGNALS, OscillationSettings, detect_oscillation

if TYPE_CHECKING:
    from missions.record import RunRecord

#: Metrics window starts here (the paper's transient ends within 3 s).
WINDOW_START_S = 3.0
#: Horizontal settling band (issue 2: 0.05 m).
SETTLE_BAND_M = 0.05

#: A number of metrics.json: None where it is not finite (or not measured).
Number = float | None
#: (x, y, z) sums or maxima: a sequence of numbers or a (3,) array.
Triple = Sequence[float | np.floating] | np.ndarray
#: metrics.json's document, or a part of it (:func:`metrics_document`): JSON, read back by key.
Document = dict[str, Any]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)


def _f(x: float | np.floating | np.integer) -> Number:
    v = float(x)
    return v if math.isfinite(v) else None


# -- the typed metrics ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axes:
    """One number per position axis (NED, m)."""

    x: Number
    y: Number
    z: Number

    def document(self) -> Document:
        return {"x": self.x, "y": self.y, "z": self.z}


@dataclass(frozen=True)
class Tracking:
    """The tracking error over the metrics window [WINDOW_START_S, end]."""

    rms_error_m: Axes
    max_error_m: Axes
    mean_abs_error_m: Axes
    max_yaw_error_deg: Number


@dataclass(frozen=True)
class Tilt:
    """One number per tilt angle of the DSC cascade (theta, phi)."""

    theta: Number
    phi: Number

    def document(self) -> Document:
        return {"theta": self.theta, "phi": self.phi}


@dataclass(frozen=True)
class CoreMetrics:
    """What both engines of a sweep compute (:func:`core_metrics`); ``tracking`` None: no step in the window."""

    tracking: Tracking | None
    settle_time_xy_s: Number
    clipped_fraction: Number
    dsc_lag_rms_rad: Tilt


@dataclass(frozen=True)
class ControlPeak:
    """The largest |u| a run demanded (``value``, eq. 5, 12) and applied (eq. 1 of the motor speeds), and eq. 1's
    bounds."""

    value: Number
    applied: Number
    limit_low: float
    limit_high: float
    unit: str


@dataclass(frozen=True)
class Oscillation:
    """The limit-cycle detector's answer (missions.judge); frequency, signal and amplitude only with a cycle."""

    detected: bool
    frequency_hz: Number
    signal: str | None
    motor_amplitude_rad_s: Number
    motor_highpass_rms_rad_s: Number
    text: str


@dataclass(frozen=True)
class JudgeMeasures:
    """The judge's table-only measures (docs/judging.md): the motor commands' effort and the limit cycle."""

    effort_fraction: Number
    oscillation: Oscillation


@dataclass(frozen=True)
class ErrorStat:
    rms: Number
    max: Number


@dataclass(frozen=True)
class EstimationError:
    """Sensor level: the estimate against the truth over the metrics window (:func:`estimation_error`)."""

    position_m: ErrorStat
    velocity_m_s: ErrorStat
    attitude_deg: ErrorStat
    per_axis_rms: tuple[tuple[str, Number], ...]
    """(x, y, z, vx, vy, vz): the RMS of each estimated state's error."""
    aiding_lost_s: Number


@dataclass(frozen=True)
class TableMetrics:
    """What only a run's per-step table gives (the scalar path)."""

    max_abs_u: tuple[tuple[str, ControlPeak], ...]
    """(u1, u2, u3, u4)."""
    clipped_allocation: Number
    clipped_motors: Number
    judge: JudgeMeasures
    estimated: bool
    """The run has estimate columns (sensor level)."""
    estimation_error: EstimationError | None
    """None at sensor level: no step in the metrics window."""
    dsc_smoothing_ratio: Tilt


@dataclass(frozen=True)
class RunMetrics:
    """A run's metrics (:func:`compute_metrics`); ``core`` and ``table`` None when the run logged no step."""

    scenario: str
    outcome: RunOutcome
    detail: str
    steps: int
    planned_steps: int
    dt_s: float
    window_s: tuple[float, float]
    extra: Mapping[str, object] = field(default_factory=dict)
    """The record's extra entries (e.g. controller_timing), written beside the header."""
    core: CoreMetrics | None = None
    table: TableMetrics | None = None


# -- one copy of the formulas --------------------------------------------------------------------------------------


def settle_after(last_outside: int, steps: int, time_s: Callable[[int], float]) -> Number:
    """The settling time: the time of the step after the last one outside the band (``-1``: none was, the first
    step's time), None if that last step is the run's last; ``time_s(k)`` is step k's time."""
    if last_outside < 0:
        return time_s(0) if steps else None
    return time_s(last_outside + 1) if last_outside + 1 < steps else None


def settle_time(t: np.ndarray, ex: np.ndarray, ey: np.ndarray, band: float = SETTLE_BAND_M) -> float | None:
    """First time after which |e_X| and |e_Y| both stay under ``band``; None if never."""
    outside = np.flatnonzero((np.abs(ex) >= band) | (np.abs(ey) >= band))
    return settle_after(int(outside[-1]) if outside.size else -1, int(t.size), lambda k: float(t[k]))


def _rms(sum_sq: float | np.floating, n: int) -> Number:
    return _f(np.sqrt(sum_sq / n))


@dataclass(frozen=True)
class Reductions:
    """Sums, maxima and counts over a run's ``steps`` logged steps, from which :func:`core_metrics` forms the
    metrics; the error entries are (x, y, z), over the ``window_steps`` steps in the metrics window."""

    steps: int
    window_steps: int
    sum_sq_error: Triple
    sum_abs_error: Triple
    max_abs_error: Triple
    max_abs_yaw_error_rad: float | np.floating
    last_outside: int
    """The last step with |e_X| or |e_Y| at the settling band or beyond; -1: none."""
    clipped_steps: int
    sum_sq_lag: tuple[float | np.floating, float | np.floating]
    """(theta, phi): the sums of (tilt_d - tilt_bar)^2 over every step."""


def core_metrics(r: Reductions, time_s: Callable[[int], float]) -> CoreMetrics | None:
    """The metrics both engines compute, from a run's reductions; None if the run logged no step."""
    if not r.steps:
        return None
    tracking = None
    n = r.window_steps
    if n > 0:

        def axes(values: Triple, scale: Callable[[float | np.floating], Number]) -> Axes:
            return Axes(scale(values[0]), scale(values[1]), scale(values[2]))

        tracking = Tracking(
            rms_error_m=axes(r.sum_sq_error, lambda s: _rms(s, n)),
            max_error_m=axes(r.max_abs_error, _f),
            mean_abs_error_m=axes(r.sum_abs_error, lambda s: _f(s / n)),
            max_yaw_error_deg=_f(np.degrees(r.max_abs_yaw_error_rad)),
        )
    lag_theta, lag_phi = r.sum_sq_lag
    return CoreMetrics(
        tracking=tracking,
        settle_time_xy_s=settle_after(r.last_outside, r.steps, time_s),
        clipped_fraction=_f(r.clipped_steps / r.steps),
        dsc_lag_rms_rad=Tilt(_rms(lag_theta, r.steps), _rms(lag_phi, r.steps)),
    )


def table_reductions(record: RunRecord, window: np.ndarray) -> Reductions:
    """A run's table reduced to what :func:`core_metrics` needs (numpy's sums, as np.mean takes them)."""
    col = record.column
    errors = [col(a) - col(f"{a}_d") for a in ("x", "y", "z")]
    band = (np.abs(errors[0]) >= SETTLE_BAND_M) | (np.abs(errors[1]) >= SETTLE_BAND_M)
    outside = np.flatnonzero(band)
    n = int(np.count_nonzero(window))
    # A step is clipped when either the allocation (controller) or the motors (plant) had to saturate.
    clipped = (col("clipped") > 0.5) | (col("alloc_clipped") > 0.5)
    zero = np.float64(0.0)
    return Reductions(
        steps=int(record.table.shape[0]),
        window_steps=n,
        sum_sq_error=[np.sum(e[window] ** 2) for e in errors] if n else [zero] * 3,
        sum_abs_error=[np.sum(np.abs(e[window])) for e in errors] if n else [zero] * 3,
        max_abs_error=[np.max(np.abs(e[window])) for e in errors] if n else [zero] * 3,
        max_abs_yaw_error_rad=np.max(np.abs(wrap_angle(col("psi") - col("psi_d"))[window])) if n else zero,
        last_outside=int(outside[-1]) if outside.size else -1,
        clipped_steps=int(np.count_nonzero(clipped)),
        sum_sq_lag=(np.sum((col("theta_d") - col("theta_bar")) ** 2), np.sum((col("phi_d") - col("phi_bar")) ** 2)),
    )


# -- the scalar path -----------------------------------------------------------------------------------------------


def compute_metrics(record: RunRecord) -> RunMetrics:
    sc = record.scenario
    head = RunMetrics(
        scenario=sc.name,
        outcome=record.outcome,
        detail=record.detail,
        steps=int(record.table.shape[0]),
        planned_steps=sc.steps,
        dt_s=sc.run.dt_s,
        window_s=(WINDOW_START_S, sc.run.duration_s),
        extra=dict(record.extra),
    )
    if record.table.shape[0] == 0:
        return head
    col = record.column
    t = col("t")
    w = t >= WINDOW_START_S - 1e-9
    core = core_metrics(table_reductions(record, w), lambda k: float(t[k]))
    p = sc.plant
    kf, km, wmin, wmax = p.k_f_n_s2, p.k_m_nm_s2, p.omega_min_rad_s, p.omega_max_rad_s
    limits = {  # eq. 1
        "u1": (4 * kf * wmin**2, 4 * kf * wmax**2),
        "u2": (-kf * wmax**2, kf * wmax**2),
        "u3": (-kf * wmax**2, kf * wmax**2),
        "u4": (-2 * km * wmax**2, 2 * km * wmax**2),
    }
    peaks = tuple(
        (
            k,
            ControlPeak(
                value=_f(np.max(np.abs(col(k)))),  # what the cascade demanded (eq. 5, 12)
                applied=_f(np.max(np.abs(col(f"{k}_applied")))),  # eq. 1 of the speeds the motors ran at
                limit_low=lo,
                limit_high=hi,
                unit="N m" if k == "u4" else "N",
            ),
        )
        for k, (lo, hi) in limits.items()
    )
    plant, alloc = col("clipped") > 0.5, col("alloc_clipped") > 0.5
    estimated = record.has("x_est")
    # Fig. 5's point: the DSC filter output changes far less step to step than its input.
    d_bar = np.std(np.diff(col("theta_bar"))), np.std(np.diff(col("phi_bar")))
    d_d = np.std(np.diff(col("theta_d"))), np.std(np.diff(col("phi_d")))
    table = TableMetrics(
        max_abs_u=peaks,
        clipped_allocation=_f(np.mean(alloc)),
        clipped_motors=_f(np.mean(plant)),
        judge=judge_measures(t, col),
        estimated=estimated,
        estimation_error=estimation_error(record, w) if estimated else None,
        dsc_smoothing_ratio=Tilt(
            _f(d_d[0] / d_bar[0]) if d_bar[0] > 0 else None,
            _f(d_d[1] / d_bar[1]) if d_bar[1] > 0 else None,
        ),
    )
    return dataclasses.replace(head, core=core, table=table)


def judge_measures(t: np.ndarray, col: Callable[[str], np.ndarray]) -> JudgeMeasures:
    """The judge's table-only measures (missions.judge, docs/judging.md): the motor commands' effort and the
    limit-cycle detector's answer (what a sweep's row needs to judge every criterion)."""
    settings = OscillationSettings()
    osc = detect_oscillation(t, {n: col(n) for n in SIGNALS}, settings)
    motors = [s for s in osc.signals if s.signal.startswith("omega")]
    top = max(motors, key=lambda s: s.amplitude if math.isfinite(s.amplitude) else -1.0) if motors else None
    # A cycle's frequency, signal and amplitude exist only when there is a cycle: without one, the "dominant" bin
    # is the floor of numerical noise, which any rounding of the run (the float32 wire of two processes) moves.
    cycle = osc.detected
    return JudgeMeasures(
        effort_fraction=_f(effort_fraction(t, [col(f"omega{i}") for i in range(1, 5)], settings)),
        oscillation=Oscillation(
            detected=osc.detected,
            frequency_hz=_f(osc.frequency_hz) if cycle else None,
            signal=osc.dominant.signal if cycle and osc.dominant is not None else None,
            motor_amplitude_rad_s=_f(top.amplitude) if cycle and top is not None else None,
            motor_highpass_rms_rad_s=_f(top.highpass_rms) if top is not None else None,
            text=osc.text(),
        ),
    )


def _attitude_error_rad(record: RunRecord) -> np.ndarray:
    """The angle of the rotation between the estimated and the true attitude, per step (Z-Y-X Euler in, rad out)."""

    def quats(suffix: str) -> np.ndarray:
        r, p, y = (record.column(f"{a}{suffix}") / 2.0 for a in ("phi", "theta", "psi"))
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        w, x = cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy
        return np.stack((w, x, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy))

    dot = np.abs(np.sum(quats("") * quats("_est"), axis=0))
    return np.asarray(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def estimation_error(record: RunRecord, window: np.ndarray) -> EstimationError | None:
    """Sensor level: the estimate the controller flew on against the truth, RMS and max over the metrics window
    (None: no step in it).

    Position and velocity errors are the norms of the 3-vectors; the attitude
    error is the angle of the rotation from the true to the estimated attitude.
    ``aiding_lost_s``: how long the estimator had no position fix fused (a GPS outage).
    """
    col = record.column
    if not window.any():
        return None

    def norm(names: tuple[str, str, str]) -> np.ndarray:
        return np.asarray(np.sqrt(sum((col(f"{n}_est") - col(n)) ** 2 for n in names)))

    def stat(err: np.ndarray, scale: float) -> ErrorStat:
        e = err[window] * scale
        return ErrorStat(_f(np.sqrt(np.mean(e**2))), _f(np.max(e)))

    return EstimationError(
        position_m=stat(norm(("x", "y", "z")), 1.0),
        velocity_m_s=stat(norm(("vx", "vy", "vz")), 1.0),
        attitude_deg=stat(_attitude_error_rad(record), 180.0 / math.pi),
        per_axis_rms=tuple(
            (n, _f(np.sqrt(np.mean((col(f"{n}_est") - col(n))[window] ** 2))))
            for n in ("x", "y", "z", "vx", "vy", "vz")
        ),
        aiding_lost_s=_f(np.sum(col("aiding_lost") > 0.5) * record.scenario.run.dt_s),
    )


# -- the edge: metrics.json ----------------------------------------------------------------------------------------


def _oscillation_document(o: Oscillation) -> Document:
    return {
        "detected": o.detected,
        "frequency_hz": o.frequency_hz,
        "signal": o.signal,
        "motor_amplitude_rad_s": o.motor_amplitude_rad_s,
        "motor_highpass_rms_rad_s": o.motor_highpass_rms_rad_s,
        "text": o.text,
    }


def _estimation_document(e: EstimationError | None) -> Document:
    if e is None:
        return {}
    stats = (("position_m", e.position_m), ("velocity_m_s", e.velocity_m_s), ("attitude_deg", e.attitude_deg))
    out: Document = {k: {"rms": s.rms, "max": s.max} for k, s in stats}
    out["per_axis_rms"] = dict(e.per_axis_rms)
    out["aiding_lost_s"] = e.aiding_lost_s
    return out


def _peak_document(p: ControlPeak) -> Document:
    return {"value": p.value, "applied": p.applied, "limit_low": p.limit_low, "limit_high": p.limit_high,
            "unit": p.unit}  # fmt: skip


def metrics_document(m: RunMetrics) -> Document:
    """metrics.json's document (its keys in the file's order): the one serialisation of :class:`RunMetrics`."""
    out: Document = {
        "scenario": m.scenario,
        "outcome": m.outcome.value,
        "detail": m.detail,
        "steps": m.steps,
        "planned_steps": m.planned_steps,
        "dt_s": m.dt_s,
        "window_s": list(m.window_s),
    }
    out.update(m.extra)
    core, table = m.core, m.table
    if core is None or table is None:
        return out
    if core.tracking is not None:
        tr = core.tracking
        out["rms_error_m"] = tr.rms_error_m.document()
        out["max_error_m"] = tr.max_error_m.document()
        out["mean_abs_error_m"] = tr.mean_abs_error_m.document()
        out["max_yaw_error_deg"] = tr.max_yaw_error_deg
    out["settle_time_xy_s"] = core.settle_time_xy_s
    out["max_abs_u"] = {k: _peak_document(p) for k, p in table.max_abs_u}
    out["clipped_fraction"] = core.clipped_fraction
    out["clipped_fraction_by_side"] = {"allocation": table.clipped_allocation, "motors": table.clipped_motors}
    out["effort_fraction"] = table.judge.effort_fraction
    out["oscillation"] = _oscillation_document(table.judge.oscillation)
    if table.estimated:
        out["estimation_error"] = _estimation_document(table.estimation_error)
    out["dsc_lag_rms_rad"] = core.dsc_lag_rms_rad.document()
    out["dsc_smoothing_ratio"] = table.dsc_smoothing_ratio.document()
    return out


__all__ = [
    "SETTLE_BAND_M",
    "WINDOW_START_S",
    "Axes",
    "ControlPeak",
    "CoreMetrics",
    "ErrorStat",
    "EstimationError",
    "JudgeMeasures",
    "Oscillation",
    "Reductions",
    "RunMetrics",
    "TableMetrics",
    "Tilt",
    "Tracking",
    "compute_metrics",
    "core_metrics",
    "estimation_error",
    "judge_measures",
    "metrics_document",
    "settle_after",
    "settle_time",
    "table_reductions",
    "wrap_angle",
]

"""The batch engine of a sweep: runs that can share a batch fly together, one numpy array per quantity.

A batch is :class:`sitl.batch.BatchSimulator` (N plants, wind, sensor noise)
driven by :class:`autopilot.control.dsc_batch.DscBatchController` (N copies of
the cascade), in the loop of :func:`missions.runner.run_in_process`: observe,
reference, control, advance.  Both twins give the scalar cores' bits, so a run
flies exactly as it does on the scalar path; the sums, maxima and counts the
metrics are formed from (:class:`missions.metrics.Reductions`) are kept online,
step by step, without storing the series, and :func:`missions.metrics.core_metrics`
(the scalar path's formulas) turns them into the metrics:

* max, RMS and mean |e| per axis and the max yaw error over [3 s, end]: running
  maxima and sums (the sums are added in time order where numpy adds pairwise,
  so RMS and mean may differ from the scalar path's in the last bits);
* the settling time (the first time after which |e_X| and |e_Y| stay in the
  band): the last step outside the band;
* the clipped fraction: a count; the DSC lag: running sums of squares;
* the ``[criteria] diverged_error_m`` runaway: the first step after 3 s beyond it;
* the stored trajectory: every ``trace_every``-th step.

Runs share a batch when they share the step, the duration, the start time, the
trace rate and the reference (:func:`batch_key`): every run of one sweep does.
The twin flies only what it models, declared field by field of
:class:`missions.scenario.Scenario`: :data:`MODELLED_FIELDS` at any value,
:data:`NOT_MODELLED` only at the value the twin flies (the DSC cascade, state
level, ideal motors, no disturbance, no battery); anything else, and any field
declared neither way, flies on the scalar path, and :func:`batch_refusal` names
the fields.  A vehicle whose run ends early (the model diverges, or the scalar
code would raise) leaves the batch at that step with the row the scalar path
gives; the others go on.
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from autopilot.control.dsc_batch import BatchControlOutput, DscBatchController
from autopilot.references import HoldReference, PaperTrajectory
from autopilot.waypoint_reference import WaypointTrajectory
from dscquad.types import Reference, RunOutcome
from missions.metrics import SETTLE_BAND_M, WINDOW_START_S, Reductions, core_metrics
from missions.scenario import Scenario
from missions.sweep.rows import RunResult, failed_row, make_row, make_trace
from missions.sweep.spec import RunTask
from sitl.batch import BatchMotorInputs, BatchSimulator
from sitl.model import ModelDiverged

#: Vehicles per batch at most: 2048 keeps a step's working set (~150 arrays of N floats) inside a 4 MB L2
#: cache while the per-call overhead of numpy is a few per cent (benchmarks/sweep.py measures it).
MAX_BATCH = 2048
#: References the batch samples once per step for all its vehicles: pure functions of time.
PURE_REFERENCES = (PaperTrajectory, HoldReference, WaypointTrajectory)


#: Scenario fields the batch twin flies at any value: the step, the duration and the start time ([scenario],
#: ``initial``), the reference (checked pure below), the nominal model and its uncertainty (the plant), the DSC
#: gains, the wind and the state-level noise.  ``source`` and ``raw`` are where it came from, not what it flies.
MODELLED_FIELDS = frozenset(
    {"run", "reference_kind", "reference", "initial", "plant_uncertainty", "nominal", "gains", "wind", "noise"}
    | {"source", "raw"}
)


def _not_modelled(sc: Scenario) -> list[str]:
    """The fields whose value the twin does not fly, by name (empty: it flies this scenario as the scalar path)."""
    return [f"{name} ({why})" for name, (flies, why) in NOT_MODELLED.items() if not flies(sc)]


#: Scenario fields the batch twin models only at one value, with the test of that value and why: any other
#: value flies on the scalar path (a field the twin does not model must not silently fly the ideal plant).
NOT_MODELLED: dict[str, tuple[Callable[[Scenario], bool], str]] = {
    "controller": (lambda sc: sc.controller.is_dsc, "the batch twin is the DSC cascade's"),
    "sensors": (lambda sc: not sc.sensors.hil, "the twin flies on the 12 states, not at sensor level"),
    "estimator": (lambda sc: not sc.sensors.hil, "only flown at sensor level"),
    "actuators": (lambda sc: sc.actuators.ideal, "the twin's motors are the paper's ideal ones"),
    "disturbance": (lambda sc: not sc.disturbance.active, "no turbulence, payload step or weak motor in the twin"),
    "battery": (lambda sc: not sc.battery.enabled, "the twin draws no battery"),
}

#: Scenario fields declared neither way: a new field lands here and every run flies on the scalar path, naming it,
#: until it is declared (tests/test_batch.py fails meanwhile).
UNDECLARED_FIELDS = frozenset(f.name for f in fields(Scenario)) - MODELLED_FIELDS - NOT_MODELLED.keys()

#: Inside the modelled fields that the twin flies as a whole (the plant, its uncertainty, the wind, the noise and
#: the DSC gains), the members it models, written out by name: a member added to one of these dataclasses (a new
#: plant term, say) is not modelled by the twin until it says so here, and every run names it meanwhile.
#: ``nominal.airframe`` is checked by value in :func:`batch_refusal` (the paper's '+' only).
MODELLED_MEMBERS: dict[str, frozenset[str]] = {
    "nominal": frozenset(
        {"mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "k_f_n_s2", "k_m_nm_s2", "c_t_n_s_m", "c_r_nm_s2"}
        | {"arm_m", "rotor_inertia_kg_m2", "omega_min_rad_s", "omega_max_rad_s", "g_m_s2", "airframe"}
    ),
    "plant_uncertainty": frozenset({"mass_scale", "inertia_scale"}),
    "wind": frozenset({"kind", "north_m_s", "east_m_s", "down_m_s", "onset_s", "gust_duration_s"}),
    "noise": frozenset(
        {"enabled", "seed", "north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad"}
        | {"v_north_m_s", "v_east_m_s", "v_down_m_s", "omega_x_rad_s", "omega_y_rad_s", "omega_z_rad_s"}
    ),
    "gains": frozenset({"x", "y", "z", "roll", "pitch", "yaw", "tau_theta_s", "tau_phi_s", "max_tilt_rad"}),
}


def undeclared_members(field_types: Mapping[str, Any]) -> frozenset[str]:
    """``field.member`` names inside the modelled fields (their dataclasses in ``field_types``, by Scenario field
    name) that :data:`MODELLED_MEMBERS` does not declare."""
    return frozenset(
        f"{name}.{f.name}" for name, known in MODELLED_MEMBERS.items() for f in fields(field_types[name])
        if f.name not in known
    )


#: The undeclared members of today's Scenario (empty: tests/test_laws.py fails otherwise).
UNDECLARED_MEMBERS = undeclared_members(typing.get_type_hints(Scenario))


def batch_refusal(task: RunTask) -> str | None:
    """Why this run cannot fly in a batch, naming the scenario fields (None: it can)."""
    sc = task.scenario
    why = [f"{name} (not declared to the batch twin)" for name in sorted(UNDECLARED_FIELDS | UNDECLARED_MEMBERS)]
    why += _not_modelled(sc)
    if not isinstance(sc.reference, PURE_REFERENCES):
        why.append(f"reference ({type(sc.reference).__name__} is not known to be a pure function of time)")
    if not sc.nominal.airframe.is_paper:
        why.append("nominal.airframe (the twin's eq. 1 is the paper's '+', dscquad/airframe.py)")
    return "the batch twin does not model: " + "; ".join(why) if why else None


def batch_key(task: RunTask) -> tuple[Any, ...] | None:
    """What runs must share to fly in one batch; None if this run cannot fly in a batch (:func:`batch_refusal`)."""
    if batch_refusal(task) is not None:
        return None
    sc = task.scenario
    return (sc.run.dt_s, sc.steps, sc.initial.to_state().time_us, task.trace_every)


@dataclass
class Group:
    """Tasks (by index into the chunk) that can fly in one batch; ``key`` None: one by one, scalar."""

    key: tuple[Any, ...] | None
    reference: Any
    indices: list[int] = field(default_factory=list)


def group_tasks(tasks: Sequence[RunTask]) -> list[Group]:
    """The tasks in batches of at most MAX_BATCH that share a key and a reference, in first-seen order."""
    groups: list[Group] = []
    open_: list[Group] = []
    for i, task in enumerate(tasks):
        key = batch_key(task)
        if key is None:
            groups.append(Group(None, None, [i]))
            continue
        ref = task.scenario.reference
        g = next((g for g in open_ if g.key == key and (g.reference is ref or g.reference == ref)), None)
        if g is None or len(g.indices) >= MAX_BATCH:
            if g is not None:
                open_.remove(g)
            g = Group(key, ref)
            groups.append(g)
            open_.append(g)
        g.indices.append(i)
    return groups


class _Metrics:
    """The metrics' reductions online: running maxima, sums and counts per vehicle, (k, N) arrays."""

    def __init__(self, tasks: Sequence[RunTask], steps: int, window_step: int) -> None:
        n = len(tasks)
        self.window_step = window_step
        self.max_abs = np.zeros((3, n))
        self.sum_abs = np.zeros((3, n))
        self.sum_sq = np.zeros((3, n))
        self.max_yaw = np.zeros(n)
        self.clipped = np.zeros(n, dtype=np.int64)
        self.sum_lag = np.zeros((2, n))  # (phi, theta), as the controller stacks them
        self.last_outside = np.full(n, -1, dtype=np.int64)
        self.bound = np.array([t.criteria.diverged_error_m for t in tasks], dtype=float)
        self.runaway = np.zeros(n, dtype=bool)
        self.runaway_step = np.zeros(n, dtype=np.int64)
        self.runaway_err = np.zeros(n)
        self.every = tasks[0].trace_every
        samples = (steps + self.every - 1) // self.every if self.every > 0 else 0
        self.trace = np.empty((samples, 6, n))

    def add(
        self,
        k: int,
        x: np.ndarray,
        ref: Reference,
        out_tilt_d: np.ndarray,
        out_tilt_bar: np.ndarray,
        clipped: np.ndarray,
    ) -> None:
        """Row k of every vehicle: the truth ``x`` (12, N) at the step start and what the step did."""
        with np.errstate(all="ignore"):  # a vehicle may be NaN until the next sanity check ends its run
            self._add(k, x, ref, out_tilt_d, out_tilt_bar, clipped)

    def _add(
        self,
        k: int,
        x: np.ndarray,
        ref: Reference,
        out_tilt_d: np.ndarray,
        out_tilt_bar: np.ndarray,
        clipped: np.ndarray,
    ) -> None:
        e = x[0:3] - np.array([[ref.north_m], [ref.east_m], [ref.down_m]])
        ae = np.abs(e)
        outside = ae[0] >= SETTLE_BAND_M
        outside |= ae[1] >= SETTLE_BAND_M
        np.copyto(self.last_outside, k, where=outside)
        if k >= self.window_step:
            np.maximum(self.max_abs, ae, out=self.max_abs)  # np.maximum keeps a NaN, as np.max does
            self.sum_abs += ae
            self.sum_sq += ae * ae
            yaw = x[5] - ref.yaw_rad  # missions.metrics.wrap_angle(psi - psi_d)
            yaw += np.pi
            np.mod(yaw, 2.0 * np.pi, out=yaw)
            yaw -= np.pi
            np.maximum(self.max_yaw, np.abs(yaw), out=self.max_yaw)
            if not self.runaway.all():
                worst = ae.max(axis=0)
                new = ~(worst <= self.bound)
                new &= ~self.runaway
                if new.any():
                    self.runaway |= new
                    self.runaway_step[new] = k
                    self.runaway_err[new] = worst[new]
        self.clipped += clipped
        lag = out_tilt_d - out_tilt_bar
        lag *= lag
        self.sum_lag += lag
        if self.every > 0 and k % self.every == 0:
            row = self.trace[k // self.every]
            row[0:3] = x[0:3]
            row[3:6] = e

    def keep(self, mask: np.ndarray) -> None:
        for name in ("max_yaw", "clipped", "last_outside", "bound", "runaway", "runaway_step", "runaway_err"):
            setattr(self, name, getattr(self, name)[mask])
        for name in ("max_abs", "sum_abs", "sum_sq", "sum_lag"):
            setattr(self, name, getattr(self, name)[:, mask])
        self.trace = self.trace[:, :, mask]

    def result(
        self,
        j: int,
        task: RunTask,
        outcome: RunOutcome,
        detail: str,
        rows: int,
        t0_us: int,
        dt_us: int,
    ) -> RunResult:
        """Vehicle j's row and trace after ``rows`` logged steps, as run_one builds them from the table."""
        n_win = max(rows - self.window_step, 0)
        reductions = Reductions(
            steps=rows,
            window_steps=n_win,
            sum_sq_error=self.sum_sq[:, j],
            sum_abs_error=self.sum_abs[:, j],
            max_abs_error=self.max_abs[:, j],
            max_abs_yaw_error_rad=self.max_yaw[j],
            last_outside=int(self.last_outside[j]),
            clipped_steps=int(self.clipped[j]),
            sum_sq_lag=(self.sum_lag[1, j], self.sum_lag[0, j]),  # (theta, phi) of the controller's (phi, theta)
        )
        core = core_metrics(reductions, lambda k: (t0_us + k * dt_us) * 1e-6)
        runaway = None
        if self.runaway[j]:
            runaway = ((t0_us + int(self.runaway_step[j]) * dt_us) * 1e-6, float(self.runaway_err[j]))
        last_time_s = (t0_us + (rows - 1) * dt_us) * 1e-6 if rows else 0.0
        row = make_row(task, outcome, detail, core, None, rows, last_time_s, runaway)
        trace = None
        if self.every > 0 and rows:
            n = (rows + self.every - 1) // self.every
            tr = self.trace[:n, :, j]
            series = {name: tr[:, i].tolist() for i, name in enumerate(("x", "y", "z", "ex", "ey", "ez"))}
            trace = make_trace(task, t0_us * 1e-6, series)
        return row, trace


def _window_step(t0_us: int, dt_us: int, steps: int) -> int:
    """The first step whose time is in the metrics window (the scalar test: t >= WINDOW_START_S - 1e-9)."""
    for k in range(steps + 1):
        if (t0_us + k * dt_us) * 1e-6 >= WINDOW_START_S - 1e-9:
            return k
    return steps + 1


def run_batch(tasks: Sequence[RunTask]) -> list[RunResult]:
    """Fly ``tasks`` (one batch: the same :func:`batch_key` and reference) together; their rows, in order."""
    if not tasks:
        return []
    first = tasks[0].scenario
    scs = [t.scenario for t in tasks]
    sim = BatchSimulator(
        [sc.plant for sc in scs],
        first.run.dt_s,
        [sc.initial.to_state() for sc in scs],
        [sc.wind for sc in scs],
        [sc.noise for sc in scs],
    )
    ctrl = DscBatchController([sc.nominal for sc in scs], [sc.gains for sc in scs])
    reference = first.reference
    steps = first.steps
    t0_us, dt_us = sim.time_us, sim.dt_us
    metrics = _Metrics(tasks, steps, _window_step(t0_us, dt_us, steps))
    ids = np.arange(len(tasks))  # the task of each vehicle still flying
    results: list[RunResult | None] = [None] * len(tasks)

    def finish(j: int, outcome: RunOutcome, detail: str, rows: int) -> None:
        i = int(ids[j])
        results[i] = metrics.result(j, tasks[i], outcome, detail, rows, t0_us, dt_us)

    for k in range(steps):
        t_us = sim.time_us
        ref = reference.sample(t_us * 1e-6)
        out = ctrl.step(t_us, sim.observe(), ref)
        inputs, sim_faults = sim.advance(out.speeds_rad_s)
        if not out.faults and not sim_faults:
            _add(metrics, k, sim.previous, ref, out, inputs, None)
            continue
        faults = dict(out.faults)  # the controller runs first: its fault is the one the scalar path raises
        for j, exc in sim_faults.items():
            faults.setdefault(j, exc)
        for j, exc in sorted(faults.items()):
            if isinstance(exc, ModelDiverged):
                finish(j, RunOutcome.DIVERGED, str(exc), k)  # the scalar runner logs no row for the step
            else:
                results[int(ids[j])] = (failed_row(tasks[int(ids[j])], exc), None)
        keep = np.ones(sim.n, dtype=bool)
        keep[list(faults)] = False
        x_prev = sim.previous[:, keep]
        metrics.keep(keep)
        _add(metrics, k, x_prev, ref, out, inputs, keep)
        sim.keep(keep)
        ctrl.keep(keep)
        ids = ids[keep]
        if not ids.size:
            break
    if ids.size:
        final = sim.check_sane()  # as run_in_process after its loop: the rows stand, the outcome changes
        for j in range(int(ids.size)):
            diverged = final.get(j)
            if diverged is None:
                finish(j, RunOutcome.COMPLETED, "", steps)
            else:
                finish(j, RunOutcome.DIVERGED, str(diverged), steps)
    assert all(r is not None for r in results)
    return [r for r in results if r is not None]


def _add(
    metrics: _Metrics,
    k: int,
    x_prev: np.ndarray,
    ref: Reference,
    out: BatchControlOutput,
    inputs: BatchMotorInputs,
    keep: np.ndarray | None,
) -> None:
    """Row k into the metrics: a step is clipped when the allocation or the motors saturated (as metrics.py)."""
    clipped = inputs.clipped | out.allocation_clipped
    tilt_d, tilt_bar = out.tilt_d_rad, out.tilt_bar_rad
    if keep is not None:
        clipped, tilt_d, tilt_bar = clipped[keep], tilt_d[:, keep], tilt_bar[:, keep]
    metrics.add(k, x_prev, ref, tilt_d, tilt_bar, clipped)


__all__ = [
    "MAX_BATCH",
    "MODELLED_FIELDS",
    "NOT_MODELLED",
    "PURE_REFERENCES",
    "UNDECLARED_FIELDS",
    "UNDECLARED_MEMBERS",
    "Group",
    "batch_key",
    "batch_refusal",
    "group_tasks",
    "run_batch",
]

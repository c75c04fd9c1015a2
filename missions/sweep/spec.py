"""Sweep specs: a TOML file validated into frozen dataclasses, expanded into runs.

A spec names a base scenario, values applied to every run (``[fixed]``), and
axes (``[[axis]]``) that vary.  Grid axes (``values`` or ``start/stop/num``)
form a cartesian product; random axes (``dist = ...``) give ``samples`` seeded
draws per grid point.  Format: docs/sweeps.md.

Every problem is a :class:`SweepSpecError` naming the file, the key and what
was expected; a spec that loads has had every one of its runs built (and so
range-checked) already.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from dscquad.parameters import ParamError, load, param
from dscquad.tomlfile import TomlFileError, parse_toml, read_toml
from missions.scenario import Scenario, ScenarioError, load_scenario, resolve, with_controller
from missions.sweep.axes import MAX_RUNS, Axis, Value, parse_axis
from missions.sweep.paths import (
    SENSOR_LEVEL_SECTIONS,
    ParamInfo,
    apply,
    check_conflicts,
    check_controller_paths,
    lookup,
)

SWEEP_DIR = Path(__file__).resolve().parent.parent / "sweeps"
_SECTIONS = ("sweep", "fixed", "criteria", "report", "axis")


class SweepSpecError(ParamError):
    """A sweep spec is wrong; the message names the file and the key."""


class Engine(enum.Enum):
    """How the runs are flown: both give the same rows (to 1e-9; docs/sweeps.md)."""

    BATCH = "batch"
    """Runs that can share a batch fly together as numpy arrays (missions.sweep.batch); the default."""
    SCALAR = "scalar"
    """One run at a time through missions.runner.run_in_process (the reference path)."""


@dataclass(frozen=True)
class SweepSettings:
    """The ``[sweep]`` table."""

    name: str
    base: str
    description: str = ""
    seed: int = 0
    samples: int = 1
    trace_hz: float = param("Hz", 0.0, 1000.0, "rate of the stored trajectories (0: none)", 10.0)
    engine: Engine = Engine.BATCH

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "/\\") or self.name.strip() != self.name:
            raise ParamError(f"name = {self.name!r}: expected a non-empty name without slashes")
        if self.seed < 0:
            raise ParamError(f"seed = {self.seed!r}: expected a non-negative integer")
        if not 1 <= self.samples <= MAX_RUNS:
            raise ParamError(f"samples = {self.samples!r}: expected an integer in [1, {MAX_RUNS}]")


@dataclass(frozen=True)
class Criteria:
    """The ``[criteria]`` table: what passes, and what counts as diverged."""

    pass_max_error_xy_m: float = param(
        "m", 0.0, 1e4, "pass: completed and max |e_X|, |e_Y| over [3 s, end] at most this", 0.02, lo_open=True
    )
    diverged_error_m: float = param(
        "m",
        0.0,
        1e4,
        "a completed run whose |e_X|, |e_Y| or |e_Z| exceeds this after 3 s is diverged",
        5.0,
        lo_open=True,
    )
    # The judge's other criteria (missions.judge, docs/judging.md), its default bounds: a point passes only on
    # every one.  1e4 m / 1.0 / 10 switch a bound off in effect (a spec that must keep an older verdict says so).
    pass_max_error_z_m: float = param("m", 0.0, 1e4, "pass: max |e_Z| over [3 s, end] at most this", 0.05, lo_open=True)
    pass_max_yaw_error_deg: float = param("deg", 0.0, 180.0, "pass: max |e_psi| over [3 s, end] at most this", 5.0,
                                          lo_open=True)  # fmt: skip
    pass_max_clipped_fraction: float = param(
        "1", 0.0, 1.0, "pass: the fraction of steps with a clipped motor speed at most this", 0.05
    )
    pass_max_effort_fraction: float = param(
        "1", 0.0, 10.0, "pass: the motor commands' high-passed RMS over their mean at most this (scalar engine)", 10.0,
        lo_open=True,
    )
    pass_no_limit_cycle: bool = False
    """pass: no limit cycle in the motor commands, attitude or U2/U3 (missions.judge); the scalar engine flies the
    sweep (the batch engine keeps no per-step table to look at)."""

    @property
    def needs_table(self) -> bool:
        """Whether a criterion needs the run's per-step table (effort, limit cycle): the scalar engine only."""
        return self.pass_no_limit_cycle or self.pass_max_effort_fraction < 10.0


@dataclass(frozen=True)
class ReportSettings:
    """The ``[report]`` table: which two parameters the pass/fail map uses."""

    map_x: str = ""
    map_y: str = ""


@dataclass(frozen=True)
class RunTask:
    """One flight of the sweep: everything a worker needs, nothing it must look up."""

    index: int
    run_id: str
    sample: int
    values: tuple[tuple[str, Value], ...]
    scenario: Scenario
    criteria: Criteria
    trace_every: int


@dataclass(frozen=True)
class SweepSpec:
    settings: SweepSettings
    criteria: Criteria
    report: ReportSettings
    fixed: tuple[tuple[str, Value], ...]
    axes: tuple[Axis, ...]
    base: Scenario
    """The base scenario with ``[fixed]`` applied: the nominal run of the campaign."""
    runs: tuple[RunTask, ...] = field(repr=False)
    source: str = ""
    text: str = field(default="", repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.settings.name

    @property
    def engine(self) -> Engine:
        """The spec's engine; the scalar one when a criterion needs the per-step table (``[criteria]``)."""
        return Engine.SCALAR if self.criteria.needs_table else self.settings.engine

    @property
    def params(self) -> tuple[str, ...]:
        """The varied parameter paths, in the spec's order (the parameter columns of the table)."""
        return tuple(a.param for a in self.axes)

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if not a.random)

    def info(self, path: str) -> ParamInfo:
        return lookup(path, self.source)


# -- loading ------------------------------------------------------------------------------------------------------


def _flatten(table: Mapping[str, object], prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _digest(obj: object) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def parse_spec(
    doc: Mapping[str, object], source: str, text: str = "", base_dir: Path | None = None, controller: str | None = None
) -> SweepSpec:
    """Validate a parsed TOML document into a SweepSpec (with all its runs).

    ``controller`` (``--controller``) replaces the base scenario's controller in every run; the base's
    raw document records it, so the run ids differ from the same spec flown by another controller.
    """
    try:
        return _parse(doc, source, text, base_dir, controller)
    except SweepSpecError:
        raise
    except ParamError as exc:  # includes ScenarioError from the base scenario
        raise SweepSpecError(f"{source}: {exc}") from None


def _parse(
    doc: Mapping[str, object], source: str, text: str, base_dir: Path | None, controller: str | None = None
) -> SweepSpec:
    unknown = sorted(set(doc) - set(_SECTIONS))
    if unknown:
        raise ParamError(f"unknown section [{unknown[0]}]; expected some of {list(_SECTIONS)}")
    if "sweep" not in doc:
        raise ParamError("missing section [sweep] (with at least name and base)")
    settings = load(SweepSettings, doc["sweep"], "[sweep]")
    criteria = load(Criteria, doc.get("criteria", {}), "[criteria]")
    report = load(ReportSettings, doc.get("report", {}), "[report]")
    base0 = with_controller(_load_base(settings.base, base_dir), controller)
    fixed = _fixed(doc.get("fixed", {}))
    infos: dict[str, ParamInfo] = {}
    axes = _axes(doc.get("axis", []), fixed, infos)
    _check_combination(settings, report, base0, fixed, axes, infos)
    try:
        base = apply(base0, fixed)
    except ParamError as exc:
        raise ParamError(f"[fixed]: {exc}") from None
    _check_switches(base, set(fixed) | set(infos))
    n_grid = math.prod(len(a.values) for a in axes if not a.random)
    total = n_grid * settings.samples
    if total > MAX_RUNS:
        raise ParamError(f"the spec gives {total} runs; expected at most {MAX_RUNS}")
    dt = base.run.dt_s
    trace_every = 0 if settings.trace_hz == 0.0 else max(1, round(1.0 / (settings.trace_hz * dt)))
    common = {
        "base": base0.raw,
        "fixed": fixed,
        "criteria": dataclasses.asdict(criteria),
        "trace_every": trace_every,
    }
    draws = _draws(settings, axes, infos)
    runs = _runs(axes, settings.samples, draws, base, common, criteria, trace_every)
    return SweepSpec(settings, criteria, report, tuple(fixed.items()), tuple(axes), base, runs, source, text)


def _fixed(table: object) -> dict[str, Value]:
    """The ``[fixed]`` table's values, checked, by parameter path."""
    if not isinstance(table, Mapping):
        raise ParamError(f"[fixed]: expected a table, got {type(table).__name__}")
    fixed: dict[str, Value] = {}
    for path, value in _flatten(table).items():
        info = lookup(path, f"[fixed] {path}")
        fixed[path] = info.check(value, f"[fixed] {path}")
    return fixed


def _axes(raw: object, fixed: Mapping[str, Value], infos: dict[str, ParamInfo]) -> list[Axis]:
    """The ``[[axis]]`` tables, each parameter once and not also in ``[fixed]``."""
    if not isinstance(raw, list) or not raw:
        raise ParamError("missing [[axis]]: expected at least one [[axis]] table (param = ..., values = [...])")
    axes: list[Axis] = []
    for i, table in enumerate(raw):
        ax = parse_axis(table, f"[[axis]] #{i + 1}", infos)
        if ax.param in (a.param for a in axes):
            raise ParamError(f"[[axis]] #{i + 1}: {ax.param!r} is already an axis; expected each parameter once")
        if ax.param in fixed:
            raise ParamError(f"[[axis]] #{i + 1}: {ax.param!r} is also in [fixed]; expected it in one place")
        axes.append(ax)
    return axes


def _check_combination(
    settings: SweepSettings,
    report: ReportSettings,
    base0: Scenario,
    fixed: Mapping[str, Value],
    axes: list[Axis],
    infos: Mapping[str, ParamInfo],
) -> None:
    """Refuse what the sections allow alone but not together: conflicting paths, gains the controller has not,
    repeated samples without a random axis, a map over a parameter that is not an axis."""
    check_conflicts(set(fixed) | set(infos), "[fixed] and [[axis]]")
    check_controller_paths(set(fixed) | set(infos), base0.controller.kind)
    if settings.samples > 1 and not any(a.random for a in axes):
        raise ParamError(
            f"[sweep] samples = {settings.samples}: expected 1 when no [[axis]] has 'dist' (the runs would repeat)"
        )
    for path in (report.map_x, report.map_y):
        if path and path not in infos:
            raise ParamError(f"[report] {path!r}: expected one of the axes {list(infos)}")


def _draws(settings: SweepSettings, axes: list[Axis], infos: Mapping[str, ParamInfo]) -> dict[str, list[Value]]:
    """Each random axis's ``samples`` draws, checked against its parameter's range."""
    draws: dict[str, list[Value]] = {}
    for a in axes:
        if a.random:
            info = infos[a.param]
            draws[a.param] = [
                info.check(v, f"[[axis]] {a.param} draw {k} (dist = {a.dist!r})")
                for k, v in enumerate(a.draw(settings.seed, settings.samples))
            ]
    return draws


def _runs(
    axes: list[Axis],
    samples: int,
    draws: Mapping[str, list[Value]],
    base: Scenario,
    common: Mapping[str, object],
    criteria: Criteria,
    trace_every: int,
) -> tuple[RunTask, ...]:
    """Every run: the grid axes' cartesian product, ``samples`` draws of the random axes at each point."""
    grid_order = [a for a in axes if not a.random]
    runs: list[RunTask] = []
    index = 0
    for point in itertools.product(*(a.values for a in grid_order)):
        gvals = dict(zip((a.param for a in grid_order), point))
        for k in range(samples):
            vals = {a.param: (draws[a.param][k] if a.random else gvals[a.param]) for a in axes}
            try:
                sc = apply(base, vals)
            except ParamError as exc:
                raise ParamError(f"run {index} ({_show(vals)}): {exc}") from None
            run_id = f"{index:06d}-{_digest({**common, 'values': vals, 'index': index})[:12]}"
            runs.append(RunTask(index, run_id, k, tuple(vals.items()), sc, criteria, trace_every))
            index += 1
    return tuple(runs)


def _show(vals: Mapping[str, Value]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in vals.items())


def _check_switches(base: Scenario, paths: set[str]) -> None:
    """Refuse a sweep whose varied wind, noise, sensors or estimator would be unused in every run."""
    if not base.sensors.hil:
        used = sorted(p for p in paths if p.split(".", 1)[0] in SENSOR_LEVEL_SECTIONS)
        if used:
            raise ParamError(
                f"{used[0]!r} is used only at sensor level but the base scenario flies at the state level; "
                'expected a base scenario with [sensors] level = "hil"'
            )
    if base.wind.kind == "none" and "wind.kind" not in paths:
        varied = sorted(p for p in paths if p.startswith("wind."))
        if varied:
            raise ParamError(
                f"{varied[0]!r} is set but the wind kind is 'none' in the base scenario; "
                'expected wind.kind (e.g. "step") in [fixed]'
            )
    if not base.noise.enabled and "noise.enabled" not in paths:
        varied = sorted(p for p in paths if p.startswith("noise."))
        if varied:
            raise ParamError(
                f"{varied[0]!r} is set but noise is disabled in the base scenario; "
                "expected noise.enabled = true in [fixed]"
            )


def _load_base(name: str, base_dir: Path | None) -> Scenario:
    candidate = (base_dir / name) if base_dir is not None and name.endswith(".toml") else None
    target: str | Path = candidate if candidate is not None and candidate.is_file() else name
    try:
        resolve(target)
        return load_scenario(target)
    except ScenarioError as exc:
        raise ParamError(f"[sweep] base: {exc}") from None


def resolve_spec(name_or_path: str | Path) -> Path:
    """A spec name (missions/sweeps/NAME.toml) or a path to a .toml file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise SweepSpecError(f"{p}: no such sweep spec")
        return p
    candidate = SWEEP_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        names = ", ".join(sorted(x.stem for x in SWEEP_DIR.glob("*.toml")))
        raise SweepSpecError(f"{name_or_path!r}: not a spec file nor a built-in sweep ({names})")
    return candidate


def load_spec(name_or_path: str | Path, controller: str | None = None) -> SweepSpec:
    """Load and validate a sweep spec; ``base`` paths are relative to the spec's folder.

    ``controller`` (``--controller``) replaces the base scenario's controller (see :func:`parse_spec`).
    """
    path = resolve_spec(name_or_path)
    try:
        doc, text = read_toml(path)
    except TomlFileError as exc:
        raise SweepSpecError(str(exc)) from None
    return parse_spec(doc, str(path), text, path.parent, controller)


def loads_spec(
    text: str, source: str = "<string>", base_dir: Path | None = None, controller: str | None = None
) -> SweepSpec:
    """Load a spec from TOML text (tests, notebooks)."""
    try:
        doc = parse_toml(text, source)
    except TomlFileError as exc:
        raise SweepSpecError(str(exc)) from None
    return parse_spec(doc, source, text, base_dir, controller)

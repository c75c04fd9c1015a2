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
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dscquad.parameters import ParamError, load, param
from dscquad.tomlfile import TomlFileError, parse_toml, read_toml
from missions.scenario import Scenario, ScenarioError, load_scenario, resolve, with_controller
from missions.sweep.paths import (
    BOOL,
    INT,
    SENSOR_LEVEL_SECTIONS,
    STR,
    ParamInfo,
    apply,
    check_conflicts,
    check_controller_paths,
    lookup,
)

SWEEP_DIR = Path(__file__).resolve().parent.parent / "sweeps"
DISTS = ("uniform", "loguniform", "normal", "integers", "choice")
_SECTIONS = ("sweep", "fixed", "criteria", "report", "axis")
_AXIS_KEYS = ("param", "values", "start", "stop", "num", "spacing", "dist", "low", "high", "mean", "sd")
#: Runs of one spec at most (a typo such as num = 1e6 should not start a week of flights).
MAX_RUNS = 1_000_000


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
    engine: str = Engine.BATCH.value

    def __post_init__(self) -> None:
        if self.engine not in {e.value for e in Engine}:
            raise ParamError(f"engine = {self.engine!r}: expected one of {[e.value for e in Engine]}")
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
class Axis:
    """One varied parameter: grid ``values``, or a distribution ``dist`` to draw from."""

    param: str
    values: tuple[Any, ...] = ()
    dist: str = ""
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    sd: float | None = None

    @property
    def random(self) -> bool:
        return bool(self.dist)

    def draw(self, seed: int, n: int) -> list[Any]:
        """``n`` draws from the axis's own stream (seeded by the spec seed and the path)."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(self.param.encode())]))
        if self.dist == "uniform":
            assert self.low is not None and self.high is not None
            return [float(v) for v in rng.uniform(self.low, self.high, n)]
        if self.dist == "loguniform":
            assert self.low is not None and self.high is not None
            return [float(v) for v in np.exp(rng.uniform(math.log(self.low), math.log(self.high), n))]
        if self.dist == "normal":
            assert self.mean is not None and self.sd is not None
            v = rng.normal(self.mean, self.sd, n)
            if self.low is not None or self.high is not None:
                v = np.clip(v, self.low, self.high)
            return [float(x) for x in v]
        if self.dist == "integers":
            return [int(v) for v in rng.integers(int(self.low or 0), int(self.high or 0), n, endpoint=True)]
        return [self.values[int(i)] for i in rng.integers(0, len(self.values), n)]


@dataclass(frozen=True)
class RunTask:
    """One flight of the sweep: everything a worker needs, nothing it must look up."""

    index: int
    run_id: str
    sample: int
    values: tuple[tuple[str, Any], ...]
    scenario: Scenario
    criteria: Criteria
    trace_every: int


@dataclass(frozen=True)
class SweepSpec:
    settings: SweepSettings
    criteria: Criteria
    report: ReportSettings
    fixed: tuple[tuple[str, Any], ...]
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
        return Engine.SCALAR if self.criteria.needs_table else Engine(self.settings.engine)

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


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _number(table: Mapping[str, Any], key: str, where: str, required: bool = True) -> float | None:
    if key not in table:
        if required:
            raise ParamError(f"{where}: missing key {key!r} (expected a number)")
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ParamError(f"{where} {key}: expected a finite number, got {v!r}")
    return float(v)


def _axis(table: Any, where: str, info_of: dict[str, ParamInfo]) -> Axis:
    if not isinstance(table, Mapping):
        raise ParamError(f"{where}: expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(_AXIS_KEYS))
    if unknown:
        raise ParamError(f"{where}: unknown key {unknown[0]!r}; expected some of {list(_AXIS_KEYS)}")
    if "param" not in table:
        raise ParamError(f"{where}: missing key 'param' (the parameter path, e.g. 'plant.mass_scale')")
    info = lookup(table["param"], f"{where} param")
    where = f"{where} ({info.path})"
    if info.fixed_only:
        raise ParamError(f"{where}: {info.path!r} cannot vary between runs; set it in [fixed]")
    info_of[info.path] = info
    keys = set(table) - {"param"}
    grid_list, grid_range = "values" in keys and "dist" not in keys, bool(keys & {"start", "stop", "num", "spacing"})
    if "dist" in keys:
        return _random_axis(table, info, where, keys)
    if grid_list and grid_range:
        raise ParamError(f"{where}: give either 'values' or 'start'/'stop'/'num', not both")
    extra = sorted(keys & {"low", "high", "mean", "sd"})
    if extra:
        raise ParamError(f"{where}: key {extra[0]!r} needs 'dist' (one of {list(DISTS)})")
    if grid_list:
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise ParamError(f"{where} values: expected a non-empty array of values, got {values!r}")
        vals = tuple(info.check(v, f"{where} values[{i}]") for i, v in enumerate(values))
    elif grid_range:
        vals = _range_values(table, info, where)
    else:
        raise ParamError(
            f"{where}: expected 'values', 'start'/'stop'/'num' (a grid) or 'dist' (random draws, one of {list(DISTS)})"
        )
    if len(set(vals)) != len(vals):
        dup = next(v for v in vals if vals.count(v) > 1)
        raise ParamError(f"{where} values: {dup!r} appears twice; expected distinct values")
    return Axis(info.path, vals)


def _range_values(table: Mapping[str, Any], info: ParamInfo, where: str) -> tuple[Any, ...]:
    if info.kind in (BOOL, STR):
        raise ParamError(f"{where}: start/stop/num need a numeric parameter; list 'values' instead")
    start, stop = _number(table, "start", where), _number(table, "stop", where)
    num = table.get("num")
    if num is None:
        raise ParamError(f"{where}: missing key 'num' (expected an integer >= 2)")
    if isinstance(num, bool) or not isinstance(num, int) or not 2 <= num <= MAX_RUNS:
        raise ParamError(f"{where} num: expected an integer in [2, {MAX_RUNS}], got {num!r}")
    spacing = table.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise ParamError(f"{where} spacing: expected 'linear' or 'log', got {spacing!r}")
    assert start is not None and stop is not None
    info.check(start, f"{where} start")
    info.check(stop, f"{where} stop")
    if start == stop:
        raise ParamError(f"{where}: start = stop = {start!r}; expected a range (or 'values' for one value)")
    if spacing == "log":
        if start <= 0.0 or stop <= 0.0:
            raise ParamError(f"{where}: spacing = 'log' needs start > 0 and stop > 0, got {start!r}, {stop!r}")
        raw = np.geomspace(start, stop, num)
    else:
        raw = np.linspace(start, stop, num)
    if info.kind == INT:
        if not all(float(v).is_integer() for v in raw):
            raise ParamError(f"{where}: start/stop/num give non-integer values; list 'values' or use dist = 'integers'")
        return tuple(int(v) for v in raw)
    # Round away the last-bit noise of linspace (1.2000000000000002) so that values read as written.
    return tuple(info.check(float(f"{v:.12g}"), f"{where} value") for v in raw)


def _random_axis(table: Mapping[str, Any], info: ParamInfo, where: str, keys: set[str]) -> Axis:
    dist = table["dist"]
    if dist not in DISTS:
        raise ParamError(f"{where} dist: {dist!r} is not a distribution; expected one of {list(DISTS)}")
    allowed = {
        "uniform": {"low", "high"},
        "loguniform": {"low", "high"},
        "normal": {"mean", "sd", "low", "high"},
        "integers": {"low", "high"},
        "choice": {"values"},
    }[dist]
    extra = sorted(keys - allowed - {"dist"})
    if extra:
        raise ParamError(
            f"{where}: key {extra[0]!r} does not apply to dist = {dist!r}; expected some of {sorted(allowed)}"
        )
    if dist == "choice":
        values = table.get("values")
        if not isinstance(values, list) or not values:
            raise ParamError(
                f"{where} values: expected a non-empty array of values for dist = 'choice', got {values!r}"
            )
        return Axis(info.path, tuple(info.check(v, f"{where} values[{i}]") for i, v in enumerate(values)), dist)
    if info.kind in (BOOL, STR):
        raise ParamError(f"{where}: dist = {dist!r} needs a numeric parameter; use dist = 'choice' with 'values'")
    if dist == "integers" and info.kind != INT:
        raise ParamError(f"{where}: dist = 'integers' needs an integer parameter (such as noise.seed)")
    if dist != "integers" and info.kind == INT:
        raise ParamError(f"{where}: {info.path!r} is an integer; use dist = 'integers' or 'choice'")
    if dist == "normal":
        mean, sd = _number(table, "mean", where), _number(table, "sd", where)
        assert mean is not None and sd is not None
        if sd <= 0.0:
            raise ParamError(f"{where} sd = {sd!r}: expected a number > 0")
        low, high = _number(table, "low", where, False), _number(table, "high", where, False)
        info.check(mean, f"{where} mean")
    else:
        low, high = _number(table, "low", where), _number(table, "high", where)
        assert low is not None and high is not None
        mean = sd = None
    for k, v in (("low", low), ("high", high)):
        if v is not None:
            info.check(int(v) if info.kind == INT and v.is_integer() else v, f"{where} {k}")
    if low is not None and high is not None and not low < high:
        raise ParamError(f"{where}: expected low < high, got low = {low!r}, high = {high!r}")
    if dist == "loguniform" and low is not None and low <= 0.0:
        raise ParamError(f"{where} low = {low!r}: dist = 'loguniform' needs low > 0")
    return Axis(info.path, (), dist, low, high, mean, sd)


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def parse_spec(
    doc: Mapping[str, Any], source: str, text: str = "", base_dir: Path | None = None, controller: str | None = None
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
    doc: Mapping[str, Any], source: str, text: str, base_dir: Path | None, controller: str | None = None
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

    fixed_table = doc.get("fixed", {})
    if not isinstance(fixed_table, Mapping):
        raise ParamError(f"[fixed]: expected a table, got {type(fixed_table).__name__}")
    fixed: dict[str, Any] = {}
    for path, value in _flatten(fixed_table).items():
        info = lookup(path, f"[fixed] {path}")
        fixed[path] = info.check(value, f"[fixed] {path}")

    axes_raw = doc.get("axis", [])
    if not isinstance(axes_raw, list) or not axes_raw:
        raise ParamError("missing [[axis]]: expected at least one [[axis]] table (param = ..., values = [...])")
    infos: dict[str, ParamInfo] = {}
    axes: list[Axis] = []
    for i, table in enumerate(axes_raw):
        ax = _axis(table, f"[[axis]] #{i + 1}", infos)
        if ax.param in (a.param for a in axes):
            raise ParamError(f"[[axis]] #{i + 1}: {ax.param!r} is already an axis; expected each parameter once")
        if ax.param in fixed:
            raise ParamError(f"[[axis]] #{i + 1}: {ax.param!r} is also in [fixed]; expected it in one place")
        axes.append(ax)
    check_conflicts(set(fixed) | set(infos), "[fixed] and [[axis]]")
    check_controller_paths(set(fixed) | set(infos), base0.controller.kind)
    random_axes = [a for a in axes if a.random]
    if settings.samples > 1 and not random_axes:
        raise ParamError(
            f"[sweep] samples = {settings.samples}: expected 1 when no [[axis]] has 'dist' (the runs would repeat)"
        )
    for path in (report.map_x, report.map_y):
        if path and path not in infos:
            raise ParamError(f"[report] {path!r}: expected one of the axes {list(infos)}")

    try:
        base = apply(base0, fixed)
    except ParamError as exc:
        raise ParamError(f"[fixed]: {exc}") from None
    _check_switches(base, set(fixed) | set(infos))

    n_grid = math.prod(len(a.values) for a in axes if not a.random)
    total = n_grid * settings.samples
    if total > MAX_RUNS:
        raise ParamError(f"the spec gives {total} runs; expected at most {MAX_RUNS}")
    draws = {a.param: a.draw(settings.seed, settings.samples) for a in random_axes}
    for a in random_axes:
        info = infos[a.param]
        for k, v in enumerate(draws[a.param]):
            draws[a.param][k] = info.check(v, f"[[axis]] {a.param} draw {k} (dist = {a.dist!r})")

    dt = base.run.dt_s
    trace_every = 0 if settings.trace_hz == 0.0 else max(1, round(1.0 / (settings.trace_hz * dt)))
    common = {
        "base": base0.raw,
        "fixed": fixed,
        "criteria": dataclasses.asdict(criteria),
        "trace_every": trace_every,
    }
    grid_order = [a for a in axes if not a.random]
    runs: list[RunTask] = []
    index = 0
    for point in itertools.product(*(a.values for a in grid_order)):
        gvals = dict(zip((a.param for a in grid_order), point))
        for k in range(settings.samples):
            vals = {a.param: (draws[a.param][k] if a.random else gvals[a.param]) for a in axes}
            try:
                sc = apply(base, vals)
            except ParamError as exc:
                raise ParamError(f"run {index} ({_show(vals)}): {exc}") from None
            run_id = f"{index:06d}-{_digest({**common, 'values': vals, 'index': index})[:12]}"
            runs.append(RunTask(index, run_id, k, tuple(vals.items()), sc, criteria, trace_every))
            index += 1
    return SweepSpec(settings, criteria, report, tuple(fixed.items()), tuple(axes), base, tuple(runs), source, text)


def _show(vals: Mapping[str, Any]) -> str:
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

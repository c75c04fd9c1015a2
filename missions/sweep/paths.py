"""What a sweep can vary: parameter paths and how they change a scenario.

A parameter path is ``section.key`` in the words of the scenario files
(docs/scenarios.md): ``plant.mass_scale``, ``wind.onset_s``,
``gains.pitch.eta2``, ``noise.seed``...  A few derived paths make the common
campaigns one axis instead of two:

* ``wind.speed_m_s`` / ``wind.direction_deg``: the horizontal wind in polar
  form, the direction the air moves *towards*, clockwise from north (so 90 deg
  is a wind blowing towards east, as ``wind.east_m_s`` > 0);
* ``initial.offset_m`` / ``initial.offset_direction_deg``: the horizontal start
  offset in polar form, same angle convention;
* ``noise.scale``: every noise SD of the base scenario times this factor;
* ``gains.tau_s``: tau_theta and tau_phi together; ``gains.xy.*`` sets the X
  and Y axis gains together, ``gains.attitude.*`` the roll and pitch ones;
* ``actuators.motor_time_constant_s``: the motor lag's rising and falling time
  constants together (``[actuators]``, docs/sensor_level.md).

Every built-in controller's gains are paths: DSC's are ``gains.*`` (the
scenario's ``[gains]``), every other one's ``<kind>.<field>`` (``pid.pos_xy_p``,
``backstepping.x.lam``), in the words of its ``[controller.gains]`` table, from
its Gains dataclass and its declaration (``autopilot.control.declaration``).

At sensor level (a base scenario with ``[sensors] level = "hil"``) the sensors
and the estimator are paths too: ``sensors.position_source``,
``sensors.<imu|gps|rtk|mocap|baro|mag>.<key>`` and ``estimator.<key>``, in the
words of the scenario file's ``[sensors.*]`` and ``[estimator]`` tables.

:func:`apply` builds the varied scenario through ``dataclasses.replace``, so
every range the scenario dataclasses declare is checked again.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, cast, get_type_hints

from autopilot.control.dsc import AxisGains, DscGains
from autopilot.control.registry import DECLARATIONS, declaration_of, label, load_gains
from autopilot.control.registry import resolve as resolve_controller
from autopilot.estimator import EstimatorParams
from autopilot.vehicle.gain_params import leaves, value_at
from dscquad.parameters import Param, ParamError, ValueKind, field_param
from missions.controller_choice import ControllerChoice, merged
from missions.scenario import InitialState, PlantUncertainty, RunSettings, Scenario, sensor_rate_problem
from sitl.esc import ActuatorParams
from sitl.sensor_suite import PositionSource, SensorSuiteParams
from sitl.sensors import NoiseParams
from sitl.wind import WIND_KINDS, WindParams

#: Value kinds a parameter can have (:class:`dscquad.parameters.ValueKind`, a str enum).
FLOAT, INT, BOOL, STR = ValueKind.FLOAT, ValueKind.INT, ValueKind.BOOL, ValueKind.STR

_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
_AXIS_GROUPS: dict[str, tuple[str, ...]] = {**{a: (a,) for a in _AXES}, "xy": ("x", "y"), "attitude": ("roll", "pitch")}
_NOISE_SDS = tuple(f.name for f in dataclasses.fields(NoiseParams) if f.name not in ("enabled", "seed"))
#: The section of the DSC gains (the scenario's ``[gains]``); every other controller's gains have their own.
DSC_SECTION = "gains"
#: Section -> kind of the built-in controllers whose gains are ``[controller.gains]`` (all but DSC).
CONTROLLER_SECTIONS: dict[str, str] = {d.section: d.kind for d in DECLARATIONS if d.section != DSC_SECTION}


@dataclass(frozen=True)
class ParamInfo:
    """One path a sweep may set: its descriptor (:class:`dscquad.parameters.Param`: kind, unit, range, meaning)."""

    path: str
    param: Param
    fixed_only: bool = False

    @property
    def kind(self) -> ValueKind:
        return self.param.kind

    @property
    def unit(self) -> str:
        return self.param.unit

    @property
    def lo(self) -> float | None:
        return self.param.lo

    @property
    def hi(self) -> float | None:
        return self.param.hi

    @property
    def doc(self) -> str:
        return self.param.doc

    @property
    def choices(self) -> tuple[str, ...]:
        return self.param.choices

    def expected(self) -> str:
        return self.param.expected()

    def check(self, value: Any, where: str) -> Any:
        """The value converted to the parameter's kind; ParamError naming ``where`` if it is wrong."""
        return self.param.convert(value, where)


def _info(
    path: str, kind: ValueKind, unit: str, lo: float | None, hi: float | None, doc: str, choices: tuple[str, ...] = ()
) -> ParamInfo:
    return ParamInfo(path, Param(kind, unit, lo, hi, doc, choices=choices))


def _from_field(path: str, cls: type, name: str) -> ParamInfo:
    """The path of a field declared with :func:`dscquad.parameters.param` (a float)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            p = field_param(f, float)
            if p is None:
                raise KeyError(name)
            return ParamInfo(path, p)
    raise KeyError(name)


#: The sensor tables of ``[sensors]`` (each a dataclass of SensorSuiteParams).
SENSOR_TABLES = ("imu", "gps", "rtk", "mocap", "baro", "mag")
#: Paths that only a sensor-level base scenario uses.
SENSOR_LEVEL_SECTIONS = ("sensors", "estimator")


def _fields_of(prefix: str, obj: Any) -> list[ParamInfo]:
    """One path per float, int or bool field of the dataclass instance ``obj`` (enums have no path)."""
    out = []
    hints = get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, enum.Enum) or (isinstance(value, float) and "unit" not in f.metadata):
            continue
        hint = bool if isinstance(value, bool) else int if isinstance(value, int) else hints.get(f.name)
        p = field_param(f, hint)
        if p is not None:
            out.append(ParamInfo(f"{prefix}.{f.name}", p))
    return out


def _scenario_paths() -> list[ParamInfo]:
    """The run, plant, wind, noise and initial-state paths."""
    out = [
        dataclasses.replace(_from_field(f"scenario.{name}", RunSettings, name), fixed_only=True)
        for name in ("duration_s", "dt_s")
    ]
    out += [_from_field(f"plant.{name}", PlantUncertainty, name) for name in ("mass_scale", "inertia_scale")]
    out.append(_info("wind.kind", STR, "", None, None, "wind field kind", choices=WIND_KINDS))
    for name in ("north_m_s", "east_m_s", "down_m_s", "onset_s", "gust_duration_s"):
        out.append(_from_field(f"wind.{name}", WindParams, name))
    out.append(_info("wind.speed_m_s", FLOAT, "m/s", 0.0, 100.0, "horizontal wind speed (polar form)"))
    doc = "direction the wind blows towards, clockwise from north"
    out.append(_info("wind.direction_deg", FLOAT, "deg", -360.0, 360.0, doc))
    out.append(_info("noise.enabled", BOOL, "", None, None, "sensor noise on"))
    out.append(_info("noise.seed", INT, "", 0, 2**63 - 1, "noise generator seed"))
    out += [_from_field(f"noise.{name}", NoiseParams, name) for name in _NOISE_SDS]
    out.append(_info("noise.scale", FLOAT, "1", 0.0, 1e3, "every noise SD of the base scenario times this"))
    out += [_from_field(f"initial.{f.name}", InitialState, f.name) for f in dataclasses.fields(InitialState)]
    doc = "horizontal start offset from the origin (polar form)"
    out.append(_info("initial.offset_m", FLOAT, "m", 0.0, 1e4, doc))
    doc = "direction of the start offset, from north"
    out.append(_info("initial.offset_direction_deg", FLOAT, "deg", -360.0, 360.0, doc))
    return out


def _dsc_gain_paths() -> list[ParamInfo]:
    """The DSC gains of ``[gains]``, with the axis groups and ``gains.tau_s``."""
    out = []
    for group, members in _AXIS_GROUPS.items():
        for f in dataclasses.fields(AxisGains):
            info = _from_field(f"gains.{group}.{f.name}", AxisGains, f.name)
            if len(members) > 1:
                doc = f"{info.doc}, axes {' and '.join(members)} together"
                info = dataclasses.replace(info, param=dataclasses.replace(info.param, doc=doc))
            out.append(info)
    out += [_from_field(f"gains.{name}", DscGains, name) for name in ("tau_theta_s", "tau_phi_s", "max_tilt_rad")]
    tau = _from_field("gains.tau_s", DscGains, "tau_theta_s")
    doc = "DSC time constant: tau_theta and tau_phi together (eq. 9)"
    out.append(dataclasses.replace(tau, param=dataclasses.replace(tau.param, doc=doc)))
    return out


def _controller_gain_paths() -> list[ParamInfo]:
    """Every other built-in controller's gains, ``SECTION.FIELD`` as its declaration says (``pid.pos_xy_p``),
    in the words of its ``[controller.gains]`` table."""
    out = []
    for decl in DECLARATIONS:
        if decl.section == DSC_SECTION:
            continue
        wanted = decl.sweepable
        gains_type: type = cast(Any, resolve_controller(decl.kind)).Gains
        for path, p in leaves(gains_type):
            name = ".".join(path)
            if wanted is None or name in wanted:
                out.append(ParamInfo(f"{decl.section}.{name}", p))
    return out


def _vehicle_paths() -> list[ParamInfo]:
    """The actuators', the sensors' and the estimator's paths."""
    out = _fields_of("actuators", ActuatorParams())
    lag = _from_field("actuators.motor_time_constant_s", ActuatorParams, "motor_time_constant_up_s")
    doc = "motor lag time constant, rising and falling together (0: the ideal motor)"
    out.append(dataclasses.replace(lag, param=dataclasses.replace(lag.param, doc=doc)))
    sources = tuple(p.value for p in PositionSource)
    out.append(_info("sensors.position_source", STR, "", None, None, "what tells the vehicle where it is", sources))
    suite = SensorSuiteParams()
    out += _fields_of("sensors", suite)  # baro_enabled, mag_enabled
    for table in SENSOR_TABLES:
        out += _fields_of(f"sensors.{table}", getattr(suite, table))
    out += _fields_of("estimator", EstimatorParams())
    return out


def _registry() -> dict[str, ParamInfo]:
    infos = _scenario_paths() + _dsc_gain_paths() + _vehicle_paths() + _controller_gain_paths()
    return {info.path: info for info in infos}


PARAMS: Mapping[str, ParamInfo] = _registry()

#: Paths that set the same thing and cannot be given together in one run.
_CONFLICTS = (
    ({"wind.speed_m_s", "wind.direction_deg"}, {"wind.north_m_s", "wind.east_m_s"}),
    ({"initial.offset_m", "initial.offset_direction_deg"}, {"initial.north_m", "initial.east_m"}),
    ({"noise.scale"}, set(f"noise.{n}" for n in _NOISE_SDS)),
    ({"gains.tau_s"}, {"gains.tau_theta_s", "gains.tau_phi_s"}),
    (
        {"actuators.motor_time_constant_s"},
        {"actuators.motor_time_constant_up_s", "actuators.motor_time_constant_down_s"},
    ),
)


def lookup(path: str, where: str) -> ParamInfo:
    """The parameter at ``path``; ParamError listing the valid paths if there is none."""
    if not isinstance(path, str):
        raise ParamError(f"{where}: expected a parameter path (a string such as 'plant.mass_scale'), got {path!r}")
    try:
        return PARAMS[path]
    except KeyError:
        section = path.split(".", 1)[0]
        near = [p for p in PARAMS if p.split(".", 1)[0] == section] or sorted({p.split(".")[0] for p in PARAMS})
        raise ParamError(f"{where}: unknown parameter {path!r}; expected one of {near}") from None


def check_conflicts(paths: set[str], where: str) -> None:
    for derived, direct in _CONFLICTS:
        a, b = sorted(paths & derived), sorted(paths & direct)
        if a and b:
            raise ParamError(f"{where}: {a[0]!r} and {b[0]!r} set the same thing; use one of them")
    for group, members in _AXIS_GROUPS.items():
        if len(members) < 2:
            continue
        for f in dataclasses.fields(AxisGains):
            if f"gains.{group}.{f.name}" in paths:
                for m in members:
                    if f"gains.{m}.{f.name}" in paths:
                        raise ParamError(
                            f"{where}: 'gains.{group}.{f.name}' and 'gains.{m}.{f.name}' set the same gain; use one"
                        )


def check_controller_paths(paths: set[str], kind: str) -> None:
    """Refuse a gain path of a controller other than ``kind``, the one that flies the runs (ParamError)."""
    own = declaration_of(kind)
    section = own.section if own is not None else None
    for path in sorted(paths):
        head = path.split(".", 1)[0]
        if head == section or (head != DSC_SECTION and head not in CONTROLLER_SECTIONS):
            continue
        theirs = "the DSC gains ([gains])" if head == DSC_SECTION else f"the {CONTROLLER_SECTIONS[head]} gains"
        own_paths = f"its own gains ({section}.*)" if section is not None else "no gain path (a user's class)"
        raise ParamError(f"{path!r} varies {theirs} but the runs are flown by {label(kind)!r}; expected {own_paths}")


def apply(base: Scenario, values: Mapping[str, Any]) -> Scenario:
    """``base`` with ``values`` (path -> value, already checked by :func:`lookup`/``check``) applied.

    Raises ParamError (from the scenario dataclasses) if the combination is invalid.
    """
    sections: dict[str, dict[str, Any]] = {}
    for path, value in values.items():
        section, _, rest = path.partition(".")
        sections.setdefault(section, {})[rest] = value
    sc = _apply_controller_gains(base, sections)
    if "scenario" in sections:
        sc = dataclasses.replace(sc, run=dataclasses.replace(sc.run, **sections["scenario"]))
    if "plant" in sections:
        sc = dataclasses.replace(sc, plant_uncertainty=dataclasses.replace(sc.plant_uncertainty, **sections["plant"]))
    if "wind" in sections:
        sc = dataclasses.replace(sc, wind=_wind(sc.wind, sections["wind"]))
    if "noise" in sections:
        sc = dataclasses.replace(sc, noise=_noise(sc.noise, sections["noise"]))
    if "initial" in sections:
        sc = dataclasses.replace(sc, initial=_initial(sc.initial, sections["initial"]))
    if "gains" in sections:
        sc = dataclasses.replace(sc, gains=_gains(sc.gains, sections["gains"]))
    if "actuators" in sections:
        sc = dataclasses.replace(sc, actuators=_actuators(sc.actuators, sections["actuators"]))
    if "sensors" in sections:
        suite = _suite(sc.sensors.suite, sections["sensors"])
        problem = sensor_rate_problem(sc.run.dt_s, suite)
        if problem:
            raise ParamError(problem)
        sc = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, suite=suite))
    if "estimator" in sections:
        sc = dataclasses.replace(sc, estimator=dataclasses.replace(sc.estimator, **sections["estimator"]))
    return sc


def _apply_controller_gains(base: Scenario, sections: Mapping[str, dict[str, Any]]) -> Scenario:
    """``base`` with the gains of its (non-DSC) controller's section written into ``[controller.gains]``."""
    sc = base
    for section, kind in CONTROLLER_SECTIONS.items():
        if section not in sections:
            continue
        if sc.controller.kind != kind:
            raise ParamError(f"{section}.*: the {kind} gains, but the runs are flown by {label(sc.controller.kind)!r}")
        table: dict[str, Any] = {}
        for dotted, value in sections[section].items():
            *heads, leaf = dotted.split(".")
            node = table
            for head in heads:
                node = node.setdefault(head, {})
            node[leaf] = value
        cls = resolve_controller(kind)
        current = dataclasses.asdict(load_gains(cls, sc.controller.gains_table))  # nested tables are whole
        new = merged(current, table)
        load_gains(cls, new, f"[controller.gains] ({section}.*)")  # the ranges, checked now
        sc = dataclasses.replace(sc, controller=ControllerChoice(kind, new))
    return sc


def _suite(suite: SensorSuiteParams, ch: dict[str, Any]) -> SensorSuiteParams:
    top: dict[str, Any] = {}
    tables: dict[str, dict[str, Any]] = {}
    for key, value in ch.items():
        head, _, field = key.partition(".")
        if field:
            tables.setdefault(head, {})[field] = value
        else:
            top[head] = PositionSource(value) if head == "position_source" else value
    for table, fields in tables.items():
        top[table] = dataclasses.replace(getattr(suite, table), **fields)
    return dataclasses.replace(suite, **top)


def _polar(n: float, e: float, speed: float | None, direction_deg: float | None) -> tuple[float, float]:
    s = math.hypot(n, e) if speed is None else speed
    d = math.degrees(math.atan2(e, n)) if direction_deg is None else direction_deg
    r = math.radians(d)
    return s * math.cos(r), s * math.sin(r)


def _wind(w: WindParams, ch: dict[str, Any]) -> WindParams:
    ch = dict(ch)
    speed, direction = ch.pop("speed_m_s", None), ch.pop("direction_deg", None)
    if speed is not None or direction is not None:
        ch["north_m_s"], ch["east_m_s"] = _polar(w.north_m_s, w.east_m_s, speed, direction)
    return dataclasses.replace(w, **ch)


def _noise(nz: NoiseParams, ch: dict[str, Any]) -> NoiseParams:
    ch = dict(ch)
    scale = ch.pop("scale", None)
    if scale is not None:
        ch.update({n: getattr(nz, n) * scale for n in _NOISE_SDS})
    return dataclasses.replace(nz, **ch)


def _initial(init: InitialState, ch: dict[str, Any]) -> InitialState:
    ch = dict(ch)
    off, direction = ch.pop("offset_m", None), ch.pop("offset_direction_deg", None)
    if off is not None or direction is not None:
        ch["north_m"], ch["east_m"] = _polar(init.north_m, init.east_m, off, direction)
    return dataclasses.replace(init, **ch)


def _actuators(a: ActuatorParams, ch: dict[str, Any]) -> ActuatorParams:
    ch = dict(ch)
    both = ch.pop("motor_time_constant_s", None)
    if both is not None:
        ch["motor_time_constant_up_s"] = ch["motor_time_constant_down_s"] = both
    return dataclasses.replace(a, **ch)


def _gains(g: DscGains, ch: dict[str, Any]) -> DscGains:
    top: dict[str, Any] = {}
    axes: dict[str, dict[str, Any]] = {}
    for key, value in ch.items():
        head, _, field = key.partition(".")
        if field:
            for member in _AXIS_GROUPS[head]:
                axes.setdefault(member, {})[field] = value
        elif head == "tau_s":
            top["tau_theta_s"] = top["tau_phi_s"] = value
        else:
            top[head] = value
    for axis, fields in axes.items():
        top[axis] = dataclasses.replace(getattr(g, axis), **fields)
    return dataclasses.replace(g, **top)


def base_value(base: Scenario, path: str) -> Any:
    """The value ``path`` has in ``base`` (for marking the nominal point in plots)."""
    section, _, rest = path.partition(".")
    if section in CONTROLLER_SECTIONS:
        kind = CONTROLLER_SECTIONS[section]
        table = base.controller.gains_table if base.controller.kind == kind else None
        gains = load_gains(resolve_controller(kind), table)
        return value_at(gains, tuple(rest.split(".")))
    return _BASE_VALUES[section](base, rest)


def _polar_base(n: float, e: float, rest: str, speed: str, direction: str) -> float | None:
    if rest == speed:
        return math.hypot(n, e)
    if rest == direction:
        return math.degrees(math.atan2(e, n))
    return None


def _wind_base(base: Scenario, rest: str) -> Any:
    w = base.wind
    polar = _polar_base(w.north_m_s, w.east_m_s, rest, "speed_m_s", "direction_deg")
    return polar if polar is not None else getattr(w, rest)


def _initial_base(base: Scenario, rest: str) -> Any:
    i = base.initial
    polar = _polar_base(i.north_m, i.east_m, rest, "offset_m", "offset_direction_deg")
    return polar if polar is not None else getattr(i, rest)


def _sensors_base(base: Scenario, rest: str) -> Any:
    head, _, field = rest.partition(".")
    if not field:
        return base.sensors.suite.position_source.value
    return getattr(getattr(base.sensors.suite, head), field)


def _actuators_base(base: Scenario, rest: str) -> Any:
    a = base.actuators
    return a.motor_time_constant_up_s if rest == "motor_time_constant_s" else getattr(a, rest)


def _dsc_gains_base(base: Scenario, rest: str) -> Any:
    head, _, field = rest.partition(".")
    if field:
        return getattr(getattr(base.gains, _AXIS_GROUPS[head][0]), field)
    return base.gains.tau_theta_s if head == "tau_s" else getattr(base.gains, head)


_BASE_VALUES: dict[str, Callable[[Scenario, str], Any]] = {
    "scenario": lambda base, rest: getattr(base.run, rest),
    "plant": lambda base, rest: getattr(base.plant_uncertainty, rest),
    "wind": _wind_base,
    "noise": lambda base, rest: 1.0 if rest == "scale" else getattr(base.noise, rest),
    "sensors": _sensors_base,
    "estimator": lambda base, rest: getattr(base.estimator, rest),
    "actuators": _actuators_base,
    "initial": _initial_base,
    DSC_SECTION: _dsc_gains_base,
}


def describe() -> list[tuple[str, str, str]]:
    """(path, expected, meaning) rows, for ``--list-params`` and docs/sweeps.md."""
    return [(p.path, p.expected() + (" ([fixed] only)" if p.fixed_only else ""), p.doc) for p in PARAMS.values()]

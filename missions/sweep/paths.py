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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from autopilot.control.dsc import AxisGains, DscGains
from autopilot.estimator import EstimatorParams
from dscquad.parameters import ParamError
from missions.scenario import InitialState, PlantUncertainty, RunSettings, Scenario, sensor_rate_problem
from sitl.esc import ActuatorParams
from sitl.sensor_suite import PositionSource, SensorSuiteParams
from sitl.sensors import NoiseParams
from sitl.wind import WIND_KINDS, WindParams

#: Value kinds a parameter can have.
FLOAT, INT, BOOL, STR = "float", "int", "bool", "str"

_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
_AXIS_GROUPS: dict[str, tuple[str, ...]] = {**{a: (a,) for a in _AXES}, "xy": ("x", "y"), "attitude": ("roll", "pitch")}
_NOISE_SDS = tuple(f.name for f in dataclasses.fields(NoiseParams) if f.name not in ("enabled", "seed"))


@dataclass(frozen=True)
class ParamInfo:
    """One path a sweep may set: its kind, unit, valid range and meaning."""

    path: str
    kind: str
    unit: str
    lo: float | None
    hi: float | None
    doc: str
    lo_open: bool = False
    fixed_only: bool = False
    choices: tuple[str, ...] = ()

    def expected(self) -> str:
        if self.kind == BOOL:
            return "true or false"
        if self.kind == STR:
            return f"one of {list(self.choices)}" if self.choices else "a string"
        noun = "an integer" if self.kind == INT else "a number"
        if self.lo is None or self.hi is None:
            return noun
        lo = "(" if self.lo_open else "["
        a, b = (f"{int(v)}" if self.kind == INT else f"{v:g}" for v in (self.lo, self.hi))
        unit = "" if self.unit == "1" else self.unit
        return f"{noun} in {lo}{a}, {b}] {unit}".rstrip()

    def check(self, value: Any, where: str) -> Any:
        """The value converted to the parameter's kind; ParamError naming ``where`` if it is wrong."""
        if self.kind == BOOL:
            if not isinstance(value, bool):
                raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
            return value
        if self.kind == STR:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
        if self.kind == INT:
            if isinstance(value, float):
                if not value.is_integer():
                    raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
                value = int(value)
        else:
            value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            raise ParamError(f"{where} = {value!r}: expected {self.expected()}")
        if self.hi is not None and value > self.hi:
            raise ParamError(f"{where} = {value!r}: expected {self.expected()}")
        return value


def _float_info(path: str, m: Mapping[str, Any]) -> ParamInfo:
    """The path of a float field declared with :func:`dscquad.parameters.param` (its metadata ``m``)."""
    return ParamInfo(path, FLOAT, m["unit"], m["lo"], m["hi"], m["doc"], m["lo_open"])


def _from_field(path: str, cls: type, name: str) -> ParamInfo:
    for f in dataclasses.fields(cls):
        if f.name == name:
            return _float_info(path, f.metadata)
    raise KeyError(name)


#: The sensor tables of ``[sensors]`` (each a dataclass of SensorSuiteParams).
SENSOR_TABLES = ("imu", "gps", "rtk", "mocap", "baro", "mag")
#: Paths that only a sensor-level base scenario uses.
SENSOR_LEVEL_SECTIONS = ("sensors", "estimator")


def _fields_of(prefix: str, obj: Any) -> list[ParamInfo]:
    """One path per float, int or bool field of the dataclass instance ``obj`` (enums have no path)."""
    out = []
    for f in dataclasses.fields(obj):
        value, m = getattr(obj, f.name), f.metadata
        path = f"{prefix}.{f.name}"
        if isinstance(value, bool):
            out.append(ParamInfo(path, BOOL, "", None, None, m.get("doc", f.name.replace("_", " "))))
        elif isinstance(value, int) and not isinstance(value, enum.Enum):
            lo, hi = (m["lo"], m["hi"]) if m else (0, 2**63 - 1)
            out.append(ParamInfo(path, INT, m.get("unit", ""), lo, hi, m.get("doc", f.name.replace("_", " "))))
        elif isinstance(value, float) and m:
            out.append(_float_info(path, m))
    return out


def _registry() -> dict[str, ParamInfo]:
    reg: dict[str, ParamInfo] = {}

    def add(info: ParamInfo) -> None:
        reg[info.path] = info

    for name in ("duration_s", "dt_s"):
        add(dataclasses.replace(_from_field(f"scenario.{name}", RunSettings, name), fixed_only=True))
    for name in ("mass_scale", "inertia_scale"):
        add(_from_field(f"plant.{name}", PlantUncertainty, name))
    add(ParamInfo("wind.kind", STR, "", None, None, "wind field kind", choices=WIND_KINDS))
    for name in ("north_m_s", "east_m_s", "down_m_s", "onset_s", "gust_duration_s"):
        add(_from_field(f"wind.{name}", WindParams, name))
    add(ParamInfo("wind.speed_m_s", FLOAT, "m/s", 0.0, 100.0, "horizontal wind speed (polar form)"))
    add(
        ParamInfo(
            "wind.direction_deg", FLOAT, "deg", -360.0, 360.0, "direction the wind blows towards, clockwise from north"
        )
    )
    add(ParamInfo("noise.enabled", BOOL, "", None, None, "sensor noise on"))
    add(ParamInfo("noise.seed", INT, "", 0, 2**63 - 1, "noise generator seed"))
    for name in _NOISE_SDS:
        add(_from_field(f"noise.{name}", NoiseParams, name))
    add(ParamInfo("noise.scale", FLOAT, "1", 0.0, 1e3, "every noise SD of the base scenario times this"))
    for f in dataclasses.fields(InitialState):
        add(_from_field(f"initial.{f.name}", InitialState, f.name))
    add(ParamInfo("initial.offset_m", FLOAT, "m", 0.0, 1e4, "horizontal start offset from the origin (polar form)"))
    add(
        ParamInfo(
            "initial.offset_direction_deg", FLOAT, "deg", -360.0, 360.0, "direction of the start offset, from north"
        )
    )
    for group, members in _AXIS_GROUPS.items():
        for f in dataclasses.fields(AxisGains):
            info = _from_field(f"gains.{group}.{f.name}", AxisGains, f.name)
            if len(members) > 1:
                info = dataclasses.replace(info, doc=f"{info.doc}, axes {' and '.join(members)} together")
            add(info)
    for name in ("tau_theta_s", "tau_phi_s", "max_tilt_rad"):
        add(_from_field(f"gains.{name}", DscGains, name))
    tau = _from_field("gains.tau_s", DscGains, "tau_theta_s")
    add(dataclasses.replace(tau, doc="DSC time constant: tau_theta and tau_phi together (eq. 9)"))
    for info in _fields_of("actuators", ActuatorParams()):
        add(info)
    lag = _from_field("actuators.motor_time_constant_s", ActuatorParams, "motor_time_constant_up_s")
    add(dataclasses.replace(lag, doc="motor lag time constant, rising and falling together (0: the ideal motor)"))
    sources = tuple(p.value for p in PositionSource)
    doc = "what tells the vehicle where it is"
    add(ParamInfo("sensors.position_source", STR, "", None, None, doc, choices=sources))
    suite = SensorSuiteParams()
    for info in _fields_of("sensors", suite):  # baro_enabled, mag_enabled
        add(info)
    for table in SENSOR_TABLES:
        for info in _fields_of(f"sensors.{table}", getattr(suite, table)):
            add(info)
    for info in _fields_of("estimator", EstimatorParams()):
        add(info)
    return reg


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


def apply(base: Scenario, values: Mapping[str, Any]) -> Scenario:
    """``base`` with ``values`` (path -> value, already checked by :func:`lookup`/``check``) applied.

    Raises ParamError (from the scenario dataclasses) if the combination is invalid.
    """
    sections: dict[str, dict[str, Any]] = {}
    for path, value in values.items():
        section, _, rest = path.partition(".")
        sections.setdefault(section, {})[rest] = value
    sc = base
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
    if section == "scenario":
        return getattr(base.run, rest)
    if section == "plant":
        return getattr(base.plant_uncertainty, rest)
    if section == "wind":
        w = base.wind
        if rest == "speed_m_s":
            return math.hypot(w.north_m_s, w.east_m_s)
        if rest == "direction_deg":
            return math.degrees(math.atan2(w.east_m_s, w.north_m_s))
        return getattr(w, rest)
    if section == "noise":
        return 1.0 if rest == "scale" else getattr(base.noise, rest)
    if section == "sensors":
        head, _, field = rest.partition(".")
        if not field:
            return base.sensors.suite.position_source.value
        return getattr(getattr(base.sensors.suite, head), field)
    if section == "estimator":
        return getattr(base.estimator, rest)
    if section == "actuators":
        a = base.actuators
        return a.motor_time_constant_up_s if rest == "motor_time_constant_s" else getattr(a, rest)
    if section == "initial":
        i = base.initial
        if rest == "offset_m":
            return math.hypot(i.north_m, i.east_m)
        if rest == "offset_direction_deg":
            return math.degrees(math.atan2(i.east_m, i.north_m))
        return getattr(i, rest)
    head, _, field = rest.partition(".")
    if field:
        return getattr(getattr(base.gains, _AXIS_GROUPS[head][0]), field)
    return base.gains.tau_theta_s if head == "tau_s" else getattr(base.gains, head)


def describe() -> list[tuple[str, str, str]]:
    """(path, expected, meaning) rows, for ``--list-params`` and docs/sweeps.md."""
    return [(p.path, p.expected() + (" ([fixed] only)" if p.fixed_only else ""), p.doc) for p in PARAMS.values()]

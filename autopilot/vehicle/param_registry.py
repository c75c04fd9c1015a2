"""The vehicle's parameters as a flat, named registry (what the parameter protocol serves).

Each parameter has a name (at most 16 characters, PX4 names where PX4 has the
same parameter), a unit, a valid range and a default.  Three groups:

* the controller's gains, made from its Gains dataclass
  (:mod:`autopilot.vehicle.gain_params`).  For the paper's cascade
  ``DSC_<AXIS>_<LAM|ETA1|ETA2|C>`` for X, Y, Z, ROLL, PITCH, YAW, plus
  ``DSC_TAU_THETA``, ``DSC_TAU_PHI`` and ``DSC_MAX_TILT`` (ranges from
  :class:`autopilot.control.dsc.AxisGains` / ``DscGains``); for the PID its
  PX4 names (``MPC_XY_P``, ``MC_ROLLRATE_P``...), for backstepping ``BS_*``;
* the nominal model, ``NOM_*`` (ranges from :class:`dscquad.quadrotor.QuadrotorParams`);
* flight and failsafe settings with PX4's names and meanings (``MIS_TAKEOFF_ALT``,
  ``MPC_XY_CRUISE``, ``COM_OF_LOSS_T``...), plus ``DSC_TEL_LOSS_T`` for the
  loss of the state telemetry this autopilot flies on.

A set outside the range (or not finite, or not a whole number for an integer
parameter, or one that makes the gains or the model invalid) raises
:class:`ParamRangeError` and leaves the value unchanged.  ``version`` counts
accepted changes; the :class:`autopilot.vehicle.Vehicle` applies gains and the
nominal model on the next control step after a change.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from autopilot.control.dsc import DscGains
from autopilot.vehicle.gain_params import GainParam, gain_params, with_value
from dscquad.parameters import Param, ParamError, ParamRangeError, UnknownParamError, ValueKind, field_param
from dscquad.quadrotor import QuadrotorParams


@dataclass(frozen=True)
class ParamSpec:
    """One vehicle parameter: its name, its descriptor (:class:`dscquad.parameters.Param`) and its default."""

    name: str
    param: Param
    default: float

    @classmethod
    def number(
        cls, name: str, unit: str, lo: float, hi: float, default: float, doc: str, lo_open: bool = False,
        integer: bool = False,
    ) -> ParamSpec:  # fmt: skip
        """A numeric parameter (an integer one when ``integer``) with the range [lo, hi] (``lo_open``: (lo, hi])."""
        kind = ValueKind.INT if integer else ValueKind.FLOAT
        return cls(name, Param(kind, unit, lo, hi, doc, lo_open), default)

    @property
    def unit(self) -> str:
        return self.param.unit

    @property
    def lo(self) -> float:
        return self.param.lo if self.param.lo is not None else -math.inf

    @property
    def hi(self) -> float:
        return self.param.hi if self.param.hi is not None else math.inf

    @property
    def doc(self) -> str:
        return self.param.doc

    @property
    def lo_open(self) -> bool:
        return self.param.lo_open

    @property
    def integer(self) -> bool:
        return self.param.integer

    def check(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParamRangeError(f"{self.name} = {value!r}: expected a finite number")
        if not self.param.contains(value):
            lo = "(" if self.lo_open else "["
            raise ParamRangeError(f"{self.name} = {value:g}: out of range {lo}{self.lo:g}, {self.hi:g}] {self.unit}")
        if self.integer and value != round(value):
            raise ParamRangeError(f"{self.name} = {value:g}: expected a whole number")


AXES = (("X", "x"), ("Y", "y"), ("Z", "z"), ("ROLL", "roll"), ("PITCH", "pitch"), ("YAW", "yaw"))
GAIN_FIELDS = (("LAM", "lam"), ("ETA1", "eta1"), ("ETA2", "eta2"), ("C", "c"))
GAIN_TOP = (("DSC_TAU_THETA", "tau_theta_s"), ("DSC_TAU_PHI", "tau_phi_s"), ("DSC_MAX_TILT", "max_tilt_rad"))
MODEL_FIELDS = (
    ("NOM_MASS", "mass_kg"),
    ("NOM_IXX", "ixx_kg_m2"),
    ("NOM_IYY", "iyy_kg_m2"),
    ("NOM_IZZ", "izz_kg_m2"),
    ("NOM_KF", "k_f_n_s2"),
    ("NOM_KM", "k_m_nm_s2"),
    ("NOM_CT", "c_t_n_s_m"),
    ("NOM_CR", "c_r_nm_s2"),
    ("NOM_ARM", "arm_m"),
    ("NOM_IR", "rotor_inertia_kg_m2"),
    ("NOM_OMEGA_MIN", "omega_min_rad_s"),
    ("NOM_OMEGA_MAX", "omega_max_rad_s"),
    ("NOM_G", "g_m_s2"),
)

#: Flight and failsafe parameters: name, unit, lo, hi, default, doc, integer.
FLIGHT_PARAMS: tuple[tuple[str, str, float, float, float, str, bool], ...] = (
    ("MIS_TAKEOFF_ALT", "m", 0.5, 100.0, 2.5, "takeoff altitude above home when the command gives none", False),
    ("MPC_XY_CRUISE", "m/s", 0.1, 10.0, 2.0, "horizontal speed of mission legs, reposition and return", False),
    ("MPC_XY_VEL_MAX", "m/s", 0.1, 15.0, 5.0, "highest horizontal speed DO_CHANGE_SPEED may ask for", False),
    ("MPC_Z_V_AUTO_UP", "m/s", 0.1, 5.0, 1.0, "climb speed in automatic modes", False),
    ("MPC_Z_V_AUTO_DN", "m/s", 0.1, 5.0, 1.0, "descent speed in automatic modes", False),
    ("MPC_ACC_HOR", "m/s^2", 0.1, 10.0, 2.0, "horizontal acceleration bound of the reference", False),
    ("MPC_ACC_UP_MAX", "m/s^2", 0.1, 10.0, 2.0, "upward acceleration bound of the reference", False),
    ("MPC_ACC_DOWN_MAX", "m/s^2", 0.1, 10.0, 1.5, "downward acceleration bound of the reference", False),
    ("MPC_JERK_AUTO", "m/s^3", 0.1, 50.0, 4.0, "jerk bound of the reference", False),
    ("MPC_LAND_SPEED", "m/s", 0.1, 3.0, 0.7, "sink rate of the final descent when landing", False),
    ("MPC_TKO_SPEED", "m/s", 0.1, 5.0, 1.0, "climb speed of a takeoff", False),
    ("MPC_YAWRAUTO_MAX", "deg/s", 1.0, 360.0, 45.0, "yaw rate bound of the reference", False),
    ("NAV_ACC_RAD", "m", 0.05, 20.0, 0.5, "default horizontal acceptance radius of a waypoint", False),
    ("NAV_MC_ALT_RAD", "m", 0.05, 20.0, 0.5, "vertical acceptance radius of a waypoint", False),
    ("RTL_RETURN_ALT", "m", 0.5, 200.0, 5.0, "lowest altitude above home of a return to launch", False),
    ("COM_DISARM_LAND", "s", -1.0, 20.0, 2.0, "disarm this long after landing (< 0: never)", False),
    ("COM_DISARM_PRFLT", "s", -1.0, 60.0, 10.0, "disarm this long after arming without takeoff (< 0: never)", False),
    ("COM_OF_LOSS_T", "s", 0.05, 60.0, 1.0, "offboard setpoints older than this are lost (then Hold)", False),
    ("COM_DL_LOSS_T", "s", 1.0, 300.0, 10.0, "ground-station heartbeats older than this: data link lost", True),
    ("NAV_DLL_ACT", "enum", 0.0, 3.0, 0.0, "on data link loss in flight: 0 none, 1 Hold, 2 Return, 3 Land", True),
    ("DSC_TEL_LOSS_T", "s", 0.01, 10.0, 0.5, "state telemetry older than this is lost (then Land when flying)", False),
    # The battery failsafe (autopilot/vehicle/battery_monitor.py; PX4's ranges and defaults, ArduCopter's actions).
    ("BAT_LOW_THR", "1", 0.12, 0.5, 0.15, "remaining charge below this: low battery (PX4 BAT_LOW_THR)", False),
    ("BAT_CRIT_THR", "1", 0.05, 0.5, 0.07, "remaining charge below this: critical (PX4 BAT_CRIT_THR)", False),
    ("BAT_EMERGEN_THR", "1", 0.03, 0.5, 0.05, "remaining charge below this: emergency (PX4 BAT_EMERGEN_THR)", False),
    (
        "COM_LOW_BAT_ACT",
        "enum",
        0.0,
        3.0,
        0.0,
        "PX4: 0 warn, 1 Return at critical, 2 Land at critical, 3 Return at critical and Land at emergency",
        True,
    ),
    (
        "BATT_FS_LOW_ACT",
        "enum",
        0.0,
        5.0,
        0.0,
        "ArduPilot, at low: 0 none, 1 Land, 2 RTL, 3 SmartRTL/RTL, 4 SmartRTL/Land, 5 Terminate",
        True,
    ),
    ("BATT_FS_CRT_ACT", "enum", 0.0, 5.0, 0.0, "ArduPilot, at critical: as BATT_FS_LOW_ACT", True),
    # PX4's geofence parameters (src/modules/navigator/geofence_params.c), defaults and ranges as PX4's.
    ("GF_ACTION", "enum", 0, 5, 2, "on a geofence breach: 0 none, 1 warn, 2 Hold, 3 Return, 4 terminate, 5 Land", True),
    ("GF_MAX_HOR_DIST", "m", 0.0, 10000.0, 0.0, "largest horizontal distance from home (0: no limit)", False),
    ("GF_MAX_VER_DIST", "m", 0.0, 1000.0, 0.0, "largest height above home (0: no limit)", False),
    # PX4's stick parameters (mc_pos_control, manual_control, commander params; PX4 v1.15 defaults and ranges).
    ("MPC_VEL_MANUAL", "m/s", 3.0, 20.0, 10.0, "horizontal speed at full stick in Position mode", False),
    ("MPC_Z_VEL_MAX_UP", "m/s", 0.5, 8.0, 3.0, "climb rate at full throttle in Position and Altitude", False),
    ("MPC_Z_VEL_MAX_DN", "m/s", 0.5, 4.0, 1.5, "descent rate at zero throttle in Position and Altitude", False),
    ("MPC_ACC_HOR_MAX", "m/s^2", 2.0, 15.0, 5.0, "horizontal acceleration of the stick velocity in Position", False),
    ("MPC_MAN_TILT_MAX", "deg", 1.0, 90.0, 35.0, "tilt at full stick in Altitude and Stabilized", False),
    ("MPC_MAN_Y_MAX", "deg/s", 0.0, 400.0, 150.0, "yaw rate at full stick", False),
    ("MAN_DEADZONE", "norm", 0.0, 1.0, 0.1, "stick dead zone (fraction of full stick) around the centre", False),
    ("MPC_XY_MAN_EXPO", "norm", 0.0, 1.0, 0.6, "expo of the horizontal sticks (0 linear, 1 cubic)", False),
    ("MPC_Z_MAN_EXPO", "norm", 0.0, 1.0, 0.6, "expo of the throttle stick (0 linear, 1 cubic)", False),
    ("MPC_YAW_EXPO", "norm", 0.0, 1.0, 0.6, "expo of the yaw stick (0 linear, 1 cubic)", False),
    ("COM_RC_LOSS_T", "s", 0.0, 35.0, 0.5, "sticks older than this are lost (once sticks were seen)", False),
    ("NAV_RCL_ACT", "enum", 0, 6, 2, "on stick loss: 0 none, 1 Hold, 2 Return, 3 Land, 5 terminate, 6 disarm", True),
    ("COM_RCL_EXCEPT", "bitmask", 0, 7, 0, "stick loss ignored in: bit 0 Mission, bit 1 Hold, bit 2 Offboard", True),
)


_MODEL_FIELDS = {f.name: f for f in dataclasses.fields(QuadrotorParams)}


def _other_specs() -> list[ParamSpec]:
    """The nominal model's and the flight parameters (the same whatever the controller)."""
    out: list[ParamSpec] = []
    nominal = QuadrotorParams()
    for name, field in MODEL_FIELDS:
        p = field_param(_MODEL_FIELDS[field], float, "nominal ")
        assert p is not None  # every field of QuadrotorParams is declared with param()
        out.append(ParamSpec(name, p, getattr(nominal, field)))
    for name, unit, lo, hi, default, doc, integer in FLIGHT_PARAMS:
        out.append(ParamSpec.number(name, unit, lo, hi, default, doc, integer=integer))
    return out


def _gain_specs(gains: tuple[GainParam, ...]) -> list[ParamSpec]:
    return [ParamSpec(g.name, g.param, g.default) for g in gains]


def _specs(gain_specs: list[ParamSpec]) -> list[ParamSpec]:
    out = gain_specs + _other_specs()
    for s in out:
        if len(s.name) > 16:  # pragma: no cover - a programming error
            raise AssertionError(f"parameter name {s.name!r} is longer than 16 characters")
    names = [s.name for s in out]
    if len(set(names)) != len(names):  # pragma: no cover - gain_params avoids the reserved names
        raise AssertionError(f"parameter names repeat: {sorted({n for n in names if names.count(n) > 1})}")
    return out


#: Names a controller's gain may not take (gain_params falls back to PREFIX_FIELD for them).
RESERVED_NAMES: tuple[str, ...] = tuple(s.name for s in _other_specs())
_DSC_GAINS = gain_params(DscGains, "DSC", RESERVED_NAMES)
#: The parameters of a vehicle flown by the paper's cascade (DSC_X_LAM ... DSC_MAX_TILT first).
SPECS: tuple[ParamSpec, ...] = tuple(_specs(_gain_specs(_DSC_GAINS)))
_INDEX = {s.name: i for i, s in enumerate(SPECS)}


@dataclass(frozen=True)
class _Layout:
    """The parameters of one kind of vehicle: specs in index order, their index, and which are gains."""

    specs: tuple[ParamSpec, ...]
    index: dict[str, int]
    gains: dict[str, GainParam]
    """Gain parameter name -> where it is in the Gains object."""


_DSC_LAYOUT = _Layout(SPECS, _INDEX, {g.name: g for g in _DSC_GAINS})


def _layout_for(gains_type: type, prefix: str | None) -> _Layout:
    if gains_type is DscGains and prefix in (None, "DSC"):
        return _DSC_LAYOUT
    return _cached_layout(gains_type, prefix or "CTL")


@functools.lru_cache(maxsize=32)
def _cached_layout(gains_type: type, prefix: str) -> _Layout:
    gps = gain_params(gains_type, prefix, RESERVED_NAMES)
    specs = tuple(_specs(_gain_specs(gps)))
    return _Layout(specs, {s.name: i for i, s in enumerate(specs)}, {g.name: g for g in gps})


class _ClassOrInstance:
    """A method that reads the instance's layout, or the DSC layout when called on the class.

    ``VehicleParams.names()`` (the DSC vehicle's parameters) has always worked on the class;
    ``params.names()`` gives those of that vehicle's controller.
    """

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.__doc__ = fn.__doc__

    def __get__(self, obj: Any, cls: type | None = None) -> Callable[..., Any]:
        return functools.partial(self.fn, obj._layout if obj is not None else _DSC_LAYOUT)


class VehicleParams:
    """Named values with ranges; the current gains and nominal model are built from them."""

    def __init__(
        self, nominal: QuadrotorParams | None = None, gains: Any | None = None, *, prefix: str | None = None
    ) -> None:
        """``gains``: any controller's Gains (default the DSC cascade's); ``prefix`` names its parameters."""
        self.gains: Any = gains if gains is not None else DscGains()
        self.nominal = nominal if nominal is not None else QuadrotorParams()
        self._layout = _layout_for(type(self.gains), prefix)
        specs = self._layout.specs
        self._values = [s.default for s in specs]
        index = self._layout.index
        for g in self._layout.gains.values():
            self._values[index[g.name]] = gain_value(self.gains, g)
        for name, field in MODEL_FIELDS:
            self._values[index[name]] = float(getattr(self.nominal, field))
        self.version = 0

    # -- lookup --------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._layout.specs)

    def __iter__(self) -> Iterator[tuple[str, float]]:
        return iter(zip((s.name for s in self._layout.specs), self._values))

    def __contains__(self, name: object) -> bool:
        return name in self._layout.index

    @property
    def gain_names(self) -> list[str]:
        """The names of the controller's gains (the first parameters)."""
        n = len(self._layout.specs) - len(RESERVED_NAMES)
        return [s.name for s in self._layout.specs[:n]]

    @_ClassOrInstance
    def names(layout: _Layout) -> list[str]:  # noqa: N805 - the layout, from the instance or the class
        return [s.name for s in layout.specs]

    @_ClassOrInstance
    def index(layout: _Layout, name: str) -> int:  # noqa: N805
        try:
            return layout.index[name]
        except KeyError:
            raise UnknownParamError(name) from None

    @_ClassOrInstance
    def spec(layout: _Layout, name_or_index: str | int) -> ParamSpec:  # noqa: N805
        if isinstance(name_or_index, int):
            if not 0 <= name_or_index < len(layout.specs):
                raise UnknownParamError(name_or_index)
            return layout.specs[name_or_index]
        try:
            return layout.specs[layout.index[name_or_index]]
        except KeyError:
            raise UnknownParamError(name_or_index) from None

    def get(self, name: str) -> float:
        i: int = self.index(name)
        return self._values[i]

    def __getitem__(self, name: str) -> float:
        return self.get(name)

    # -- change --------------------------------------------------------------
    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` (checked); returns the value now held.

        Raises :class:`ParamRangeError` (value unchanged) or :class:`UnknownParamError`.
        """
        i = self.index(name)
        s = self._layout.specs[i]
        s.check(value)
        value = float(value)
        gains, nominal = self.gains, self.nominal
        gain = self._layout.gains.get(name)
        try:
            if gain is not None:
                gains = with_value(self.gains, gain, value)
            elif name.startswith("NOM_"):
                field = dict(MODEL_FIELDS)[name]
                changes: dict[str, Any] = {field: value}
                nominal = dataclasses.replace(self.nominal, **changes)
        except ParamError as exc:
            raise ParamRangeError(f"{name} = {value:g}: {exc}") from None
        if nominal is not self.nominal:
            _check_can_hover(name, value, nominal)
        self.gains, self.nominal = gains, nominal
        if self._values[i] != value:
            self._values[i] = value
            self.version += 1
        return value


def _check_can_hover(name: str, value: float, m: QuadrotorParams) -> None:
    """Refuse a nominal model whose hover speed sqrt(m g / (4 k_f)) lies outside its motors' range: in range
    one by one, NOM_KF = 1 or NOM_MASS = 1e-45 leave no speed to hover at, and the vehicle fell."""
    hover = math.sqrt(m.mass_kg * m.g_m_s2 / (4.0 * m.k_f_n_s2))
    if not m.omega_min_rad_s < hover < m.omega_max_rad_s:
        raise ParamRangeError(
            f"{name} = {value:g}: the nominal model would hover at {hover:.3g} rad/s, outside its motors' "
            f"{m.omega_min_rad_s:g}..{m.omega_max_rad_s:g} rad/s: it cannot fly"
        )


def gain_value(gains: Any, g: GainParam) -> float:
    """The value of gain parameter ``g`` in ``gains`` (a bool is 0 or 1)."""
    obj = gains
    for name in g.path:
        obj = getattr(obj, name)
    return float(obj)

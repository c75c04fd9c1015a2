"""A controller's gains as vehicle parameters: names, units and ranges from its Gains dataclass.

Every numeric leaf of the Gains dataclass (a field declared with
:func:`dscquad.parameters.param`, in nested dataclasses too) and every bool
field becomes one parameter, in field order:

* **PX4 names where the Gains give them**: a field whose doc ends with an
  upper-case parameter name in parentheses, ``"roll-rate P (MC_ROLLRATE_P)"``,
  is served under that name (:class:`autopilot.control.pid.PidGains` does this
  for every gain), unless a flight or model parameter already has it;
* **otherwise** ``PREFIX_PATH``: the controller's prefix (a built-in's
  declared ``param_prefix``: ``DSC``, ``BS`` for backstepping, ``CFB``, ``PID``;
  a user's class may set ``param_prefix``, else it is made from its ``kind``),
  then the field names upper-cased without their unit suffix: ``DscGains.x.lam``
  is ``DSC_X_LAM``, ``tau_theta_s`` is ``DSC_TAU_THETA``, ``max_tilt_rad`` is
  ``DSC_MAX_TILT``.

Names are at most 16 characters (MAVLink's ``param_id``): a longer one is cut
to 16 and, if that collides, its end is replaced by a number.  A bool is an
integer parameter, 0 or 1.  Units, ranges and defaults are the dataclass's;
so is every value, which is why PID's names are PX4's but its units are
physical (docs/controllers.md, docs/vehicle.md).

>>> from autopilot.control.dsc import DscGains
>>> [p.name for p in gain_params(DscGains, "DSC")][:5], gain_params(DscGains, "DSC")[-1].name
(['DSC_X_LAM', 'DSC_X_ETA1', 'DSC_X_ETA2', 'DSC_X_C', 'DSC_Y_LAM'], 'DSC_MAX_TILT')
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any, get_type_hints

from autopilot.control.declaration import ControllerDeclaration
from dscquad.parameters import Param, ParamError, ValueKind, field_param

#: MAVLink's param_id holds 16 characters.
MAX_NAME = 16
_PX4_NAME = re.compile(r"\(([A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+)\)\s*$")
_UNIT_SUFFIXES = (
    "_rad_s2", "_rad_s", "_deg_s", "_m_s2", "_m_s", "_kg_m2", "_n_s2", "_nm_s2",
    "_rad", "_deg", "_hz", "_frac", "_nm", "_kg", "_m", "_n", "_s",
)  # fmt: skip


@dataclass(frozen=True)
class GainParam:
    """One gain as a parameter: its name, the field path into the Gains object, its descriptor, its default."""

    name: str
    path: tuple[str, ...]
    param: Param
    default: float

    @property
    def integer(self) -> bool:
        return self.param.integer

    @property
    def boolean(self) -> bool:
        return self.param.kind is ValueKind.BOOL


def prefix_for(cls: Any) -> str:
    """The parameter prefix of a controller class: its ``param_prefix``, a built-in's, or made from its kind.

    >>> class Mine:
    ...     kind = "my-pd"
    >>> prefix_for(Mine)
    'MY_PD'
    """
    declared = getattr(cls, "declaration", None)
    if isinstance(declared, ControllerDeclaration) and declared.kind == getattr(cls, "kind", None):
        return declared.param_prefix  # a built-in's (not inherited by a user's subclass of another kind)
    explicit = getattr(cls, "param_prefix", None)
    if isinstance(explicit, str) and explicit:
        return explicit.upper()
    kind = str(getattr(cls, "kind", "CTL"))
    made = re.sub(r"[^A-Z0-9]+", "_", kind.upper()).strip("_")[:6].rstrip("_")
    return made or "CTL"


def _short(field_name: str) -> str:
    for suffix in _UNIT_SUFFIXES:
        if field_name.endswith(suffix) and len(field_name) > len(suffix):
            return field_name[: -len(suffix)].upper()
    return field_name.upper()


def leaves(cls: type, path: tuple[str, ...] = (), doc_prefix: str = "") -> list[tuple[tuple[str, ...], Param]]:
    """(path, descriptor) of every exposed leaf of the Gains dataclass ``cls``, in field order: each field
    declared with :func:`dscquad.parameters.param` and each bool (unit ``bool``, 0 or 1), nested ones too."""
    out: list[tuple[tuple[str, ...], Param]] = []
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name)
        here = (*path, f.name)
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            axis = f"{f.name} axis" if hint.__name__ == "AxisGains" else f.name
            out += leaves(hint, here, f"{doc_prefix}{axis}: ")
        elif "unit" in f.metadata:
            p = field_param(f, hint, doc_prefix)
            if p is not None:
                out.append((here, p))
        elif hint is bool:
            doc = doc_prefix + str(f.metadata.get("doc", f"{f.name} (0: false, 1: true)"))
            out.append((here, Param(ValueKind.BOOL, "bool", 0.0, 1.0, doc)))
    return out


def value_at(gains: Any, path: tuple[str, ...]) -> float:
    obj = gains
    for name in path:
        obj = getattr(obj, name)
    return float(obj)


@functools.lru_cache(maxsize=64)
def gain_params(gains_type: type, prefix: str, reserved: Collection[str] = ()) -> tuple[GainParam, ...]:
    """The parameters of ``gains_type`` (defaults from ``gains_type()``), avoiding the ``reserved`` names.

    ``reserved`` must be hashable (a tuple or frozenset) for the cache.
    """
    try:
        defaults = gains_type()
    except TypeError:  # a Gains without defaults for every field: the parameters start at 0 until set
        defaults = None
    taken = set(reserved)
    out: list[GainParam] = []
    for path, p in leaves(gains_type):
        px4 = _PX4_NAME.search(p.doc)
        name = px4.group(1) if px4 else ""
        if not name or len(name) > MAX_NAME or name in taken:
            name = "_".join((prefix, *(_short(p) for p in path)))
        name = _unique(name, taken)
        taken.add(name)
        default = value_at(defaults, path) if defaults is not None else 0.0
        out.append(GainParam(name, path, p, default))
    return tuple(out)


def _unique(name: str, taken: set[str]) -> str:
    name = name[:MAX_NAME]
    k = 2
    candidate = name
    while candidate in taken:
        tail = str(k)
        candidate = name[: MAX_NAME - len(tail)] + tail
        k += 1
    return candidate


def with_value(gains: Any, param: GainParam, value: float) -> Any:
    """``gains`` with ``param`` set to ``value`` (already range-checked); ParamError if the gains refuse it."""
    leaf: Any = (value != 0.0) if param.boolean else (int(value) if param.integer else float(value))
    return _replace(gains, param.path, leaf)


def _replace(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    head = path[0]
    if len(path) > 1:
        value = _replace(getattr(obj, head), path[1:], value)
    try:
        return dataclasses.replace(obj, **{head: value})
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ParamError):
            raise
        raise ParamError(f"{type(obj).__name__}.{head}: {exc}") from None

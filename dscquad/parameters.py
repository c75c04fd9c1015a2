"""Frozen parameter dataclasses with a unit and a valid range per field.

Every parameter set in dscquad is a ``@dataclass(frozen=True)`` whose fields
are declared with :func:`param`.  :func:`load` builds one from a mapping (a
TOML table) and refuses, with a :class:`ParamError` naming the source, the
key and what was expected:

* an unknown key,
* a missing key (no silent defaults unless the field declares one),
* a wrong type (bool is not a number; ints are accepted for floats),
* a value outside the declared range, or not finite.

Ranges are also checked at construction time (``__post_init__`` calls
:func:`check`), so an object that exists is always valid.

:class:`Param` is the one parameter descriptor: a field's value kind, unit,
range and meaning, read from a dataclass field by :func:`field_param` (or
written directly for a parameter no dataclass holds).  The vehicle's parameter
table (``autopilot.vehicle.param_registry.ParamSpec``), a controller's gains
as parameters (``autopilot.vehicle.gain_params.GainParam``) and a sweep's paths
(``missions.sweep.paths.ParamInfo``) each name one and check values with it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar, get_type_hints

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")

_MISSING = dataclasses.MISSING


class ParamError(ValueError):
    """A parameter file or table is wrong; the message says where and why."""


class ParamRangeError(ParamError):
    """A parameter set was refused; the message says why.  The value is unchanged.

    In the kernel (with :class:`UnknownParamError`) because a ground station's side
    and the vehicle's parameter table (``autopilot.vehicle.param_registry``) both raise it.
    """


class UnknownParamError(KeyError):
    """No parameter has that name or index."""


class ValueKind(enum.StrEnum):
    """What a parameter's value is (a str enum: ``ValueKind.FLOAT == "float"``)."""

    FLOAT = "float"
    INT = "int"
    BOOL = "bool"
    STR = "str"


@dataclass(frozen=True)
class Param:
    """One parameter: its value kind, unit, valid range (``lo``/``hi``, None: unbounded) and meaning.

    >>> p = Param(ValueKind.FLOAT, "m", 0.0, 2.0, "a length", lo_open=True)
    >>> p.expected(), p.convert(1, "x"), p.contains(0.0)
    ('a number in (0, 2] m', 1.0, False)
    """

    kind: ValueKind
    unit: str
    lo: float | None
    hi: float | None
    doc: str
    lo_open: bool = False
    choices: tuple[str, ...] = ()

    @property
    def integer(self) -> bool:
        """An integer on the wire (a bool is 0 or 1)."""
        return self.kind in (ValueKind.INT, ValueKind.BOOL)

    def contains(self, value: float) -> bool:
        """``value`` is finite and inside the range."""
        if not math.isfinite(value):
            return False
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return self.hi is None or value <= self.hi

    def expected(self) -> str:
        """What a value must be, for messages: ``a number in [0, 2] m``, ``true or false``..."""
        if self.kind is ValueKind.BOOL:
            return "true or false"
        if self.kind is ValueKind.STR:
            return f"one of {list(self.choices)}" if self.choices else "a string"
        noun = "an integer" if self.kind is ValueKind.INT else "a number"
        if self.lo is None or self.hi is None:
            return noun
        lo = "(" if self.lo_open else "["
        a, b = (f"{int(v)}" if self.kind is ValueKind.INT else f"{v:g}" for v in (self.lo, self.hi))
        unit = "" if self.unit == "1" else self.unit
        return f"{noun} in {lo}{a}, {b}] {unit}".rstrip()

    def convert(self, value: Any, where: str) -> Any:
        """``value`` as this parameter's kind (an int for a float, a whole float for an int), range-checked;
        :class:`ParamError` naming ``where`` if it is wrong."""
        if self.kind is ValueKind.BOOL or self.kind is ValueKind.STR:
            ok = isinstance(value, bool) if self.kind is ValueKind.BOOL else _is_choice(value, self.choices)
            if not ok:
                raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
        if self.kind is ValueKind.INT and isinstance(value, float):
            if not value.is_integer():
                raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
            value = int(value)
        elif self.kind is ValueKind.FLOAT:
            value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{where}: expected {self.expected()}, got {value!r}")
        if not self.contains(value):
            raise ParamError(f"{where} = {value!r}: expected {self.expected()}")
        return value


def _is_choice(value: Any, choices: tuple[str, ...]) -> bool:
    return isinstance(value, str) and (not choices or value in choices)


def field_param(f: dataclasses.Field[Any], hint: Any, doc_prefix: str = "") -> Param | None:
    """The :class:`Param` of a dataclass field: one declared with :func:`param` (a float, or an int when
    ``hint`` is int), a bool, or an int without a range (0 up); None for any other field (enums, strings,
    nested dataclasses)."""
    meta = f.metadata
    if "unit" in meta:
        kind = ValueKind.INT if hint is int else ValueKind.FLOAT
        return Param(kind, str(meta["unit"]), meta["lo"], meta["hi"], doc_prefix + str(meta["doc"]), meta["lo_open"])
    doc = doc_prefix + str(meta.get("doc", f.name.replace("_", " ")))
    if hint is bool:
        return Param(ValueKind.BOOL, "", None, None, doc)
    if hint is int:
        return Param(ValueKind.INT, "", 0, 2**63 - 1, doc)
    return None


def param(
    unit: str,
    lo: float,
    hi: float,
    doc: str,
    default: Any = _MISSING,
    *,
    lo_open: bool = False,
) -> Any:
    """Declare a numeric field with its unit and valid range [lo, hi].

    ``lo_open`` makes the lower bound strict (lo < value).
    """
    meta = {"unit": unit, "lo": lo, "hi": hi, "doc": doc, "lo_open": lo_open}
    if default is _MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def spec(cls: type, name: str) -> Mapping[str, Any]:
    """The metadata (unit, lo, hi, doc) of one field."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata
    raise KeyError(name)


def _expected(meta: Mapping[str, Any]) -> str:
    lo = "(" if meta["lo_open"] else "["
    return f"a number in {lo}{meta['lo']}, {meta['hi']}] {meta['unit']}".rstrip()


def check(obj: Any, source: str = "") -> None:
    """Raise ParamError if any field of ``obj`` is outside its declared range."""
    cls = type(obj)
    prefix = f"{source}: " if source else ""
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if "unit" not in meta:
            continue
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{prefix}{cls.__name__}.{f.name}: expected {_expected(meta)}, got {value!r}")
        too_low = value <= meta["lo"] if meta["lo_open"] else value < meta["lo"]
        if not math.isfinite(value) or too_low or value > meta["hi"]:
            raise ParamError(f"{prefix}{f.name} = {value!r}: expected {_expected(meta)}")


def load(cls: type[T], table: Any, source: str) -> T:
    """Build ``cls`` from a mapping, validating keys, types and ranges.

    ``source`` names where the table came from, e.g. ``"nominal.toml [plant]"``.
    Nested dataclass fields are loaded recursively from sub-tables.
    """
    if not isinstance(table, Mapping):
        raise ParamError(f"{source}: expected a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = get_type_hints(cls)
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ParamError(f"{source}: unknown key {unknown[0]!r}; expected one of {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in table:
            if f.default is _MISSING and f.default_factory is _MISSING:
                raise ParamError(f"{source}: missing key {name!r} ({_describe(f, hints[name])})")
            continue
        kwargs[name] = _convert(table[name], f, hints[name], f"{source} {name}")
    try:
        obj = cls(**kwargs)
    except ParamError as exc:
        raise ParamError(f"{source}: {exc}") from None
    return obj


def _describe(f: dataclasses.Field[Any], hint: Any) -> str:
    if "unit" in f.metadata:
        return _expected(f.metadata)
    return f"expected {getattr(hint, '__name__', hint)}"


def _convert(value: Any, f: dataclasses.Field[Any], hint: Any, where: str) -> Any:
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return load(hint, value, where)
    if "unit" in f.metadata:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{where}: expected {_expected(f.metadata)}, got {value!r}")
        return float(value) if hint is float else value
    if hint is bool:
        if not isinstance(value, bool):
            raise ParamError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        # An enum is written by its member's name (any case) or its string value: "rtk_float", "gust".
        members = {m.name.lower(): m for m in hint} | {
            str(m.value).lower(): m for m in hint if isinstance(m.value, str)
        }
        if isinstance(value, str) and value.lower() in members:
            return members[value.lower()]
        raise ParamError(f"{where}: expected one of {sorted({m.name.lower() for m in hint})}, got {value!r}")
    if hint is str:
        if not isinstance(value, str):
            raise ParamError(f"{where}: expected a string, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"{where}: expected an integer, got {value!r}")
        return value
    return value

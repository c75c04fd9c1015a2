"""A sweep spec's ``[[axis]]`` tables: one varied parameter each, a grid of values or a seeded distribution.

:func:`parse_axis` validates one table into an :class:`Axis` (every problem a
ParamError naming the axis and the key, docs/sweeps.md); :meth:`Axis.draw` gives
a random axis's draws from its own stream, seeded by the spec's seed and the
parameter's path.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dscquad.parameters import ParamError
from missions.sweep.paths import BOOL, INT, STR, ParamInfo, lookup

DISTS = ("uniform", "loguniform", "normal", "integers", "choice")
AXIS_KEYS = ("param", "values", "start", "stop", "num", "spacing", "dist", "low", "high", "mean", "sd")
#: Runs of one spec at most (a typo such as num = 1e6 should not start a week of flights).
MAX_RUNS = 1_000_000
#: The keys each distribution takes (besides ``dist``).
_DIST_KEYS = {
    "uniform": {"low", "high"},
    "loguniform": {"low", "high"},
    "normal": {"mean", "sd", "low", "high"},
    "integers": {"low", "high"},
    "choice": {"values"},
}
#: A value an axis takes (missions.sweep.paths.ParamInfo's kinds).
Value = float | int | bool | str


@dataclass(frozen=True)
class Axis:
    """One varied parameter: grid ``values``, or a distribution ``dist`` to draw from."""

    param: str
    values: tuple[Value, ...] = ()
    dist: str = ""
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    sd: float | None = None

    @property
    def random(self) -> bool:
        return bool(self.dist)

    def draw(self, seed: int, n: int) -> list[Value]:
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


def number(table: Mapping[str, object], key: str, where: str, required: bool = True) -> float | None:
    if key not in table:
        if required:
            raise ParamError(f"{where}: missing key {key!r} (expected a number)")
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ParamError(f"{where} {key}: expected a finite number, got {v!r}")
    return float(v)


def _values(table: Mapping[str, object], info: ParamInfo, where: str, what: str = "") -> tuple[Value, ...]:
    values = table.get("values")
    if not isinstance(values, list) or not values:
        raise ParamError(f"{where} values: expected a non-empty array of values{what}, got {values!r}")
    return tuple(info.check(v, f"{where} values[{i}]") for i, v in enumerate(values))


def parse_axis(table: object, where: str, info_of: dict[str, ParamInfo]) -> Axis:
    """An ``[[axis]]`` table validated into an Axis; its parameter's ParamInfo is added to ``info_of``."""
    if not isinstance(table, Mapping):
        raise ParamError(f"{where}: expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(AXIS_KEYS))
    if unknown:
        raise ParamError(f"{where}: unknown key {unknown[0]!r}; expected some of {list(AXIS_KEYS)}")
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
        vals = _values(table, info, where)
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


def _range_values(table: Mapping[str, object], info: ParamInfo, where: str) -> tuple[Value, ...]:
    if info.kind in (BOOL, STR):
        raise ParamError(f"{where}: start/stop/num need a numeric parameter; list 'values' instead")
    start, stop = number(table, "start", where), number(table, "stop", where)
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


def _check_dist_kind(dist: str, info: ParamInfo, where: str) -> None:
    """A numeric distribution needs a numeric parameter, ``integers`` an integer one and only it."""
    if info.kind in (BOOL, STR):
        raise ParamError(f"{where}: dist = {dist!r} needs a numeric parameter; use dist = 'choice' with 'values'")
    if dist == "integers" and info.kind != INT:
        raise ParamError(f"{where}: dist = 'integers' needs an integer parameter (such as noise.seed)")
    if dist != "integers" and info.kind == INT:
        raise ParamError(f"{where}: {info.path!r} is an integer; use dist = 'integers' or 'choice'")


def _random_axis(table: Mapping[str, object], info: ParamInfo, where: str, keys: set[str]) -> Axis:
    dist = table["dist"]
    if not isinstance(dist, str) or dist not in DISTS:
        raise ParamError(f"{where} dist: {dist!r} is not a distribution; expected one of {list(DISTS)}")
    allowed = _DIST_KEYS[dist]
    extra = sorted(keys - allowed - {"dist"})
    if extra:
        raise ParamError(
            f"{where}: key {extra[0]!r} does not apply to dist = {dist!r}; expected some of {sorted(allowed)}"
        )
    if dist == "choice":
        return Axis(info.path, _values(table, info, where, " for dist = 'choice'"), dist)
    _check_dist_kind(dist, info, where)
    if dist == "normal":
        mean, sd = number(table, "mean", where), number(table, "sd", where)
        assert mean is not None and sd is not None
        if sd <= 0.0:
            raise ParamError(f"{where} sd = {sd!r}: expected a number > 0")
        low, high = number(table, "low", where, False), number(table, "high", where, False)
        info.check(mean, f"{where} mean")
    else:
        low, high = number(table, "low", where), number(table, "high", where)
        mean = sd = None
    _check_bounds(dist, info, where, low, high)
    return Axis(info.path, (), dist, low, high, mean, sd)


def _check_bounds(dist: str, info: ParamInfo, where: str, low: float | None, high: float | None) -> None:
    for k, v in (("low", low), ("high", high)):
        if v is not None:
            info.check(int(v) if info.kind == INT and v.is_integer() else v, f"{where} {k}")
    if low is not None and high is not None and not low < high:
        raise ParamError(f"{where}: expected low < high, got low = {low!r}, high = {high!r}")
    if dist == "loguniform" and low is not None and low <= 0.0:
        raise ParamError(f"{where} low = {low!r}: dist = 'loguniform' needs low > 0")


__all__ = ["AXIS_KEYS", "DISTS", "MAX_RUNS", "Axis", "Value", "number", "parse_axis"]

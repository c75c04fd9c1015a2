"""A sweep's margin along one parameter: the contiguous range around its nominal value where a predicate holds.

(The robustness margin of a campaign, read off its results table; the loops'
gain and phase margins are :mod:`missions.margins`.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from missions.sweep.paths import FLOAT, INT, base_value
from missions.sweep.reading import value
from missions.sweep.rows import Row
from missions.sweep.spec import SweepSpec


@dataclass(frozen=True)
class Margin:
    """The contiguous range of one parameter, around its nominal value, where a predicate holds."""

    param: str
    lo: float | None
    hi: float | None
    below: float | None
    """The nearest tested value under ``lo`` where it fails (None: none tested)."""
    above: float | None
    tested: int

    def text(self, unit: str, verb: str = "fails") -> str:
        if self.lo is None or self.hi is None:
            return "fails at the nominal value already" if self.tested else "not tested"
        unit = "" if unit == "1" else unit
        s = f"{self.lo:.4g} to {self.hi:.4g} {unit}".rstrip()
        edges = []
        if self.below is not None:
            edges.append(f"{verb} at {self.below:.4g}")
        if self.above is not None:
            edges.append(f"{verb} at {self.above:.4g}")
        return s + (f" ({', '.join(edges)})" if edges else " (the whole tested range)")


def _held(spec: SweepSpec, path: str, hold: dict[str, Any], hold_others: bool) -> dict[str, Any]:
    """``hold`` and, with ``hold_others``, every other grid axis at the tested value nearest its nominal one."""
    hold = dict(hold)
    for ax in spec.grid_axes if hold_others else ():
        if ax.param == path or ax.param in hold:
            continue
        if spec.info(ax.param).kind in (FLOAT, INT):
            b = float(base_value(spec.base, ax.param))
            hold[ax.param] = min(ax.values, key=lambda v: (abs(float(v) - b), float(v)))
        else:
            hold[ax.param] = base_value(spec.base, ax.param)
    return hold


def margin(
    spec: SweepSpec,
    rows: Sequence[Row],
    path: str,
    ok: Callable[[Row], bool],
    hold: dict[str, Any] | None = None,
    hold_others: bool = True,
) -> Margin:
    """Where ``ok`` holds for every run along ``path``, the other grid axes held at their nominal values.

    "Nominal" is the tested value nearest the base scenario's value; random axes are not
    held (every draw at a value must pass).  With ``hold_others = False`` no axis is held:
    every tested combination at a value must pass (the worst case over the others).
    Values are visited outwards from nominal.
    """
    held = _held(spec, path, hold or {}, hold_others)
    sel = [r for r in rows if all(value(r, k) == v for k, v in held.items())]
    by: dict[float, bool] = {}
    for r in sel:
        v = value(r, path)
        if v is None:
            continue
        by[float(v)] = by.get(float(v), True) and ok(r)
    if not by:
        return Margin(path, None, None, None, None, 0)
    vals = sorted(by)
    b = float(base_value(spec.base, path))
    i0 = min(range(len(vals)), key=lambda i: abs(vals[i] - b))
    if not by[vals[i0]]:
        return Margin(path, None, None, None, None, len(vals))
    lo = hi = i0
    while lo > 0 and by[vals[lo - 1]]:
        lo -= 1
    while hi < len(vals) - 1 and by[vals[hi + 1]]:
        hi += 1
    return Margin(
        path,
        vals[lo],
        vals[hi],
        vals[lo - 1] if lo > 0 else None,
        vals[hi + 1] if hi < len(vals) - 1 else None,
        len(vals),
    )

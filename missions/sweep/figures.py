"""The sweep report's figures: PNGs a reader looks at, drawn from the results table.

* ``errors.png``: distributions of the tracking errors over the runs;
* ``map.png``: pass/fail over two swept parameters (the paper's two
  mass/inertia points marked when the map is mass x inertia);
* ``tau.png``: the tracking error and the stability edge along tau (when tau varies);
* ``envelope.png``: the runs' trajectories as bands around the nominal one.

Drawn on the Agg canvas of :func:`missions.report.blank_figure`, at their own
sizes and 110 dpi; rows are read through :mod:`missions.sweep.reading`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import LogNorm

from missions.metrics import WINDOW_START_S
from missions.report import blank_figure
from missions.runner import COLUMNS, run_in_process
from missions.sweep.margin import Margin
from missions.sweep.paths import FLOAT, INT, base_value
from missions.sweep.reading import DIVERGED, FAILED, completed, metric, outcome, passed, run_id, value
from missions.sweep.rows import Row
from missions.sweep.spec import SweepSpec
from missions.sweep.store import read_traces

#: The paper's two model-uncertainty cases (Section V-B2): (mass scale, inertia scale).
PAPER_POINTS = ((1.20, 1.10, "paper: m +20 %, I +10 %"), (1.35, 1.15, "paper: m +35 %, I +15 %"))
TAU_PATHS = ("gains.tau_s", "gains.tau_theta_s", "gains.tau_phi_s")
#: The sweep figures' resolution (dots per inch; the other reports' is missions.report.FIG_DPI).
SWEEP_DPI = 110
_FLOOR = 1e-6  # errors below this are drawn at this value on log axes


def _figure(w: float, h: float) -> Any:
    return blank_figure(w, h, dpi=SWEEP_DPI)


def _bins(values: np.ndarray, n: int = 40) -> tuple[np.ndarray, bool]:
    v = values[values > 0]
    if v.size and v.max() / max(v.min(), _FLOOR) > 30.0:
        return np.geomspace(max(v.min(), _FLOOR), v.max() * 1.0001, n), True
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    if hi <= lo:
        hi = lo + max(abs(lo) * 0.01, 1e-9)
    return np.linspace(lo, hi, n), False


def _column(rows: Sequence[Row], key: str) -> np.ndarray:
    return np.array([v for r in rows if (v := metric(r, key)) is not None], dtype=float)


def plot_errors(spec: SweepSpec, rows: Sequence[Row], path: Path) -> None:
    done = [r for r in rows if completed(r)]
    fig = _figure(11, 7)
    axs = fig.subplots(2, 2)
    thr = spec.criteria.pass_max_error_xy_m
    panels = (
        (axs[0, 0], ("max_xy_m",), "max(|e_X|, |e_Y|) after 3 s, m", True),
        (axs[0, 1], ("rms_x_m", "rms_y_m"), "RMS horizontal error after 3 s, m", False),
        (axs[1, 0], ("max_z_m", "rms_z_m"), "altitude error after 3 s, m", False),
    )
    for ax, keys, title, mark in panels:
        data = [_column(done, k) for k in keys]
        allv = np.concatenate(data) if data else np.zeros(0)
        if allv.size == 0:
            ax.text(0.5, 0.5, "no completed runs", ha="center", transform=ax.transAxes)
            continue
        bins, log = _bins(allv)
        for k, d in zip(keys, data):
            ax.hist(np.maximum(d, _FLOOR) if log else d, bins=bins, alpha=0.6, label=k)
        if log:
            ax.set_xscale("log")
        if mark:
            ax.axvline(thr, color="crimson", ls="--", label=f"pass limit {thr:g} m")
        ax.set_title(title)
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
    ax = axs[1, 1]
    xy = np.sort(_column(done, "max_xy_m"))
    if xy.size:
        ax.step(np.maximum(xy, _FLOOR), np.arange(1, xy.size + 1) / xy.size, where="post")
        ax.axvline(thr, color="crimson", ls="--")
        if xy.max() / max(xy.min(), _FLOOR) > 30.0:
            ax.set_xscale("log")
        share = float(np.mean(xy <= thr))
        ax.set_title(f"cumulative: {share:.0%} of completed runs within {thr:g} m")
    ax.set_xlabel("max(|e_X|, |e_Y|), m")
    ax.set_ylabel("fraction of runs")
    n_div = sum(outcome(r) is DIVERGED for r in rows)
    n_fail = sum(outcome(r) is FAILED for r in rows)
    fig.suptitle(f"{spec.name}: tracking errors of {len(done)} completed runs ({n_div} diverged, {n_fail} failed)")
    fig.savefig(path)


def _edges(v: np.ndarray) -> np.ndarray:
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def map_axes(spec: SweepSpec) -> tuple[str, str] | None:
    numeric = [a.param for a in spec.axes if spec.info(a.param).kind in (FLOAT, INT)]
    if spec.report.map_x and spec.report.map_y:
        return spec.report.map_x, spec.report.map_y
    grid = [a.param for a in spec.grid_axes if a.param in numeric]
    pick = (grid + [p for p in numeric if p not in grid])[:2]
    return (pick[0], pick[1]) if len(pick) == 2 else None


_Cell = tuple[float, float]


def _map_cells(rows: Sequence[Row], px: str, py: str) -> tuple[dict[_Cell, float], dict[_Cell, str]]:
    """Per (x, y) cell: the worst max |e_XY| of its runs (inf: one did not measure), and pass, fail or diverged."""
    cells: dict[_Cell, list[Row]] = {}
    for r in rows:
        x, y = value(r, px), value(r, py)
        if x is not None and y is not None:
            cells.setdefault((float(x), float(y)), []).append(r)

    def err(r: Row) -> float:
        e = metric(r, "max_xy_m")
        return math.inf if e is None else e

    worst = {k: max(err(r) for r in v) for k, v in cells.items()}
    status = {
        k: ("diverged" if any(not completed(r) for r in v) else "pass" if all(map(passed, v)) else "fail")
        for k, v in cells.items()
    }
    return worst, status


def _map_values(ax: Any, worst: dict[_Cell, float], status: dict[_Cell, str], thr: float) -> tuple[Any, bool]:
    """The worst errors as a mesh (a full grid, with the pass contour) or as points; returns it and which."""
    xs = np.array(sorted({k[0] for k in worst}))
    ys = np.array(sorted({k[1] for k in worst}))
    finite = [w for k, w in worst.items() if math.isfinite(w) and status[k] != "diverged"]
    lo = max(min(finite), _FLOOR) if finite else _FLOOR
    hi = max(max(finite), lo * 1.5) if finite else 1.0
    norm = LogNorm(vmin=lo, vmax=hi)
    cmap = colormaps["viridis"].with_extremes(bad="lightgray")
    gridded = len(worst) == xs.size * ys.size and xs.size * ys.size <= 250_000 and len(xs) > 1 and len(ys) > 1
    if not gridded:
        pts = [(x, y, w) for (x, y), w in worst.items() if status[(x, y)] != "diverged"]
        mesh = ax.scatter(
            [p[0] for p in pts], [p[1] for p in pts], c=[min(p[2], hi) for p in pts], norm=norm, cmap=cmap, s=18
        )
        return mesh, gridded
    z = np.full((ys.size, xs.size), np.nan)
    for (x, y), w in worst.items():
        if status[(x, y)] != "diverged":
            z[np.searchsorted(ys, y), np.searchsorted(xs, x)] = min(w, hi)
    mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(z), norm=norm, cmap=cmap)
    if np.any(np.isfinite(z)) and np.nanmin(z) <= thr <= np.nanmax(z):
        cs = ax.contour(xs, ys, np.where(np.isfinite(z), z, hi), levels=[thr], colors="white", linewidths=1.5)
        ax.clabel(cs, fmt={thr: f"{thr * 100:g} cm"}, fontsize=8)
    return mesh, gridded


def _map_marks(ax: Any, status: dict[_Cell, str]) -> None:
    """Each cell's pass, fail or diverged marker, and log axes where the values span a decade."""
    for label, marker, color in (("pass", ".", "white"), ("fail", "x", "orangered"), ("diverged", "X", "black")):
        marked = [k for k, s in status.items() if s == label]
        if marked:
            ax.scatter(
                [m[0] for m in marked], [m[1] for m in marked], marker=marker, c=color, s=22, label=label, zorder=3
            )
    xs = np.array(sorted({k[0] for k in status}))
    ys = np.array(sorted({k[1] for k in status}))
    for values, set_scale in ((xs, ax.set_xscale), (ys, ax.set_yscale)):
        if values.size > 2 and values.min() > 0 and values.max() / values.min() >= 8.0:
            set_scale("log")


def _map_nominal(ax: Any, spec: SweepSpec, px: str, py: str) -> None:
    """The base scenario's point and, on a mass x inertia map, the paper's two uncertainty cases."""
    bx, by = float(base_value(spec.base, px)), float(base_value(spec.base, py))
    ax.scatter([bx], [by], marker="D", facecolors="none", edgecolors="deepskyblue", s=70, label="nominal", zorder=4)
    if (px, py) not in (("plant.mass_scale", "plant.inertia_scale"), ("plant.inertia_scale", "plant.mass_scale")):
        return
    for (m, i, label), offset in zip(PAPER_POINTS, ((-10, -22), (10, 8))):
        x, y = (m, i) if px == "plant.mass_scale" else (i, m)
        ax.scatter([x], [y], marker="*", s=220, c="gold", edgecolors="black", zorder=5)
        ax.annotate(
            label,
            (x, y),
            textcoords="offset points",
            xytext=offset,
            ha="right" if offset[0] < 0 else "left",
            fontsize=8,
            color="black",
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8},
        )


def plot_map(spec: SweepSpec, rows: Sequence[Row], path: Path) -> str | None:
    """``map.png``: pass/fail over :func:`map_axes`; returns "x x y", or None when fewer than two numeric axes vary."""
    axes = map_axes(spec)
    if axes is None:
        return None
    px, py = axes
    thr = spec.criteria.pass_max_error_xy_m
    fig = _figure(8.5, 6.5)
    ax = fig.subplots()
    worst, status = _map_cells(rows, px, py)
    mesh, gridded = _map_values(ax, worst, status, thr)
    fig.colorbar(mesh, ax=ax, label="worst max(|e_X|, |e_Y|) over the runs of a cell, m (gray: diverged)")
    _map_marks(ax, status)
    _map_nominal(ax, spec, px, py)
    ax.set_xlabel(px)
    ax.set_ylabel(py)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    what = "every run of the cell completes" if gridded else "the run completes"
    ax.set_title(f"{spec.name}: pass = {what} with max |e_XY| <= {thr:g} m")
    fig.savefig(path)
    return f"{px} x {py}"


def tau_axis(spec: SweepSpec) -> str | None:
    return next((a.param for a in spec.axes if a.param in TAU_PATHS), None)


def plot_tau(spec: SweepSpec, rows: Sequence[Row], p: str, stable: Margin, path: Path) -> None:
    """``tau.png``: the tracking error along the tau axis ``p``, its ``stable`` range and the edges where it ends."""
    thr, bound = spec.criteria.pass_max_error_xy_m, spec.criteria.diverged_error_m
    by: dict[float, list[Row]] = {}
    for r in rows:
        v = value(r, p)
        assert v is not None  # p is an axis: every row has its value
        by.setdefault(float(v), []).append(r)
    taus = np.array(sorted(by))
    fig = _figure(9, 5.5)
    ax = fig.subplots()

    def err(r: Row) -> float:
        e = metric(r, "max_xy_m")
        return bound * 2.0 if not completed(r) or e is None else max(e, _FLOOR)

    med = np.array([np.median([err(r) for r in by[t]]) for t in taus])
    lo = np.array([min(err(r) for r in by[t]) for t in taus])
    hi = np.array([max(err(r) for r in by[t]) for t in taus])
    ax.fill_between(taus, lo, hi, color="tab:blue", alpha=0.25, label="min to max over the other parameters")
    ax.plot(taus, med, "o-", color="tab:blue", ms=3, label="median")
    bad = [(float(t), bound * 2.0) for t in taus for r in by[t] if not completed(r)]
    if bad:
        ax.scatter(
            [b[0] for b in bad],
            [b[1] for b in bad],
            marker="X",
            c="black",
            s=40,
            zorder=4,
            label=f"diverged (drawn at {bound * 2:g} m)",
        )
    ax.axhline(thr, color="crimson", ls="--", label=f"pass limit {thr:g} m")
    ax.axhline(bound, color="black", ls=":", label=f"divergence bound {bound:g} m")
    ax.axvline(float(base_value(spec.base, p)), color="gray", ls="-.", label="nominal tau (paper: 0.1 s)")
    if stable.lo is not None and stable.hi is not None:
        ax.axvspan(stable.lo, stable.hi, color="green", alpha=0.07, label="stable (no run diverged)")
    for edge in (stable.below, stable.above):
        if edge is not None:
            ax.axvline(edge, color="black", lw=2)
    if taus.size > 1 and taus.max() / taus.min() > 20.0:
        ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{p}, s")
    ax.set_ylabel("max(|e_X|, |e_Y|) after 3 s, m")
    ax.set_title(f"{spec.name}: tracking error and stability edge along tau")
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path)


def _trace_of_record(spec: SweepSpec) -> dict[str, np.ndarray] | None:
    rec = run_in_process(spec.base)
    if rec.table.shape[0] == 0:
        return None
    every = spec.runs[0].trace_every if spec.runs else 0
    if every <= 0:
        return None
    tab = rec.table[::every]
    c = COLUMNS.index
    return {k: tab[:, c(k)] for k in ("t", "x", "y", "z", "x_d", "y_d", "z_d")}


def plot_envelope(spec: SweepSpec, rows: Sequence[Row], out_dir: Path, path: Path) -> str | None:
    keep = {run_id(r) for r in rows if completed(r)}
    traces = read_traces(out_dir, keep)
    nominal = _trace_of_record(spec)
    if not traces or nominal is None:
        return None
    n_t = nominal["t"].size
    good = [tr for tr in traces.values() if len(tr["x"]) == n_t]
    if not good:
        return None
    t = nominal["t"]
    fig = _figure(12, 8)
    axs = fig.subplots(3, 2, sharex=True)
    for i, (k, ref, label) in enumerate(
        (("x", "x_d", "X (north)"), ("y", "y_d", "Y (east)"), ("z", "z_d", "Z (down)"))
    ):
        data = np.array([[np.nan if v is None else v for v in tr[k]] for tr in good], dtype=float)
        dev = data - nominal[k][None, :]
        ax = axs[i, 0]
        ax.fill_between(t, np.nanmin(data, 0), np.nanmax(data, 0), color="tab:orange", alpha=0.35, label="min to max")
        ax.plot(t, nominal[ref], "--", color="gray", lw=1, label="reference")
        ax.plot(t, nominal[k], color="black", lw=1, label="nominal run")
        ax.set_ylabel(f"{label}, m")
        ax = axs[i, 1]
        ax.fill_between(
            t, np.nanmin(dev, 0) * 1e3, np.nanmax(dev, 0) * 1e3, color="tab:orange", alpha=0.3, label="min to max"
        )
        ax.fill_between(
            t,
            np.nanpercentile(dev, 5, 0) * 1e3,
            np.nanpercentile(dev, 95, 0) * 1e3,
            color="tab:red",
            alpha=0.35,
            label="5 to 95 %",
        )
        ax.plot(t, np.nanmedian(dev, 0) * 1e3, color="darkred", lw=1, label="median")
        ax.axhline(0.0, color="black", lw=0.8)
        ax.axvline(WINDOW_START_S, color="gray", ls=":", lw=0.8)
        ax.set_ylabel(f"{label} - nominal, mm")
    axs[0, 0].legend(fontsize=8)
    axs[0, 1].legend(fontsize=8)
    axs[2, 0].set_xlabel("t, s")
    axs[2, 1].set_xlabel("t, s")
    fig.suptitle(f"{spec.name}: trajectory envelope of {len(good)} completed runs around the nominal run")
    fig.savefig(path)
    return f"{len(good)} runs"

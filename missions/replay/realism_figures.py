"""The realism ladder's figures: tracking and estimation error per rung, and the tau sweeps.

Drawn in the reports' figure style (missions/report/figures.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dscquad.types import RunOutcome
from missions.metrics import WINDOW_START_S
from missions.replay.realism_rungs import SWEEP_DIVERGED_M, RungResult
from missions.report import legend_above, new_figure, save_figure

# ------------------------------------------------------------------------------------------- figures
_COLORS = {
    "1-state": "black",
    "2-motor-lag": "tab:blue",
    "3-mocap": "tab:green",
    "4-rtk": "tab:orange",
    "4b-gps": "tab:red",
    "5-link-delay": "tab:purple",
}


def _by_base(results: Sequence[RungResult]) -> dict[str, list[RungResult]]:
    out: dict[str, list[RungResult]] = {}
    for r in results:
        out.setdefault(r.base, []).append(r)
    return out


def _error_curve(ax: Any, r: RungResult, error_m: np.ndarray) -> None:
    """One rung's error against time on a log scale, in the rung's colour (floored at 0.1 um)."""
    ax.semilogy(
        r.run.col("t"), np.maximum(error_m, 1e-7), color=_COLORS[r.rung.key], linewidth=0.9,
        label=f"{r.rung.key}: {r.rung.title}",
    )  # fmt: skip


def _fig_tracking(results: Sequence[RungResult], out: Path) -> str:
    groups = _by_base(results)
    fig, axes = new_figure(len(groups), height=3.0)
    for ax, (base, rs) in zip(axes, groups.items()):
        for r in rs:
            if r.run.data is None:
                continue
            _error_curve(ax, r, r.horizontal_error())
        thr = rs[0].threshold_m
        ax.axhline(
            thr,
            color="0.4",
            linestyle=":",
            linewidth=1.0,
            label=f"tracking bound {thr:g} m (max |e_X|, |e_Y|; one criterion of several)",
        )
        ax.axvline(WINDOW_START_S, color="0.7", linewidth=0.8)
        ax.set_ylabel(f"|e_XY| (m), {base}")
        ax.grid(True, which="both", alpha=0.3)
    legend_above(fig, axes[0], 3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Realism ladder: horizontal tracking error of the true state, per rung")
    return save_figure(fig, out, "realism-tracking")


def _fig_estimation(results: Sequence[RungResult], out: Path) -> str:
    groups = _by_base(results)
    fig, axes = new_figure(len(groups), height=3.0)
    for ax, (base, rs) in zip(axes, groups.items()):
        for r in rs:
            if r.run.data is None or "x_est" not in r.run.data:
                continue
            c = r.run.col
            _error_curve(ax, r, np.sqrt(sum((c(f"{a}_est") - c(a)) ** 2 for a in ("x", "y", "z"))))
        ax.set_ylabel(f"|estimate - truth| (m), {base}")
        ax.grid(True, which="both", alpha=0.3)
    legend_above(fig, axes[0], 2)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Realism ladder: position estimation error the cascade flies on (sensor-level rungs)")
    return save_figure(fig, out, "realism-estimation")


def _fig_tau(results: Sequence[RungResult], out: Path) -> str:
    groups = _by_base(results)
    fig, axes = new_figure(len(groups), height=3.0)
    for ax, (base, rs) in zip(axes, groups.items()):
        for r in rs:
            s = r.sweep
            if s is None or not s.taus:
                continue
            done = zip(s.taus, s.max_xy_m, s.outcomes)
            pts = [(t, m) for t, m, o in done if m is not None and o is RunOutcome.COMPLETED]
            if pts:
                ts, ms = zip(*pts)
                ax.loglog(
                    ts,
                    ms,
                    "o-",
                    color=_COLORS[r.rung.key],
                    markersize=3,
                    linewidth=0.9,
                    label=f"{r.rung.key}: {r.rung.title}",
                )
            bad = [t for t, o in zip(s.taus, s.outcomes) if o is not RunOutcome.COMPLETED]
            if bad:
                ax.plot(bad, [SWEEP_DIVERGED_M] * len(bad), "x", color=_COLORS[r.rung.key], markersize=6)
        thr = rs[0].threshold_m
        ax.axhline(thr, color="0.4", linestyle=":", linewidth=1.0)
        ax.axvline(0.1, color="0.6", linestyle="--", linewidth=0.9, label="paper's tau = 0.1 s")
        ax.set_ylabel(f"max |e_X|, |e_Y| (m), {base}")
        ax.grid(True, which="both", alpha=0.3)
    legend_above(fig, axes[0], 3)
    axes[-1].set_xlabel("tau_theta = tau_phi (s)")
    fig.suptitle(f"Realism ladder: tau sweep per rung (x: diverged, drawn at the sweep's {SWEEP_DIVERGED_M:g} m bound)")
    return save_figure(fig, out, "realism-tau")


FIGURES: tuple[tuple[str, str, Callable[[Sequence[RungResult], Path], str]], ...] = (
    (
        "Tracking per rung",
        "The true horizontal error |e_XY| on a log scale, each rung adding to the last; the "
        "dotted line is the 'almost perfect tracking' bound (1 % of the reference's peak-to-peak).",
        _fig_tracking,
    ),
    (
        "Estimation per rung",
        "What the estimator's position error is on the sensor-level rungs: the floor of the true tracking error there.",
        _fig_estimation,
    ),
    (
        "The tau sweep per rung",
        "Largest |e_X|, |e_Y| over t >= 3 s against the DSC filters' time constant, "
        "swept with dscquad sweep (in-process, float64: the rung runs above went through the two processes).",
        _fig_tau,
    ),
)

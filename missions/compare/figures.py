"""Side-by-side figures of a comparison, in the reports' figure style (missions/report/figures.py).

* ``tracking-<scenario>.png``: |e_X|, |e_Y|, |e_Z| of every controller on one scenario (log scale);
* ``fig5-controllers.png``: the paper's Fig. 5 for every controller: what its horizontal loop asked
  for (theta_bar) and the attitude setpoint its attitude loop tracked (theta_d) under noise;
* ``motors-noise.png``: motor 1's commanded speed under noise, one second, every controller;
* ``robustness.png``: the largest horizontal error over the mass and noise sweeps;
* ``summary.png``: the largest horizontal error per scenario, and the cost of a control step.

A figure whose flights failed is not drawn from partial data: its result says why.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from autopilot.control.registry import declaration_of, label
from dscquad.types import RunOutcome
from missions.compare.flights import Flight
from missions.compare.robustness import SweepOutcome
from missions.metrics import WINDOW_START_S
from missions.replay.runs import NOISE, NOMINAL, MissingRun
from missions.report import FigureResult, blank_figure, draw_figure, inset, legend_above, new_figure, save_figure

_OTHERS = ("tab:green", "tab:purple", "tab:brown", "tab:pink")
_FLOOR_M = 1e-7  # errors below this are drawn at this value on log axes


def color(kind: str, kinds: Sequence[str]) -> str:
    """A built-in controller's declared colour; a user's class one of the others, in ``kinds`` order."""
    declared = declaration_of(kind)
    if declared is not None:
        return declared.colour
    users = [k for k in kinds if declaration_of(k) is None]
    return _OTHERS[users.index(kind) % len(_OTHERS)] if kind in users else "tab:gray"


def _flights(flights: Sequence[Flight], scenario: str) -> list[Flight]:
    chosen = [f for f in flights if f.run.key == scenario]
    if not chosen:
        raise MissingRun(f"scenario {scenario!r} was not part of this comparison")
    bad = [f for f in chosen if not f.run.ok]
    if bad:
        raise MissingRun(f"{label(bad[0].controller)} on {scenario} FAILED ({bad[0].run.why()})")
    return chosen


def tracking(flights: Sequence[Flight], scenario: str, out_dir: Path) -> str:
    chosen = _flights(flights, scenario)
    kinds = [f.controller for f in chosen]
    fig, axes = new_figure(3, height=2.4)
    for ax, a, name in zip(axes, ("x", "y", "z"), ("X", "Y", "Z")):
        for f in chosen:
            r = f.run
            e = np.maximum(np.abs(r.col(a) - r.col(f"{a}_d")), _FLOOR_M)
            ax.semilogy(r.col("t"), e, color=color(f.controller, kinds), linewidth=1.0, label=label(f.controller))
        ax.axvline(WINDOW_START_S, color="0.6", linewidth=0.8, linestyle=":")
        ax.set_ylabel(f"|e_{name}| (m)")
        ax.grid(True, which="both", alpha=0.3)
    legend_above(fig, axes[0], len(chosen))
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Tracking error on {scenario}, every controller (log scale; metrics from t = {WINDOW_START_S:g} s)")
    return save_figure(fig, out_dir, f"tracking-{scenario}")


def fig5_controllers(flights: Sequence[Flight], out_dir: Path) -> str:
    chosen = _flights(flights, NOISE)
    fig, axes = new_figure(len(chosen), height=2.3)
    deg = 180.0 / math.pi
    lo = min(float(np.min(f.run.col(c))) for f in chosen for c in ("theta_bar", "theta_d")) * deg
    hi = max(float(np.max(f.run.col(c))) for f in chosen for c in ("theta_bar", "theta_d")) * deg
    for ax, f in zip(axes, chosen):
        r = f.run
        t = r.col("t")
        curves = [
            (r.col("theta_bar") * deg, {"color": "0.6", "linewidth": 0.6, "label": r"$\bar\theta$ asked for"}),
            (
                r.col("theta_d") * deg,
                {"color": "tab:red", "linestyle": "--", "linewidth": 1.0, "label": r"$\theta_d$ attitude setpoint"},
            ),  # fmt: skip
        ]
        for y, kw in curves:
            ax.plot(t, y, **kw)
        ax.set_ylim(lo, hi)
        mid = 0.5 * (WINDOW_START_S + float(t[-1]))
        inset(ax, t, [(y, {k: v for k, v in kw.items() if k != "label"}) for y, kw in curves], (mid - 0.5, mid + 0.5))
        ax.set_ylabel(f"{label(f.controller)}\n" + r"$\theta$ (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. 5 for every controller: pitch asked for and pitch setpoint under noise ({NOISE})")
    return save_figure(fig, out_dir, "fig5-controllers")


def motors_noise(flights: Sequence[Flight], out_dir: Path) -> str:
    noisy = _flights(flights, NOISE)
    quiet = {f.controller: f for f in flights if f.run.key == NOMINAL and f.run.ok}
    fig, axes = new_figure(len(noisy), height=1.9)
    for ax, f in zip(axes, noisy):
        t = f.run.col("t")
        mid = 0.5 * (WINDOW_START_S + float(t[-1]))
        m = (t >= mid - 0.5) & (t <= mid + 0.5)
        if f.controller in quiet:
            q = quiet[f.controller].run
            mq = (q.col("t") >= mid - 0.5) & (q.col("t") <= mid + 0.5)
            ax.plot(q.col("t")[mq], q.col("omega1")[mq], color="0.55", linestyle="--", linewidth=1.0,
                    label=f"no noise ({NOMINAL})")  # fmt: skip
        ax.plot(t[m], f.run.col("omega1")[m], color=color(f.controller, [g.controller for g in noisy]),
                linewidth=0.8, label=f"under noise ({NOISE})")  # fmt: skip
        ax.set_ylabel(f"{label(f.controller)}\n" + r"$\omega_1$ (rad/s)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Motor 1's commanded speed over one second, with and without measurement noise")
    return save_figure(fig, out_dir, "motors-noise")


def robustness(sweeps: Sequence[SweepOutcome], out_dir: Path) -> str:
    done = [s for s in sweeps if not s.error and s.values]
    if not done:
        raise MissingRun("no robustness sweep completed")
    specs = list(dict.fromkeys(s.spec for s in done))
    fig = blank_figure(10.0, 3.6)
    axes = fig.subplots(1, len(specs), squeeze=False)[0]
    kinds = list(dict.fromkeys(s.controller for s in done))
    for ax, name in zip(axes, specs):
        for s in (s for s in done if s.spec == name):
            c = color(s.controller, kinds)
            y = np.maximum(np.nan_to_num(np.array(s.max_xy_m), nan=1e3), _FLOOR_M)
            ax.semilogy(s.values, y, "-o", color=c, markersize=4, linewidth=1.1, label=label(s.controller))
            bad = [i for i, o in enumerate(s.outcomes) if o is not RunOutcome.COMPLETED]
            if bad:
                ax.semilogy([s.values[i] for i in bad], [y[i] for i in bad], "x", color=c, markersize=9)
        crit = next(s.criterion_m for s in done if s.spec == name)
        ax.axhline(crit, color="tab:red", linestyle="--", linewidth=1.0, label=f"pass: {crit * 100:g} cm")
        ax.axvline(1.0, color="0.6", linestyle=":", linewidth=0.8)
        param = next(s.param for s in done if s.spec == name)
        ax.set_xlabel(f"{param} (x nominal)")
        ax.set_ylabel(r"max $|e_X|, |e_Y|$ over t $\geq$ 3 s (m)")
        ax.set_title(name, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        if param == "noise.scale":
            ax.set_xscale("log", base=2)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle("Robustness: the largest horizontal error over the mass and noise sweeps (x: did not complete)")
    return save_figure(fig, out_dir, "robustness")


def summary(flights: Sequence[Flight], out_dir: Path) -> str:
    kinds = list(dict.fromkeys(f.controller for f in flights))
    scenarios = list(dict.fromkeys(f.run.key for f in flights))
    fig = blank_figure(10.0, 3.8)
    ax_e, ax_t = fig.subplots(1, 2, width_ratios=(3, 1))
    width = 0.8 / max(len(kinds), 1)
    for i, kind in enumerate(kinds):
        by = {f.run.key: f.measures for f in flights if f.controller == kind}
        y = [by[s].max_xy_m if s in by and by[s].ok else math.nan for s in scenarios]
        x = np.arange(len(scenarios)) + (i - (len(kinds) - 1) / 2) * width
        ax_e.bar(x, np.maximum(np.nan_to_num(y, nan=0.0), _FLOOR_M), width, color=color(kind, kinds), label=label(kind))
    ax_e.set_yscale("log")
    ax_e.set_xticks(np.arange(len(scenarios)), scenarios, rotation=20, fontsize=8)
    ax_e.set_ylabel(r"max $|e_X|, |e_Y|$ over t $\geq$ 3 s (m)")
    ax_e.grid(True, axis="y", which="both", alpha=0.3)
    legend_above(fig, ax_e, len(kinds))
    med = [_median_cost(flights, k) for k in kinds]
    p99 = [_median_cost(flights, k, "step_p99_us") for k in kinds]
    xs = np.arange(len(kinds))
    ax_t.bar(xs, med, 0.6, color=[color(k, kinds) for k in kinds])
    ax_t.errorbar(xs, med, yerr=[np.zeros(len(kinds)), np.maximum(np.array(p99) - np.array(med), 0.0)],
                  fmt="none", ecolor="0.3", capsize=3)  # fmt: skip
    ax_t.set_xticks(xs, [label(k) for k in kinds], rotation=20, fontsize=8)
    ax_t.set_ylabel("control call (us): median, bar to p99")
    ax_t.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Largest horizontal error per scenario, and the cost of one control step")
    return save_figure(fig, out_dir, "summary")


def _median_cost(flights: Sequence[Flight], kind: str, attr: str = "step_median_us") -> float:
    v = [getattr(f.measures, attr) for f in flights if f.controller == kind and f.run.ok]
    v = [x for x in v if math.isfinite(x)]
    return float(np.median(v)) if v else 0.0


def draw(flights: Sequence[Flight], sweeps: Sequence[SweepOutcome], out_dir: Path) -> list[FigureResult]:
    """Every figure, each contained: a missing flight or a plotting bug leaves the others drawn."""
    jobs: list[tuple[str, str, str, Callable[[], str]]] = []
    for scenario in dict.fromkeys(f.run.key for f in flights):
        jobs.append(
            (
                f"tracking-{scenario}",
                f"Tracking, {scenario}",
                f"|e_X|, |e_Y|, |e_Z| of every controller on {scenario} (log scale).",
                functools.partial(tracking, flights, scenario, out_dir),
            )
        )
    jobs += [
        ("fig5-controllers", "Fig. 5 for every controller",
         "What each controller's horizontal loop asked for (gray; DSC: eq. 8) and the attitude setpoint its "
         "attitude loop tracked (red; DSC: the filter output of eq. 9) under noise. The inset zooms on one second.",
         lambda: fig5_controllers(flights, out_dir)),
        ("motors-noise", "Motor commands under noise",
         "Motor 1's commanded speed over one second under noise (colour) and without (gray).",
         lambda: motors_noise(flights, out_dir)),
        ("robustness", "Robustness margins",
         "The largest horizontal error over the mass and noise sweeps; the red line is the pass criterion.",
         lambda: robustness(sweeps, out_dir)),
        ("summary", "Summary", "The largest horizontal error per scenario and the cost of one control call.",
         lambda: summary(flights, out_dir)),
    ]  # fmt: skip
    return [draw_figure(key, title, caption, fn, MissingRun) for key, title, caption, fn in jobs]

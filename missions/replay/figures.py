"""The paper's figures (3a, 3b, 4a, 4b, 4c, 5) and one per scenario, redrawn from a replay's completed runs.

A figure that needs a run that failed or was not part of the replay is not
drawn from partial data: its :class:`FigureResult` says why.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from missions.metrics import WINDOW_START_S
from missions.replay.runs import (
    NOISE,
    NOMINAL,
    OFFSET,
    UNCERTAIN,
    WIND,
    MissingRun,
    ScenarioRun,
    need,
    uncertainty_label,
)
from missions.report import FigureResult, draw_figure, inset, legend_above, new_figure, save_figure

_REF = {"color": "tab:red", "linestyle": "--", "linewidth": 1.2}
_BLACK = {"color": "black", "linewidth": 1.1}
_BLUE = {"color": "tab:blue", "linewidth": 1.1}
_GRAY = {"color": "0.55", "linestyle": "--", "linewidth": 1.1}


_AXES = (
    ("x", "x_d", "$X$ (m)", 1.0),
    ("y", "y_d", "$Y$ (m)", 1.0),
    ("z", "z_d", "$Z$ (m, down)", 1.0),
    ("psi", "psi_d", r"$\psi$ (deg)", 180.0 / math.pi),
)


def _zoom_window(t: np.ndarray, spread: np.ndarray, width: float) -> tuple[float, float]:
    """A window of ``width`` s centred on the largest ``spread`` after the metrics window start."""
    m = t >= WINDOW_START_S
    if not m.any():
        return float(t[0]), float(t[0]) + width
    i = int(np.argmax(np.where(m, spread, -np.inf)))
    lo = min(max(float(t[i]) - width / 2, WINDOW_START_S), float(t[-1]) - width)
    return lo, lo + width


def _peak_window(t: np.ndarray, ref: np.ndarray, width: float) -> tuple[float, float]:
    """A window of ``width`` s centred on the reference's extremum nearest the middle of the metrics window."""
    m = (t >= WINDOW_START_S + width) & (t <= float(t[-1]) - width)
    if m.sum() < 3:
        return _zoom_window(t, np.zeros_like(t), width)
    idx = np.flatnonzero(m)
    d = np.diff(ref[idx])
    turns = idx[1:-1][np.sign(d[1:]) != np.sign(d[:-1])] if d.size > 1 else idx[:0]
    mid = 0.5 * (WINDOW_START_S + float(t[-1]))
    centre = float(t[turns[np.argmin(np.abs(t[turns] - mid))]]) if turns.size else mid
    return centre - width / 2, centre + width / 2


def _fig3a(runs: dict[str, ScenarioRun], out_dir: Path) -> str:
    (r,) = need(runs, NOMINAL)
    fig, axes = new_figure(2, height=2.8)
    t = r.col("t")
    deg = 180.0 / math.pi
    for ax, (bar, d, act, sym) in zip(
        axes, (("theta_bar", "theta_d", "theta", "theta"), ("phi_bar", "phi_d", "phi", "phi"))
    ):
        curves = [
            (r.col(bar) * deg, {**_GRAY, "label": rf"$\bar{{\{sym}}}$ synthetic control (eq. 8)"}),
            (r.col(d) * deg, {**_REF, "label": rf"$\{sym}_d$ DSC filter output (eq. 9)"}),
            (r.col(act) * deg, {**_BLACK, "label": rf"$\{sym}$ actual"}),
        ]
        for y, kw in curves:
            ax.plot(t, y, **kw)
        spread = np.abs(r.col(d) - r.col(bar))
        inset(
            ax,
            t,
            [(y, {k: v for k, v in kw.items() if k != "label"}) for y, kw in curves],
            _zoom_window(t, spread, 1.0),
        )
        ax.set_ylabel(rf"$\{sym}$ (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. 3a: DSC filters and attitude tracking ({NOMINAL})")
    return save_figure(fig, out_dir, "fig3a")


def _fig3b(runs: dict[str, ScenarioRun], out_dir: Path) -> str:
    nom, off = need(runs, NOMINAL, OFFSET)
    assert off.scenario is not None
    fig, axes = new_figure(4)
    ic = off.scenario.initial
    for ax, (a, ref, label, scale) in zip(axes, _AXES):
        ax.plot(nom.col("t"), nom.col(ref) * scale, **_REF, label="reference (eq. 15)")
        ax.plot(nom.col("t"), nom.col(a) * scale, **_BLACK, label=f"zero IC ({NOMINAL})")
        ax.plot(
            off.col("t"),
            off.col(a) * scale,
            **_BLUE,
            label=f"nonzero IC ({OFFSET}: X0 = {ic.north_m:g} m, Y0 = {ic.east_m:g} m)",
        )
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    legend_above(fig, axes[0], 3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 3b: tracking with zero and nonzero initial conditions")
    return save_figure(fig, out_dir, "fig3b")


def _fig4a(runs: dict[str, ScenarioRun], out_dir: Path) -> str:
    (r,) = need(runs, WIND)
    assert r.scenario is not None
    wp = r.scenario.wind
    fig, axes = new_figure(3)
    t = r.col("t")
    for ax, (a, ref, label, _) in zip(axes, _AXES[:3]):
        e = r.col(a) - r.col(ref)
        ax.plot(t, r.col(ref), **_REF, label="reference (zero)")
        ax.plot(t, r.col(a), **_BLACK, label=r.key)
        if wp.kind in ("step", "gust"):
            ax.axvline(wp.onset_s, color="tab:green", linewidth=0.8, linestyle=":", label=f"wind on ({wp.kind})")
        lo, hi = float(np.min(e)), float(np.max(e))
        pad = 0.15 * (hi - lo) or 1e-6
        ax.set_ylim(min(lo, 0.0) - pad, max(hi, 0.0) + pad)  # zoomed on the deviation
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    legend_above(fig, axes[0], 3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. 4a: wind [{wp.north_m_s:g} {wp.east_m_s:g} {wp.down_m_s:g}] m/s, zero references (zoomed)")
    return save_figure(fig, out_dir, "fig4a")


def _fig4b(runs: dict[str, ScenarioRun], out_dir: Path) -> str:
    (nom,) = need(runs, NOMINAL)
    cases = []
    for key in UNCERTAIN:
        try:
            cases += need(runs, key)
        except MissingRun:
            continue
    if not cases:
        raise MissingRun(f"none of {list(UNCERTAIN)} completed in this replay")
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
    fig, axes = new_figure(4, height=2.6)
    t = nom.col("t")
    for ax, (a, ref, label, scale) in zip(axes, _AXES):
        curves = [
            (nom.col(ref) * scale, {**_REF, "label": "reference (eq. 15)"}),
            (nom.col(a) * scale, {**_BLACK, "label": f"{NOMINAL}"}),
        ]
        n = t.size
        for color, c in zip(colors, cases):
            assert c.scenario is not None
            n = min(n, c.col("t").size)
            curves.append(
                (
                    c.col(a) * scale,
                    {"color": color, "linewidth": 1.1, "label": f"{c.key} ({uncertainty_label(c.scenario)})"},
                )
            )
        curves = [(y[:n], kw) for y, kw in curves]
        for y, kw in curves:
            ax.plot(t[:n], y, **kw)
        spread = np.max([np.abs(y - curves[1][0]) for y, _ in curves[2:]], axis=0)
        inset(
            ax,
            t[:n],
            [(y, {k: v for k, v in kw.items() if k != "label"}) for y, kw in curves],
            _zoom_window(t[:n], spread, 0.4) if a in ("x", "y") else _peak_window(t[:n], curves[0][0], 0.6),
        )
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    legend_above(fig, axes[0], 2)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 4b: mass and rotational-inertia uncertainty over nominal (gray boxes: zoomed insets)")
    return save_figure(fig, out_dir, "fig4b")


def _fig4c(runs: dict[str, ScenarioRun], out_dir: Path) -> str:
    (r,) = need(runs, NOISE)
    fig, axes = new_figure(4, height=2.6)
    t = r.col("t")
    for ax, (a, ref, label, scale) in zip(axes, _AXES):
        curves = [
            (r.col(ref) * scale, {**_REF, "label": "reference (eq. 15)"}),
            (r.col(a) * scale, {**_BLUE, "label": f"under noise ({r.key})"}),
        ]
        for y, kw in curves:
            ax.plot(t, y, **kw)
        if a in ("z", "psi"):
            window = _peak_window(t, curves[0][0], 2.0 if a == "z" else 0.6)
            inset(ax, t, [(y, {k: v for k, v in kw.items() if k != "label"}) for y, kw in curves], window)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    legend_above(fig, axes[0], 2)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(r"Fig. 4c: tracking under measurement noise (zoomed insets on $Z$ and $\psi$)")
    return save_figure(fig, out_dir, "fig4c")


def _fig5(runs: dict[str, ScenarioRun], out_dir: Path) -> str:
    (r,) = need(runs, NOISE)
    fig, axes = new_figure(2, height=2.8)
    t = r.col("t")
    deg = 180.0 / math.pi
    for ax, (bar, d, sym) in zip(axes, (("theta_bar", "theta_d", "theta"), ("phi_bar", "phi_d", "phi"))):
        curves = [
            (
                r.col(bar) * deg,
                {"color": "0.6", "linewidth": 0.6, "label": rf"$\bar{{\{sym}}}$ synthetic control (eq. 8)"},
            ),
            (r.col(d) * deg, {**_REF, "label": rf"$\{sym}_d$ DSC filter output (eq. 9)"}),
        ]
        for y, kw in curves:
            ax.plot(t, y, **kw)
        mid = 0.5 * (WINDOW_START_S + float(t[-1]))
        inset(ax, t, [(y, {k: v for k, v in kw.items() if k != "label"}) for y, kw in curves], (mid - 0.5, mid + 0.5))
        ax.set_ylabel(rf"$\{sym}$ (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. 5: synthetic controls with DSC filters under noisy measurements ({NOISE})")
    return save_figure(fig, out_dir, "fig5")


def _fig_scenario(r: ScenarioRun, out_dir: Path) -> str:
    fig, axes = new_figure(4)
    t = r.col("t")
    for ax, (a, ref, label, scale) in zip(axes, _AXES):
        ax.plot(t, r.col(ref) * scale, **_REF, label="reference")
        ax.plot(t, r.col(a) * scale, **_BLACK, label=r.key)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    legend_above(fig, axes[0], 2)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Tracking: {r.key}")
    return save_figure(fig, out_dir, f"scenario-{r.key}")


PAPER_FIGURES: tuple[tuple[str, str, str, Callable[[dict[str, ScenarioRun], Path], str]], ...] = (
    (
        "fig3a",
        "Fig. 3a",
        r"DSC filters make $\theta_d$ and $\phi_d$ (dashed red) follow the synthetic controls $\bar\theta$ and "
        r"$\bar\phi$ (dashed gray) with small lags; the sliding mode controllers (12) drive $\theta$ and $\phi$ "
        r"(solid black) to $\theta_d$ and $\phi_d$. The inset zooms on the largest filter lag.",
        _fig3a,
    ),
    (
        "fig3b",
        "Fig. 3b",
        "Tracking of the eq. 15 references with zero (black) and nonzero (blue) initial conditions.",
        _fig3b,
    ),
    (
        "fig4a",
        "Fig. 4a",
        "Wind disturbance with zero references; the y axes are zoomed on the deviation.",
        _fig4a,
    ),
    (
        "fig4b",
        "Fig. 4b",
        "Mass and rotational-inertia uncertainty over the nominal run; the insets (gray boxes) zoom on the largest "
        "difference from nominal.",
        _fig4b,
    ),
    (
        "fig4c",
        "Fig. 4c",
        r"Tracking under white Gaussian measurement noise on all 12 states; insets zoom on $Z$ and $\psi$.",
        _fig4c,
    ),
    (
        "fig5",
        "Fig. 5",
        "Synthetic controls (gray) and DSC filter outputs (red) under noise: the filters smooth the noisy "
        "synthetic controls. The inset zooms on one second.",
        _fig5,
    ),
)


def draw_figures(runs: Sequence[ScenarioRun], out_dir: Path) -> list[FigureResult]:
    by_key = {r.key: r for r in runs}
    out = [
        draw_figure(key, title, caption, functools.partial(draw, by_key, out_dir), MissingRun)
        for key, title, caption, draw in PAPER_FIGURES
    ]
    paper_keys = {NOMINAL, OFFSET, WIND, NOISE, *UNCERTAIN}
    for r in runs:
        if r.key in paper_keys or not r.ok:
            continue
        draw = functools.partial(_fig_scenario, r, out_dir)
        out.append(
            draw_figure(f"scenario-{r.key}", f"Scenario {r.key}", f"Tracking of {r.key}'s reference.", draw, MissingRun)
        )
    return out

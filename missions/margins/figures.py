"""Bode and Nyquist figures of the loops, in the reports' figure style (missions/report/figures.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import control
import numpy as np

from missions.margins.analysis import LoopMargins, MarginsReport
from missions.margins.crosscheck import CrossCheck
from missions.report import FIG_WIDTH_IN, blank_figure, save_figure

_COLORS = ("black", "tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown", "0.55")


def _figure(rows: int, cols: int, height: float, sharex: bool = True) -> tuple[Any, Any]:
    fig = blank_figure(FIG_WIDTH_IN, 0.6 + height * rows)
    return fig, fig.subplots(rows, cols, sharex=sharex, squeeze=False)


def _response(frd: control.FrequencyResponseData) -> tuple[np.ndarray, np.ndarray]:
    """(Hz, complex L) of a SISO response."""
    omega = np.asarray(frd.omega)
    return omega / (2.0 * math.pi), np.asarray(frd.frdata).reshape(-1)


def _phase_deg(resp: np.ndarray, at: int) -> np.ndarray:
    """Unwrapped phase, shifted by whole turns so that it lies in (-360, 0] at index ``at``."""
    ph = np.degrees(np.unwrap(np.angle(resp)))
    shifted: np.ndarray = ph - 360.0 * math.ceil(ph[at] / 360.0)
    return shifted


def _bode(ax_mag: Any, ax_ph: Any, hz: np.ndarray, resp: np.ndarray, label: str, color: str) -> None:
    mag = 20.0 * np.log10(np.abs(resp))
    at = int(np.argmin(np.abs(mag)))
    ax_mag.semilogx(hz, mag, color=color, linewidth=1.1, label=label)
    ax_ph.semilogx(hz, _phase_deg(resp, at), color=color, linewidth=1.1)


def _finish_bode(fig: Any, ax_mag: Any, ax_ph: Any, nyquist_hz: float) -> None:
    ax_mag.axhline(0.0, color="0.4", linewidth=0.8)
    ax_mag.set_ylabel("|L| (dB)")
    ax_mag.set_ylim(-60.0, 80.0)
    for k in (-180.0, -540.0):
        ax_ph.axhline(k, color="0.4", linewidth=0.8, linestyle="--")
    ax_ph.set_ylabel("phase of L (deg)")
    ax_ph.set_xlabel("frequency (Hz)")
    ax_ph.set_ylim(-720.0, 90.0)
    for ax in (ax_mag, ax_ph):
        ax.grid(True, which="both", alpha=0.3)
        ax.axvline(nyquist_hz, color="0.55", linewidth=0.8, linestyle=":")
    handles, labels = ax_mag.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=8, frameon=False)


def _label(m: LoopMargins) -> str:
    pm = "-" if m.phase_margin_deg is None else f"{m.phase_margin_deg:.0f} deg"
    fc = "-" if m.crossover_hz is None else f"{m.crossover_hz:.3g} Hz"
    return f"{m.loop} {m.axis} ({m.channel}): PM {pm} at {fc}"


def draw_bode(report: MarginsReport, out_dir: Path) -> str:
    """Every loop at hover as modelled (lag and delay in it)."""
    fig, axes = _figure(2, 1, 2.6)
    hover_rows = [m for m in report.loops if m.about == "hover"]
    for m, color in zip(hover_rows, _COLORS):
        hz, resp = _response(report.responses[f"{m.loop}/{m.axis}@{m.about}"])
        _bode(axes[0, 0], axes[1, 0], hz, resp, _label(m), color)
    axes[0, 0].set_title(f"{report.scenario}, {report.controller}: loop transfers L(z) at hover", fontsize=10)
    _finish_bode(fig, axes[0, 0], axes[1, 0], 0.5 / report.dt_s)
    return save_figure(fig, out_dir, "bode")


def draw_nyquist(report: MarginsReport, out_dir: Path) -> str:
    """Every loop at hover near the critical point -1 (unit circle dashed)."""
    hover_rows = [m for m in report.loops if m.about == "hover"]
    cols = 3
    rows = max(1, math.ceil(len(hover_rows) / cols))
    fig, axes = _figure(rows, cols, 3.0, sharex=False)
    circle = np.exp(1j * np.linspace(0.0, 2.0 * math.pi, 361))
    for i, m in enumerate(hover_rows):
        ax = axes[i // cols, i % cols]
        _, resp = _response(report.responses[f"{m.loop}/{m.axis}@{m.about}"])
        ax.plot(resp.real, resp.imag, color="tab:blue", linewidth=1.1)
        ax.plot(resp.real, -resp.imag, color="tab:blue", linewidth=0.8, linestyle=":")
        ax.plot(circle.real, circle.imag, color="0.55", linewidth=0.8, linestyle="--")
        ax.plot([-1.0], [0.0], marker="+", color="tab:red", markersize=10)
        ax.set_xlim(-3.0, 1.5)
        ax.set_ylim(-2.25, 2.25)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{m.loop} {m.axis} ({m.channel})", fontsize=9)
    for j in range(len(hover_rows), rows * cols):
        axes[j // cols, j % cols].set_visible(False)
    fig.suptitle(f"{report.scenario}, {report.controller}: Nyquist of L(z) at hover, near -1", fontsize=10)
    return save_figure(fig, out_dir, "nyquist")


def draw_crosscheck(checks: Sequence[CrossCheck], dt_s: float, out_dir: Path) -> str:
    """The roll loop broken at its limiting element per case: phase with the predicted and simulated cycles."""
    fig, axes = _figure(2, 1, 2.6)
    for c, color in zip(checks, _COLORS[1:]):
        if c.limit_response is None:
            continue
        hz, resp = _response(c.limit_response)
        _bode(axes[0, 0], axes[1, 0], hz, resp, c.case, color)
        if c.simulated is not None:
            for ax in axes[:, 0]:
                ax.axvline(c.simulated.frequency_hz, color=color, linewidth=0.9, linestyle="-.")
        if c.predicted_hz is not None:
            axes[1, 0].plot([c.predicted_hz], [-180.0], marker="o", color=color, markersize=5)
    axes[0, 0].set_title(
        "roll loop broken at its limiting element: dots = predicted cycle (phase -180 deg), dash-dot = simulated cycle",
        fontsize=10,
    )
    axes[0, 0].set_xlim(1.0, 0.5 / dt_s)
    _finish_bode(fig, axes[0, 0], axes[1, 0], 0.5 / dt_s)
    return save_figure(fig, out_dir, "crosscheck")

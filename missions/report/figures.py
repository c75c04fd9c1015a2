"""The figure style every report shares, and drawing a figure so that a failure is a value.

Figures are matplotlib :class:`~matplotlib.figure.Figure` objects drawn on the
Agg canvas directly (no pyplot, no display, no global backend switch), saved
as PNGs under the report's folder.  :func:`draw_figure` runs one drawing and
returns a :class:`FigureResult`: a missing input or a plotting bug leaves the
other figures and the report standing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from missions.report.document import Block, Heading, Image, Paragraph

#: The reports' figure resolution (dots per inch).
FIG_DPI = 100
#: A report figure's width (inches).
FIG_WIDTH_IN = 10.0


@dataclass
class FigureResult:
    key: str
    title: str
    caption: str
    path: str | None = None
    """Relative to the output folder; None if not drawn."""
    error: str = ""
    failed: bool = False
    """True if drawing raised (a bug); False if only an input was missing."""


def blank_figure(width_in: float, height_in: float, dpi: int = FIG_DPI) -> Any:
    """An empty figure with constrained layout, on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def new_figure(rows: int, cols: int = 1, height: float = 2.2) -> tuple[Any, Any]:
    """A report-wide figure of ``rows`` x ``cols`` panels sharing their x axis, ``height`` inches a row.

    Returns the figure and its axes: a column of axes for one column, the 2D array otherwise.
    """
    fig = blank_figure(FIG_WIDTH_IN, 0.6 + height * rows)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    return fig, axes[:, 0] if cols == 1 else axes


def legend_above(fig: Any, ax: Any, ncols: int) -> None:
    """``ax``'s legend, for the whole figure, in ``ncols`` columns outside the panels."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=ncols, fontsize=8, frameon=False)


def inset(
    ax: Any, t: np.ndarray, curves: Sequence[tuple[np.ndarray, dict[str, Any]]], window: tuple[float, float]
) -> Any:
    """A zoomed inset in the upper part of ``ax`` (whose y range gets headroom for it), with its gray box."""
    lo_all = min(float(np.min(y)) for y, _ in curves)
    hi_all = max(float(np.max(y)) for y, _ in curves)
    r = (hi_all - lo_all) or 1.0
    ax.set_ylim(lo_all - 0.05 * r, hi_all + 0.85 * r)
    ins = ax.inset_axes((0.52, 0.56, 0.46, 0.40))
    m = (t >= window[0]) & (t <= window[1])
    for y, kw in curves:
        ins.plot(t[m], y[m], **kw)
    lo = min(float(np.min(y[m])) for y, _ in curves)
    hi = max(float(np.max(y[m])) for y, _ in curves)
    pad = 0.1 * (hi - lo) or 1e-6
    ins.set_xlim(*window)
    ins.set_ylim(lo - pad, hi + pad)
    ins.tick_params(labelsize=7)
    ins.grid(True, alpha=0.3)
    ax.indicate_inset_zoom(ins, edgecolor="0.4")
    return ins


def save_figure(fig: Any, out_dir: Path, key: str) -> str:
    """``fig`` as ``figures/<key>.png`` under ``out_dir``; returns that relative path."""
    rel = f"figures/{key}.png"
    (out_dir / "figures").mkdir(parents=True, exist_ok=True)
    fig.savefig(out_dir / rel, dpi=FIG_DPI)
    return rel


def draw_figure(key: str, title: str, caption: str, draw: Callable[[], str], missing: type[Exception]) -> FigureResult:
    """Run ``draw`` (which returns the saved figure's relative path) into a result.

    ``missing`` (an input the figure needs is not there) leaves the figure undrawn with the reason; any other
    exception is a plotting bug, kept as ``failed`` so that the report says it is incomplete.
    """
    res = FigureResult(key, title, caption)
    try:
        res.path = draw()
    except missing as exc:
        res.error = f"not drawn: {exc}"
    except Exception as exc:  # noqa: BLE001 - a plotting bug must not lose the runs or the other figures
        res.error, res.failed = f"not drawn: {type(exc).__name__}: {exc}", True
    return res


def figure_blocks(figures: Sequence[FigureResult], level: int = 3) -> list[Block]:
    """Each figure under its own heading, with its caption, or the reason it was not drawn."""
    out: list[Block] = []
    for f in figures:
        out.append(Heading(level, f.title))
        if f.path:
            out += [Image(f.path, f.title), Paragraph(f.caption)]
        else:
            out.append(Paragraph(f"{f.title}: {f.error}"))
    return out

"""The margins as document blocks (missions/report/document.py) for margins.md and for other reports.

:func:`margins_blocks` is what the realism ladder and the comparison call to
add a margins section: a heading, a sentence on what was linearized, the
table, and the figures when they were drawn.
"""

from __future__ import annotations

from collections.abc import Sequence

from missions.margins.analysis import LoopMargins, MarginsReport
from missions.margins.crosscheck import CrossCheck
from missions.report import Block, Heading, Image, Paragraph, Table

HEADERS = (
    "loop",
    "axis",
    "about",
    "broken at",
    "gain margin (dB)",
    "phase margin (deg)",
    "crossover (Hz)",
    "delay margin (ms)",
    "predicted limit cycle (Hz)",
)


def _num(v: float | None, fmt: str, none: str = "-") -> str:
    return none if v is None else format(v, fmt)


def row_cells(m: LoopMargins) -> list[str]:
    dm = None if m.delay_margin_s is None else m.delay_margin_s * 1e3
    cycle = "-" if m.limit_cycle_hz is None else f"{m.limit_cycle_hz:.1f} ({m.limit_cycle_element})"
    return [
        m.loop,
        m.axis,
        m.about,
        m.channel if m.loop != "horizontal" else f"{m.channel} (position path)",
        "inf" if m.gain_margin_db is None else f"{m.gain_margin_db:.1f} at {m.phase_crossover_hz:.3g} Hz",
        _num(m.phase_margin_deg, ".1f"),
        _num(m.crossover_hz, ".3g"),
        _num(dm, ".3g"),
        cycle,
    ]


def summary(report: MarginsReport) -> str:
    """One sentence: what was linearized, and whether the closed loop is stable."""
    lag = (
        "ideal motors"
        if report.motor_time_constant_linearized_s == 0.0
        else f"motor lag {report.motor_time_constant_up_s * 1e3:g}/{report.motor_time_constant_down_s * 1e3:g} ms "
        f"up/down linearized as {report.motor_time_constant_linearized_s * 1e3:g} ms (the mean)"
    )
    delay = f"{report.link_delay_steps} step(s) of link delay" if report.link_delay_steps else "no link delay"
    verdict = "stable" if report.stable else "**unstable**"
    return (
        f"`{report.scenario}` flown by `{report.controller}`, linearized at {1.0 / report.dt_s:g} Hz "
        f"(zero-order hold) with {lag} and {delay}: the closed loop at hover is {verdict} "
        f"(largest pole |z| = {report.spectral_radius:.4f})."
    )


def margins_blocks(report: MarginsReport, figures: Sequence[str] = (), level: int = 2) -> list[Block]:
    """A margins section: heading, summary, table, figures (paths relative to the report's folder)."""
    blocks: list[Block] = [
        Heading(level, f"Stability margins ({report.controller})"),
        Paragraph(summary(report)),
        Table(list(HEADERS), [row_cells(m) for m in report.loops]),
        Paragraph(
            "Each loop is broken at one point with the others closed (docs/margins.md); the delay margin is the "
            "extra delay the loop takes (negative: the modelled delay is already more, or the loop is unstable "
            "without it). The predicted limit cycle is where the loop broken at its limiting element crosses "
            "-180 deg with gain above 1."
        ),
    ]
    blocks.extend(Image(path, path.rsplit("/", 1)[-1]) for path in figures)
    return blocks


SUMMARY_HEADERS = (
    "case",
    "actuators (lag linearized, delay)",
    "closed loop",
    "roll PM (deg) at crossover (Hz)",
    "roll delay margin (ms)",
    "least delay margin (loop)",
    "predicted limit cycle (Hz)",
)


def _least_margin(report: MarginsReport) -> str:
    rows = [m for m in report.loops if m.about == "hover" and m.delay_margin_s is not None]
    if not rows:
        return "-"
    m = min(rows, key=lambda r: r.delay_margin_s if r.delay_margin_s is not None else 0.0)
    assert m.delay_margin_s is not None
    return f"{m.delay_margin_s * 1e3:.3g} ms ({m.loop} {m.axis})"


def summary_row(case: str, report: MarginsReport) -> list[str]:
    """One row per report: what a ladder rung's or a comparison's controller margins come to at hover."""
    roll = report.loop("attitude", "roll")
    pm = "-" if roll.phase_margin_deg is None else f"{roll.phase_margin_deg:.1f} at {_num(roll.crossover_hz, '.3g')}"
    cycles = sorted({round(m.limit_cycle_hz, 1) for m in report.loops if m.limit_cycle_hz is not None})
    return [
        case,
        f"{report.motor_time_constant_linearized_s * 1e3:g} ms, {report.link_delay_steps} step(s)",
        ("stable" if report.stable else "**unstable**") + f" (max abs z {report.spectral_radius:.3f})",
        pm,
        _num(None if roll.delay_margin_s is None else roll.delay_margin_s * 1e3, ".3g"),
        _least_margin(report),
        ", ".join(f"{c:g}" for c in cycles) or "-",
    ]


def summary_blocks(cases: Sequence[tuple[str, MarginsReport]], level: int = 2) -> list[Block]:
    """A compact margins section over several reports (a ladder's rungs, a comparison's controllers)."""
    return [
        Heading(level, "Stability margins"),
        Paragraph(
            "Each case's loops linearized at hover from its controller and plant objects at the control rate, with "
            "its motor lag (the mean of up and down) and link delay (docs/margins.md; `dscquad margins SCENARIO "
            "--controller KIND --out DIR` for every loop, Bode and Nyquist). State level: an estimator in the "
            "loop adds its own lag, which is not linearized here."
        ),
        Table(list(SUMMARY_HEADERS), [summary_row(case, r) for case, r in cases]),
    ]


def crosscheck_blocks(checks: Sequence[CrossCheck], figure: str | None, level: int = 2) -> list[Block]:
    rows = []
    for c in checks:
        sim = c.simulated
        rows.append(
            [
                c.case,
                _num(None if c.delay_margin_s is None else c.delay_margin_s * 1e3, ".3g"),
                _num(c.predicted_hz, ".1f", "none"),
                "diverged" if sim is None else f"{sim.frequency_hz:.1f}",
                "-" if sim is None else f"{sim.amplitude:.2g}",
                _num(None if c.error is None else 100.0 * c.error, ".1f"),
            ]
        )
    blocks: list[Block] = [
        Heading(level, "Cross-check against the simulator (roll loop)"),
        Table(["case", "delay margin (ms)", "predicted (Hz)", "simulated (Hz)", "U2 amplitude (N)", "error (%)"], rows),
    ]
    if figure is not None:
        blocks.append(Image(figure, "crosscheck"))
    return blocks

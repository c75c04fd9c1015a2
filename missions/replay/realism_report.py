"""The realism ladder's report: a table, one finding per rung, the figures, and how to rerun it."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any

from dscquad.types import RunOutcome
from missions.metrics import WINDOW_START_S
from missions.replay.claims import NEAR_PERFECT_FRACTION
from missions.replay.realism_rungs import REALISM_DIR, RUNGS, TAU_RANGE_S, RungResult, TauSweep
from missions.report import Block, BulletList, Heading, Image, Paragraph, Preformatted, Table

#: The ladder's own bounds' basis (missions.replay.realism_rungs.rung_bounds): not repeated per finding.
_BASIS = "the replay's 'almost perfect tracking' (1 % of 2 m)"


# ------------------------------------------------------------------------------------------- the report
def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.2g} %"


def _num(x: Any, fmt: str = ".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _summary_numbers(r: RungResult) -> dict[str, float]:
    m = r.run.metrics or {}
    clip = m.get("clipped_fraction_by_side") or {}
    return {
        "rms_xy": r.rms_xy_m(),
        "rms_z": float((m.get("rms_error_m") or {}).get("z") or 0.0),
        "alloc": float(clip.get("allocation") or 0.0),
        "motors": float(clip.get("motors") or 0.0),
    }


def _finding(r: RungResult, below: RungResult | None) -> str:
    if not r.run.ok:
        return f"**{r.key}** FAILED: {r.run.why()}."
    m, thr = r.max_xy_m(), r.threshold_m
    est = (r.run.metrics or {}).get("estimation_error") or {}
    est_rms = (est.get("position_m") or {}).get("rms")
    if not r.breaks:
        text = f"**{r.key}** holds on every criterion with the paper's gains (max |e_X|, |e_Y| = {m:.3g} m)."
    else:
        text = f"**{r.key}**: the paper's gains cannot fly this rung: {r.why()}."
    if r.verdict is not None and r.verdict.bounds.basis != _BASIS:
        text += f" Bounds: {r.verdict.bounds.basis}."
    if below is not None and below.run.ok:
        a, b = _summary_numbers(below), _summary_numbers(r)
        text += (
            f" From {below.rung.key}: tracking RMS |e_XY| {a['rms_xy']:.3g} -> {b['rms_xy']:.3g} m, RMS e_Z "
            f"{a['rms_z']:.2g} -> {b['rms_z']:.2g} m, allocation clipping {100 * a['alloc']:.2g} -> "
            f"{100 * b['alloc']:.2g} % of steps."
        )
    if r.twin is not None:
        text += " " + r.twin.attribution(r.cycle_hz())
    if est_rms is not None:
        text += f" Estimation error {est_rms:.2g} m RMS (3D)."
        if r.max_xy_m() > thr and r.rms_xy_m() < 3.0 * est_rms:
            text += " The controller tracks its estimate: the tracking error is the position source's, not the gains'."
    if r.sweep is not None:
        text += _sweep_finding(r.sweep)
    return text


def _sweep_finding(s: TauSweep) -> str:
    """What a rung's tau sweep found: the taus that pass every criterion, or what failed most."""
    if s.error:
        return f" Tau sweep failed: {s.error}."
    b_tau = s.best()
    lo, hi = TAU_RANGE_S
    n_bad = sum(o is not RunOutcome.COMPLETED for o in s.outcomes)
    passing = s.passing()
    if b_tau is None:
        text = f" No tau in [{lo:g}, {hi:g}] s completed."
    elif passing:
        text = (
            f" {len(passing)} of {len(s.taus)} taus of the sweep pass every criterion "
            f"({', '.join(f'{t:.3g}' for t in passing)} s); the best, {b_tau[0]:.3g} s, tracks to max "
            f"{b_tau[1]:.3g} m."
        )
    else:
        common = Counter(c for f in s.failed for c in f.split("; ") if c).most_common(2)
        text = (
            f" No tau in [{lo:g}, {hi:g}] s passes every criterion (most failed: "
            + ", ".join(f"{c} on {n} of {len(s.taus)}" for c, n in common)
            + f"); the smallest error is at tau {b_tau[0]:.3g} s (max {b_tau[1]:.3g} m)."
        )
    if n_bad:
        text += f" {n_bad} of {len(s.outcomes)} taus diverged or failed."
    return text


def _verdict_rows(results: Sequence[RungResult]) -> list[list[str]]:
    rows = []
    for r in results:
        if not r.run.ok:
            rows.append([r.key, "FAILED", r.run.why(), "-", "-", "-"])
            continue
        v = r.verdict
        cyc = "-"
        if v is not None and v.oscillation.detected:
            w = max((s for s in v.oscillation.signals if s.signal.startswith("omega")), key=lambda s: s.amplitude)
            cyc = f"{v.oscillation.frequency_hz:.3g} Hz, motors +-{w.amplitude:.3g} rad/s"
        where = "-"
        if r.twin is not None:
            t = r.twin.verdict.oscillation
            where = (
                f"actuators ({r.twin.actuators}): {t.frequency_hz:.3g} Hz at state level"
                if t.detected
                else "sensors/estimator (none at state level)"
            )
        elif r.cycle_hz() is not None:
            where = "state level: the rung's actuators"
        failed = ", ".join(c.criterion.value for c in v.failed) if v is not None else "not judged"
        bounds = "-"
        if v is not None:
            b = v.bounds
            bounds = f"{b.tracking_xy_m:.3g} / {b.tracking_z_m:.3g} m" + (
                " (3 x the position source's stated accuracy)" if b.basis != _BASIS else ""
            )
        rows.append([r.key, r.word, failed or "-", cyc, where, bounds])
    return rows


def margins_blocks(results: Sequence[RungResult]) -> list[Block]:
    """The stability margins of every completed rung (missions.margins, issue 17 item 2): the section that
    explains a rung the paper's gains cannot fly.  A rung whose margins cannot be computed is named."""
    from missions.margins import compute_margins, summary_blocks

    cases, failed = [], []
    for r in results:
        if not r.run.ok or r.run.scenario is None:
            continue
        try:
            cases.append((r.key, compute_margins(r.run.scenario)))
        except Exception as exc:  # noqa: BLE001 - a margin that cannot be computed is reported, the ladder stands
            failed.append(f"{r.key}: {type(exc).__name__}: {exc}")
    blocks: list[Block] = summary_blocks(cases, level=2) if cases else [Heading(2, "Stability margins")]
    if failed:
        blocks.append(Paragraph("Not computed: " + "; ".join(failed) + "."))
    return blocks


def report_blocks(
    results: Sequence[RungResult],
    figures: Sequence[tuple[str, str, str]],
    command: str,
    started: str,
    wall_s: float,
    transport: str,
) -> list[Block]:
    ok = all(r.run.ok for r in results)
    b: list[Block] = [Heading(1, "Realism ladder: what flight hardware costs the paper's cascade")]
    b.append(
        Paragraph(
            ("**COMPLETE**" if ok and all(p for _, p, _ in figures) else "**INCOMPLETE**")
            + f": {sum(r.run.ok for r in results)} of {len(results)} rung runs completed. "
            f"Transport: {transport}. Started {started} UTC, took {wall_s:.1f} s."
        )
    )
    if command:
        b.append(Paragraph(f"Command: `{command}`"))
    b.append(Heading(2, "What holds, what fails, and why"))
    held = [r for r in results if r.run.ok and not r.breaks]
    b.append(
        Paragraph(
            f"{len(held)} of {len(results)} rungs hold on every criterion with the paper's gains "
            "(docs/judging.md: tracking x, y, z, yaw; saturation; effort; no limit cycle). A rung with a detected "
            "limit cycle never holds."
        )
    )
    b.append(
        Table(
            ["rung", "paper's gains", "failed criteria", "limit cycle", "the cycle comes from", "tracking x,y / z"],
            _verdict_rows(results),
        )
    )
    cannot = [r for r in results if r.run.ok and r.breaks]
    if cannot:
        b.append(BulletList([f"**{r.key}**: the paper's gains cannot fly it: {r.why()}." for r in cannot]))
    b.extend(margins_blocks(results))
    b.append(
        Paragraph(
            "Each rung adds to the one above it (4b branches off 4 and is not built on). At sensor level `nominal` "
            "has noise-free sensors with their real rates and latencies, `noise` the sensors' default errors "
            "(docs/sensors.md); the estimator starts from the scenario's initial state (a mid-air start cannot align "
            "itself). Errors are of the true state against the reference over t >= "
            f"{WINDOW_START_S:g} s. A rung holds when every criterion of the judge holds (docs/judging.md): "
            f"max |e_X|, |e_Y| within {NEAR_PERFECT_FRACTION:.0%} of the reference's peak-to-peak (the replay's "
            "'almost perfect tracking'), |e_Z| within 5 cm, yaw within 5 deg, widened on a noisy sensor-level rung "
            "to 3 x its position source's stated accuracy; clipped steps at most 5 %; motor-command effort at most "
            "10 % of their mean; and no limit cycle in the motor commands, attitude or U2/U3. A sensor-level rung "
            "with a cycle is flown again at state level with its actuators (its state-level twin) to tell whether "
            "the actuators or the estimator make it."
        )
    )
    b.append(Heading(2, "Rungs"))
    b.append(
        Table(["rung", "adds", "to"], [[r.key, r.title + ": " + r.adds, r.on or "the paper's scenario"] for r in RUNGS])
    )
    b.append(Heading(2, "Results"))
    rows = []
    for r in results:
        m = r.run.metrics or {}
        if not r.run.ok:
            rows.append([r.key, f"FAILED: {r.run.why()}"] + ["-"] * 9)
            continue
        est = m.get("estimation_error") or {}
        clip = m.get("clipped_fraction_by_side") or {}
        lag = m.get("dsc_lag_rms_rad") or {}
        rms_z = (m.get("rms_error_m") or {}).get("z")
        b_tau = r.sweep.best() if r.sweep is not None else None
        rows.append(
            [
                r.key,
                r.word,
                _num(r.rms_xy_m()),
                _num(r.max_xy_m()),
                _num(rms_z),
                _num((est.get("position_m") or {}).get("rms")),
                _num((est.get("attitude_deg") or {}).get("rms")),
                f"{_pct(clip.get('motors'))} / {_pct(clip.get('allocation'))}",
                f"{_num(math.degrees(lag['theta']) if lag.get('theta') is not None else None)} / "
                f"{_num(math.degrees(lag['phi']) if lag.get('phi') is not None else None)}",
                "-" if b_tau is None else f"{b_tau[0]:.3g} s ({b_tau[1]:.3g} m)",
                r.run.outcome.value,
            ]
        )
    b.append(
        Table(
            [
                "rung",
                "paper's gains",
                "tracking RMS |e_XY| (m)",
                "max |e_X|,|e_Y| (m)",
                "RMS e_Z (m)",
                "estimation RMS position (m)",
                "estimation RMS attitude (deg)",
                "clipped steps: motors / allocation",
                "DSC lag RMS theta / phi (deg)",
                "best tau (its max error)",
                "outcome",
            ],
            rows,
        )
    )
    b.append(Heading(2, "Findings"))
    by_key = {r.key: r for r in results}
    b.append(BulletList([_finding(r, by_key.get(f"{r.base}-{r.rung.on}") if r.rung.on else None) for r in results]))
    b.append(Heading(2, "Figures"))
    for title, path, caption in figures:
        b.append(Heading(3, title))
        if path:
            b.append(Image(path, title))
            b.append(Paragraph(caption))
        else:
            b.append(Paragraph(f"not drawn: {caption}"))
    b.append(Heading(2, "Reproduce"))
    lines = [command or "dscquad replay --realism", "# one rung, or its tau sweep:"]
    for r in results[:1]:
        lines.append(f"dscquad run {REALISM_DIR}/scenarios/{r.key}.toml --out runs/{r.key}")
        if r.sweep is not None:
            lines.append(f"dscquad sweep {REALISM_DIR}/sweeps/{r.key}.toml --out runs/{r.key}-tau")
    b.append(Preformatted("\n".join(lines)))
    b.append(
        Paragraph(
            "The rung runs go through the replay's transport (by default the two MAVLink processes in lockstep, "
            "bit-identical to the in-process float32 twin); the tau sweeps run on the sweep's scalar in-process "
            "engine in float64, so their tau = 0.1 s point is close to, not equal to, the rung's run. One difference "
            "is not small: HIL_GPS carries latitude and longitude in 1e-7 deg (1.1 cm north, 0.75 cm east at PX4's "
            "home), the size of the RTK's own error, which the two-process RTK rungs see and the sweeps do not. "
            "Defaults and "
            "their sources: docs/sensors.md, docs/estimator.md, docs/sensor_level.md."
        )
    )
    return b

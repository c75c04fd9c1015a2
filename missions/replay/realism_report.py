"""The realism ladder's report: a table, one finding per rung, the figures, and how to rerun it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from missions.metrics import WINDOW_START_S
from missions.replay.claims import NEAR_PERFECT_FRACTION
from missions.replay.document import (
    Block,
    BulletList,
    Heading,
    Image,
    Paragraph,
    Preformatted,
    Table,
)
from missions.replay.realism_rungs import REALISM_DIR, RUNGS, TAU_RANGE_S, RungResult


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
        text = f"**{r.key}** holds: max |e_X|, |e_Y| = {m:.3g} m <= {thr:g} m with the paper's gains."
    else:
        text = f"**{r.key}** BREAKS the paper's gains: max |e_X|, |e_Y| = {m:.3g} m > {thr:g} m."
    if below is not None and below.run.ok:
        a, b = _summary_numbers(below), _summary_numbers(r)
        text += (
            f" From {below.rung.key}: tracking RMS |e_XY| {a['rms_xy']:.3g} -> {b['rms_xy']:.3g} m, RMS e_Z "
            f"{a['rms_z']:.2g} -> {b['rms_z']:.2g} m, allocation clipping {100 * a['alloc']:.2g} -> "
            f"{100 * b['alloc']:.2g} % of steps."
        )
        if b["alloc"] > 0.2 and b["alloc"] > 2.0 * a["alloc"]:
            text += (
                f" The attitude loop oscillates (at about {r.oscillation_hz():.2g} Hz in U2): a limit cycle that "
                "the motor limits bound; the position tracking survives it."
            )
    if est_rms is not None:
        text += f" Estimation error {est_rms:.2g} m RMS (3D)."
        if r.breaks and r.rms_xy_m() < 3.0 * est_rms:
            text += " The controller tracks its estimate: the error is the position source's, not the gains'."
    s = r.sweep
    if s is not None and s.error:
        text += f" Tau sweep failed: {s.error}."
    elif s is not None:
        b_tau = s.best()
        lo, hi = TAU_RANGE_S
        n_bad = sum(o != "completed" for o in s.outcomes)
        if b_tau is None:
            text += f" No tau in [{lo:g}, {hi:g}] s completed."
        else:
            text += f" Best tau of the sweep: {b_tau[0]:.3g} s (max {b_tau[1]:.3g} m, RMS {b_tau[2]:.3g} m)"
            if b_tau[1] <= thr:
                text += ", within the bound." if r.breaks else "."
            else:
                text += f"; no tau in [{lo:g}, {hi:g}] s brings it under {thr:g} m."
        if n_bad:
            text += f" {n_bad} of {len(s.outcomes)} taus diverged or failed."
    return text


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
    b.append(
        Paragraph(
            "Each rung adds to the one above it (4b branches off 4 and is not built on). At sensor level `nominal` "
            "has noise-free sensors with their real rates and latencies, `noise` the sensors' default errors "
            "(docs/sensors.md); the estimator starts from the scenario's initial state (a mid-air start cannot align "
            "itself). Errors are of the true state against the reference over t >= "
            f"{WINDOW_START_S:g} s; a rung breaks the paper's gains when max |e_X| or |e_Y| exceeds "
            f"{NEAR_PERFECT_FRACTION:.0%} of the reference's peak-to-peak (the replay's 'almost perfect tracking')."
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
                "BREAKS" if r.breaks else "holds",
                _num(r.rms_xy_m()),
                _num(r.max_xy_m()),
                _num(rms_z),
                _num((est.get("position_m") or {}).get("rms")),
                _num((est.get("attitude_deg") or {}).get("rms")),
                f"{_pct(clip.get('motors'))} / {_pct(clip.get('allocation'))}",
                f"{_num(math.degrees(lag['theta']) if lag.get('theta') is not None else None)} / "
                f"{_num(math.degrees(lag['phi']) if lag.get('phi') is not None else None)}",
                "-" if b_tau is None else f"{b_tau[0]:.3g} s ({b_tau[1]:.3g} m)",
                r.run.outcome,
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

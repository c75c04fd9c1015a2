"""The comparison report: controllers, the paper's claims against the baselines, tables, margins, figures.

Written into the output folder as ``report.md`` (figures linked), ``report.html``
(self-contained) with :mod:`missions.report`, and ``comparison.json``
(every measure, margin and verdict, for scripts).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.control.backstepping import TERM_COUNTS
from autopilot.control.registry import declaration_of, is_builtin, label, resolve
from dscquad.runtime import atomic_write_text
from missions.compare.flights import Flight
from missions.compare.measures import Measures
from missions.compare.robustness import SweepOutcome
from missions.compare.seeds import stat, summarize
from missions.compare.verdicts import DSC, Verdict
from missions.metrics import SETTLE_BAND_M, WINDOW_START_S
from missions.replay.runs import NOISE, NOMINAL, UNCERTAIN
from missions.report import (
    Block,
    BulletList,
    FigureResult,
    Heading,
    Paragraph,
    Table,
    figure_blocks,
    software_blocks,
    write_document,
)


@dataclass
class CompareSettings:
    transport: str
    command: str
    started_utc: str
    wall_s: float
    controllers: list[str]
    scenarios: list[str]
    seeds: int = 1
    realistic: bool = False
    sweeps_skipped: str = ""
    """Why there are no robustness sweeps ('' when they ran)."""


def _f(x: float, fmt: str, scale: float = 1.0) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x * scale, fmt)


def headline_rows(flights: Sequence[Flight], sweeps: Sequence[SweepOutcome]) -> tuple[list[str], list[list[str]]]:
    """The comparison table of the report's top (one row per controller)."""
    headers = [
        "controller",
        f"max abs e_XY {NOMINAL} (mm)",
        f"max abs e_XY {UNCERTAIN[1]} (mm)",
        f"max abs e_XY {NOISE} (mm)",
        f"int (U2^2+U3^2) dt {NOMINAL} / {NOISE} (N^2 s)",
        f"clipped {NOISE} (%)",
        f"RMS step change theta_d, phi_d {NOISE} (deg)",
        f"RMS step change motor commands {NOISE} (rad/s)",
        "control call median / p99 (us)",
        "mass margin (x nominal)",
        "noise margin (x SDs)",
    ]
    rows = []
    kinds = list(dict.fromkeys(f.controller for f in flights))
    for kind in kinds:
        by = {f.run.key: f.measures for f in flights if f.controller == kind}

        def g(scenario: str, attr: str, fmt: str, scale: float = 1.0, by: dict[str, Measures] = by) -> str:
            m = by.get(scenario)
            return _f(getattr(m, attr), fmt, scale) if m is not None and m.ok else "FAILED" if m else "-"

        nom = by.get(NOMINAL)
        eff = " / ".join(
            _f(m.effort.get("u23_n2s", math.nan), ".3g") if m is not None and m.ok else "-"
            for m in (nom, by.get(NOISE))
        )
        cost = f"{_f(nom.step_median_us, '.1f')} / {_f(nom.step_p99_us, '.1f')}" if nom is not None else "-"
        margins = {s.spec: s.margin_text() for s in sweeps if s.controller == kind}
        rows.append(
            [
                label(kind),
                g(NOMINAL, "max_xy_m", ".3g", 1e3),
                g(UNCERTAIN[1], "max_xy_m", ".3g", 1e3),
                g(NOISE, "max_xy_m", ".3g", 1e3),
                eff,
                g(NOISE, "clipped_fraction", ".1f", 100.0),
                g(NOISE, "d_att_sp_rms_deg", ".3g"),
                g(NOISE, "d_motor_rms_rad_s", ".3g"),
                cost,
                margins.get("compare-mass", "-"),
                margins.get("compare-noise", "-"),
            ]
        )
    return headers, rows


def holds_rows(
    measures: Sequence[Measures], controllers: Sequence[str], scenarios: Sequence[str]
) -> tuple[list[str], list[list[str]]]:
    """What holds, what fails and why: one row per scenario and controller, over the seeds."""
    headers = ["scenario", "controller", "verdict", "held on seeds", "failed criteria (on how many seeds)", "why"]
    rows = []
    for sc in scenarios:
        for kind in controllers:
            s = summarize(measures, kind, sc)
            if s.seeds:
                rows.append([sc, label(kind), s.word, s.held_text(), s.failed_text(), s.example or "-"])
    return headers, rows


#: The over-seeds table's columns: (header, unit scale, format, what of a Measures).
_SEED_COLUMNS: tuple[tuple[str, float, str, Callable[[Measures], float]], ...] = (
    ("max abs e_XY (mm)", 1e3, ".3g", lambda m: m.max_xy_m),
    ("max abs e_Z (mm)", 1e3, ".3g", lambda m: m.max_m.get("z", math.nan)),
    ("clipped (%)", 100.0, ".2g", lambda m: m.clipped_fraction),
    ("effort (% of mean motor speed)", 100.0, ".2g", lambda m: m.effort_fraction),
    ("RMS step change motor commands (rad/s)", 1.0, ".3g", lambda m: m.d_motor_rms_rad_s),
    ("RMS step change attitude setpoint before any filter: theta_bar, phi_bar (deg)", 1.0, ".3g",
     lambda m: m.d_att_raw_rms_deg),
    ("RMS step change attitude setpoint tracked: theta_d, phi_d (deg)", 1.0, ".3g", lambda m: m.d_att_sp_rms_deg),
)  # fmt: skip


def seeds_rows(
    measures: Sequence[Measures], controllers: Sequence[str], scenarios: Sequence[str]
) -> tuple[list[str], list[list[str]]]:
    """Every figure of every scenario and controller as the mean over seeds +- its 95 % interval."""
    headers = ["scenario", "controller", "seeds held", *(c[0] for c in _SEED_COLUMNS), "limit cycle (Hz; seeds)"]
    rows = []
    for sc in scenarios:
        for kind in controllers:
            s = summarize(measures, kind, sc)
            if not s.seeds:
                continue
            cyc = stat(measures, kind, sc, lambda m: m.cycle_hz)
            rows.append(
                [sc, label(kind), s.held_text()]
                + [stat(measures, kind, sc, get).text(fmt, scale) for _, scale, fmt, get in _SEED_COLUMNS]
                + [f"{cyc.text('.3g')} ({cyc.n} of {s.seeds})" if cyc.n else "none"]
            )
    return headers, rows


def _detail_rows(flights: Sequence[Flight]) -> list[list[str]]:
    rows = []
    for f in sorted(
        flights, key=lambda f: (f.run.key, list(dict.fromkeys(x.controller for x in flights)).index(f.controller))
    ):
        m = f.measures
        if not m.ok:
            rows.append([f.run.key, label(f.controller), f"FAILED: {m.why}"] + ["-"] * 10)
            continue
        rows.append(
            [
                f.run.key,
                label(f.controller),
                "completed",
                " / ".join(_f(m.max_m.get(a, math.nan), ".3g", 1e3) for a in "xyz"),
                " / ".join(_f(m.rms_m.get(a, math.nan), ".3g", 1e3) for a in "xyz"),
                _f(m.max_yaw_deg, ".3g"),
                _f(m.effort.get("u1_n2s", math.nan), ".5g"),
                _f(m.effort.get("u23_n2s", math.nan), ".4g"),
                _f(m.effort.get("u4_n2m2s", math.nan), ".3g"),
                f"{_f(m.alloc_clipped_fraction, '.1f', 100)} / {_f(m.motor_clipped_fraction, '.1f', 100)}",
                _f(m.d_att_sp_rms_deg, ".3g"),
                _f(m.d_motor_rms_rad_s, ".3g"),
                f"{_f(m.step_median_us, '.1f')} / {_f(m.step_p99_us, '.1f')}",
            ]
        )
    return rows


def _controller_rows(controllers: Sequence[str]) -> list[list[str]]:
    rows = []
    for kind in controllers:
        try:
            cls = resolve(kind)
            where = f"{cls.__module__}.{cls.__qualname__}" if is_builtin(kind) else label(kind)
        except Exception as exc:  # noqa: BLE001 - shown, the report goes on
            where = f"cannot load: {exc}"
        declared = declaration_of(kind)
        title, terms = (declared.title, declared.terms) if declared is not None else ("a user's controller", "-")
        rows.append([label(kind), where, title, terms])
    return rows


def _blocks(
    flights: Sequence[Flight],
    sweeps: Sequence[SweepOutcome],
    verdicts: Sequence[Verdict],
    figures: Sequence[FigureResult],
    settings: CompareSettings,
    complete: bool,
    by_seed: Sequence[Sequence[Verdict]] = (),
    extra: Sequence[Block] = (),
    extra_flights: Sequence[Flight] = (),
) -> list[Block]:
    b: list[Block] = [
        Heading(1, "dscquad compare: the paper's DSC cascade against integrator backstepping and a PX4-style PID")
    ]
    failed = [f for f in [*flights, *extra_flights] if not f.run.ok]
    bad_sweeps = [s for s in sweeps if s.error]
    if complete:
        b.append(
            Paragraph(
                f"**COMPLETE**: all {len(flights)} flights and {len(sweeps)} sweeps completed, every figure drawn."
            )
        )
    else:
        why = "; ".join([f"{label(f.controller)} on {f.run.key} FAILED ({f.run.why()})" for f in failed]
                        + [f"{s.spec} with {label(s.controller)}: {s.error}" for s in bad_sweeps]
                        + [f"{x.title}: {x.error}" for x in figures if x.failed])  # fmt: skip
        b.append(Paragraph(f"**INCOMPLETE**: {why}"))
    b.append(
        Paragraph(f"Transport: {settings.transport}. Started {settings.started_utc} UTC, took {settings.wall_s:.1f} s.")
    )
    b.append(Paragraph(f"Command: `{settings.command}`"))

    measures = [f.measures for f in flights]
    b.append(Heading(2, "What holds, what fails, and why"))
    b.append(
        Paragraph(
            f"Every flight judged on every criterion (docs/judging.md): tracking x, y, z within 5 cm and yaw within "
            "5 deg (widened on a sensor-level plant to 3 x its position source's stated accuracy), at most 5 % of "
            "steps clipped, motor-command effort at most 10 % of their mean, no limit cycle in the motor commands, "
            f"attitude or U2/U3. Over {settings.seeds} seed{'s' if settings.seeds > 1 else ''} per scenario"
            + (" (seed 0 is the scenario as written; each other seed draws every noise stream afresh)."
               if settings.seeds > 1 else ".")
        )
    )  # fmt: skip
    headers, rows = holds_rows(measures, settings.controllers, settings.scenarios)
    b.append(Table(headers, rows))
    cannot = sorted({r[0] for r in rows if r[1] == label(DSC) and r[2] != "holds"})
    if cannot:
        b.append(
            Paragraph(
                "The paper's gains (dsc) cannot fly "
                + ", ".join(f"`{c}`" for c in cannot)
                + " on every seed: the table names the failed criteria."
            )
        )
    b.append(Heading(3, "Every figure over the seeds"))
    headers, rows = seeds_rows(measures, settings.controllers, settings.scenarios)
    b.append(Table(headers, rows))
    b.append(
        Paragraph(
            "Mean +- the 95 % interval over the seeds (Student's t); smoothness is measured at the same points for "
            "every controller: the motor commands, and the attitude setpoint before any controller-internal filter "
            "(DSC: theta_bar of eq. 8, before its filter; the PID: the thrust vector's attitude before the tilt "
            "limit; backstepping: its virtual control). The tracked setpoint theta_d is DSC's filter output, so its "
            "column compares different points."
        )
    )
    b.extend(_margins_blocks(flights))

    b.append(Heading(2, "Controllers"))
    b.append(
        Table(
            ["controller", "class", "what it is", "terms of what its horizontal loop differentiates"],
            _controller_rows(settings.controllers),
        )
    )
    b.append(Paragraph("Derivations, tuning and the term counts: docs/controllers.md."))

    b.append(Heading(2, "The paper's claims against the baselines"))
    if verdicts:
        b.append(
            Table(
                ["claim", "against", "verdict (seed 0)", "held on seeds", "evidence (seed 0)"],
                [[_CLAIM[v.claim], label(v.baseline), v.word, _held_on(v, by_seed), v.summary] for v in verdicts],
            )
        )
        b.append(
            Paragraph(
                "A claim holds against a baseline when DSC is at least as good on every criterion listed, does not "
                "hold when it is worse on every one, and holds in part otherwise (lower is better, except the "
                "margins). "
                "The numbers are this comparison's flights and sweeps; claim 1 is a count of the expressions "
                "(docs/controller_terms.py, sympy)."
            )
        )
    else:
        b.append(Paragraph("Not judged: the comparison did not include dsc."))

    b.append(Heading(2, "Comparison" + (" (seed 0)" if settings.seeds > 1 else "")))
    headers, rows = headline_rows([f for f in flights if f.seed == 0], sweeps)
    b.append(Table(headers, rows))
    b.append(
        Paragraph(
            f"Errors are of the true state over t >= {WINDOW_START_S:g} s; effort and smoothness over the same window; "
            "clipped: steps on which the allocation or the motors clipped a speed (whole flight). Margins: the range "
            "of the sweep's values around nominal where the flight passes every criterion of the sweep (below), "
            f"no longer max abs e_X, e_Y within {SETTLE_BAND_M * 100:g} cm alone."
        )
    )
    b.append(Heading(3, "Every flight"))
    b.append(
        Table(
            [
                "scenario",
                "controller",
                "status",
                "max abs e X / Y / Z (mm)",
                "RMS e X / Y / Z (mm)",
                "max yaw error (deg)",
                "int U1^2 dt (N^2 s)",
                "int (U2^2+U3^2) dt (N^2 s)",
                "int U4^2 dt (N^2 m^2 s)",
                "clipped: allocation / motors (%)",
                "RMS step change theta_d, phi_d (deg)",
                "RMS step change omega (rad/s)",
                "control call median / p99 (us)",
            ],
            _detail_rows([f for f in flights if f.seed == 0]),
        )  # fmt: skip
    )
    timed = sorted({f.measures.timed_in for f in flights if f.measures.timed_in})
    b.append(
        Paragraph(
            "Cost of a control step: the wall time of each FlightCore.control call (reference sample + controller "
            f"step + the output check), timed with perf_counter_ns in the {' and the '.join(timed) or 'process'} on "
            "this machine, every step of the flight; python benchmarks/controllers.py measures the controllers alone."
        )
    )

    b.extend(extra)

    b.append(Heading(2, "Robustness margins"))
    if settings.sweeps_skipped:
        b.append(Paragraph(f"Not swept: {settings.sweeps_skipped}."))
    for rule in dict.fromkeys(f"{s.spec}: {s.rule}" for s in sweeps if s.rule):
        b.append(Paragraph(f"Pass rule of {rule}."))
    srows = []
    for s in sweeps:
        pts = ", ".join(
            f"{v:g}: {_f(e, '.3g', 1e3)} mm{'' if ok else ' FAIL (' + (why or 'completed') + ')'}"
            for v, e, ok, why in zip(s.values, s.max_xy_m, s.passed, s.failed or [""] * len(s.values))
        )
        srows.append([s.spec, label(s.controller), s.param or "-", s.margin_text(), pts or s.error, f"`{s.command}`"])
    b.append(Table(["sweep", "controller", "varies", "margin", "max abs e_XY at each value", "reproduce"], srows))
    b.append(
        Paragraph(
            "compare-mass: eq. 15 with the plant's mass scaled (the controllers keep the nominal model); "
            "compare-noise: the noise scenario's SDs scaled. The limit-cycle criterion needs each run's per-step "
            "table, so every controller flies on the sweep's scalar engine (docs/sweeps.md)."
        )
    )

    b.append(Heading(2, "Figures"))
    b.extend(figure_blocks(figures))

    b.append(Heading(2, "Settings"))
    b.append(
        BulletList(
            [
                f"Scenarios: {', '.join(settings.scenarios)} (missions/scenarios/*.toml), each flown by every "
                "controller with its own gains: dsc the scenario's [gains] (eq. 16), the others their defaults "
                "(docs/controllers.md).",
                f"Controllers: {', '.join(label(k) for k in settings.controllers)}.",
                "Flights: OUT/<controller>/<scenario>/ (timeseries.csv, metrics.json, telemetry.tlog); sweeps: "
                "OUT/sweeps/<sweep>-<controller>/ (results.csv); every number above: comparison.json.",
            ]
        )
    )
    b.extend(software_blocks())
    return b


def _held_on(v: Verdict, by_seed: Sequence[Sequence[Verdict]]) -> str:
    """On how many seeds the claim held against the baseline (each seed's flights judged alone)."""
    if not by_seed:
        return "-"
    held = sum(any(w.claim == v.claim and w.baseline == v.baseline and w.holds is True for w in s) for s in by_seed)
    return f"{held} of {len(by_seed)}"


def _margins_blocks(flights: Sequence[Flight]) -> list[Block]:
    """The stability margins of every scenario and controller (seed 0; missions.margins, issue 17 item 2)."""
    from missions.margins import compute_margins, summary_blocks

    cases, failed = [], []
    for f in flights:
        if f.seed != 0 or f.run.scenario is None:
            continue
        case = f"{f.run.key} / {label(f.controller)}"
        try:
            cases.append((case, compute_margins(f.run.scenario, f.controller)))
        except Exception as exc:  # noqa: BLE001 - a controller the linearization cannot take is named, not fatal
            failed.append(f"{case}: {type(exc).__name__}: {exc}")
    blocks: list[Block] = summary_blocks(cases, level=3) if cases else [Heading(3, "Stability margins")]
    if failed:
        blocks.append(Paragraph("Not computed: " + "; ".join(failed) + "."))
    return blocks


_CLAIM = {
    "terms": "1. DSC removes the explosion of terms",
    "uncertainty": "2. robust to model uncertainty",
    "noise": "3. robust to measurement noise",
}


def write_report(
    flights: Sequence[Flight],
    sweeps: Sequence[SweepOutcome],
    verdicts: Sequence[Verdict],
    figures: Sequence[FigureResult],
    settings: CompareSettings,
    out_dir: Path,
    by_seed: Sequence[Sequence[Verdict]] = (),
    extra: Sequence[Block] = (),
    extra_json: dict[str, Any] | None = None,
    extra_flights: Sequence[Flight] = (),
) -> tuple[Path, Path, bool]:
    """report.md, report.html and comparison.json in ``out_dir``; returns the two report paths and completeness.

    ``extra``: sections after the flights' tables (the disturbance table, the tuned gains'); ``extra_json``:
    their rows for comparison.json; ``extra_flights``: flights of those sections only (the tuned gains'),
    counted in completeness and listed in comparison.json, not in the tables above.
    """
    complete = (
        all(f.run.ok for f in [*flights, *extra_flights])
        and not any(s.error for s in sweeps)
        and not any(x.failed for x in figures)
    )
    blocks = _blocks(flights, sweeps, verdicts, figures, settings, complete, by_seed, extra, extra_flights)
    md, html = write_document(blocks, out_dir, "dscquad compare report")
    ms = [f.measures for f in flights]
    doc: dict[str, Any] = {
        "settings": settings.__dict__,
        "complete": complete,
        "flights": [f.measures.as_dict() for f in flights],
        "sweeps": [
            {
                "spec": s.spec, "controller": s.controller, "param": s.param, "values": s.values,
                "max_xy_m": [None if not math.isfinite(e) else e for e in s.max_xy_m], "passed": s.passed,
                "outcomes": [o.value for o in s.outcomes], "margin": s.margin_text(), "command": s.command,
                "error": s.error,
            }
            for s in sweeps
        ],
        "verdicts": [
            {"claim": v.claim, "against": v.baseline, "verdict": v.word, "held_on_seeds": _held_on(v, by_seed),
             "summary": v.summary} for v in verdicts
        ],
        "holds": [dict(zip(h, r)) for h, rs in [holds_rows(ms, settings.controllers, settings.scenarios)] for r in rs],
        "over_seeds": [dict(zip(h, r)) for h, rs in [seeds_rows(ms, settings.controllers, settings.scenarios)]
                       for r in rs],
        "term_counts": dict(TERM_COUNTS),
    }  # fmt: skip
    if extra_flights:
        doc["extra_flights"] = [f.measures.as_dict() for f in extra_flights]
    doc.update(extra_json or {})

    def js(fh: Any) -> None:
        json.dump(doc, fh, indent=2, allow_nan=False)
        fh.write("\n")

    atomic_write_text(out_dir / "comparison.json", js)
    return md, html, complete

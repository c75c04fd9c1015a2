"""The sweep report: report.md and report.html over the results table, with the figures a reader looks at.

Built on the document model of :mod:`missions.report` and written by its
renderers; the figures are :mod:`missions.sweep.figures`, the margins
:mod:`missions.sweep.margin`, and rows are read through
:mod:`missions.sweep.reading` only.  Sections: the counts and the pass rule,
what varied, the margins along each grid parameter, the pass rate by Monte
Carlo parameter, the spread of the error, the figures, the worst completed
runs, and the runs that diverged or failed.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from missions.report import Block, BulletList, Heading, Image, Paragraph, Table, write_document
from missions.sweep.figures import plot_envelope, plot_errors, plot_map, plot_tau, tau_axis
from missions.sweep.margin import Margin, margin
from missions.sweep.paths import FLOAT, INT
from missions.sweep.reading import (
    OUTCOMES,
    completed,
    detail,
    failed_criteria,
    metric,
    outcome,
    passed,
    run_id,
    value,
)
from missions.sweep.rows import Row
from missions.sweep.spec import Criteria, SweepSpec
from missions.sweep.store import read_results

__all__ = ["Margin", "margin", "pass_rule", "report_blocks", "write_report"]


def pass_rule(c: Criteria) -> str:
    """The ``[criteria]`` pass rule in words (every criterion of the judge the spec bounds, docs/judging.md)."""
    parts = [
        f"max |e_X|, |e_Y| <= {c.pass_max_error_xy_m:g} m",
        f"max |e_Z| <= {c.pass_max_error_z_m:g} m",
        f"max |e_psi| <= {c.pass_max_yaw_error_deg:g} deg",
        f"clipped steps <= {100 * c.pass_max_clipped_fraction:g} %",
    ]
    if c.pass_max_effort_fraction < 10.0:
        parts.append(f"motor-command effort <= {100 * c.pass_max_effort_fraction:g} % of their mean")
    if c.pass_no_limit_cycle:
        parts.append("no limit cycle (missions.judge)")
    return "the run completes, over [3 s, end] " + ", ".join(parts)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _header(spec: SweepSpec, rows: Sequence[Row]) -> list[Block]:
    """The title, the pass rule, the counts, and what was fixed or is missing."""
    count = Counter(outcome(r) for r in rows)
    b: list[Block] = [Heading(1, f"Sweep report: {spec.name}")]
    if spec.settings.description:
        b.append(Paragraph(spec.settings.description))
    b.append(
        Paragraph(
            f"Base scenario `{spec.settings.base}`; spec `{spec.source}`.\n"
            f"Pass: {pass_rule(spec.criteria)}. Diverged: the model's sanity bounds tripped, or a tracking error "
            f"above {spec.criteria.diverged_error_m:g} m after 3 s."
        )
    )
    b.append(
        Table(
            ["runs in spec", "in table", *(o.value for o in OUTCOMES), "passed"],
            [[str(len(spec.runs)), str(len(rows)), *(str(count[k]) for k in OUTCOMES), str(sum(map(passed, rows)))]],
        )
    )
    fails = Counter(c for r in rows for c in failed_criteria(r))
    if fails:
        b.append(Paragraph("Failed criteria (runs): " + ", ".join(f"{c} {n}" for c, n in fails.most_common()) + "."))
    if len(rows) < len(spec.runs):
        b.append(
            Paragraph(f"**Incomplete:** {len(spec.runs) - len(rows)} runs are not in the table yet; rerun the sweep.")
        )
    if spec.fixed:
        b.append(Paragraph("Fixed for every run: " + ", ".join(f"`{k} = {v!r}`" for k, v in spec.fixed) + "."))
    return b


def _varied(spec: SweepSpec) -> list[Block]:
    """Each axis: how its values were chosen, and which (a grid's first 12, or the draws)."""
    rows = []
    for a in spec.axes:
        if a.random:
            args = ", ".join(
                f"{k} {_fmt(getattr(a, k))}" for k in ("low", "high", "mean", "sd") if getattr(a, k) is not None
            )
            how = (f"{a.dist} ({args})" if args else a.dist) + (f" of {list(a.values)}" if a.values else "")
            vals = f"{spec.settings.samples} draws, seed {spec.settings.seed}"
        else:
            how = "grid"
            more = f", ... ({len(a.values)})" if len(a.values) > 12 else ""
            vals = ", ".join(_fmt(v) for v in a.values[:12]) + more
        rows.append([f"`{a.param}`", how, vals])
    return [Heading(2, "What varied"), Table(["parameter", "how", "values"], rows)]


def _margins(spec: SweepSpec, rows: Sequence[Row]) -> list[Block]:
    """Along each numeric grid axis: where every run passes (others at nominal, worst case) or does not diverge."""
    grid = [a for a in spec.grid_axes if spec.info(a.param).kind in (FLOAT, INT)]
    if not grid:
        return []
    others = len(spec.axes) > 1
    table = []
    for a in grid:
        unit = spec.info(a.param).unit
        mp = margin(spec, rows, a.param, passed)
        mw = margin(spec, rows, a.param, passed, hold_others=False) if others else mp
        ms = margin(spec, rows, a.param, completed, hold_others=False)
        table.append([f"`{a.param}`", mp.text(unit), mw.text(unit), ms.text(unit, "diverges")])
    return [
        Heading(2, "Margins"),
        Paragraph(
            "The contiguous range around the nominal value where every run passes "
            f"(max |e_X|, |e_Y| <= {spec.criteria.pass_max_error_xy_m:g} m after 3 s) or does not diverge.  "
            '"at nominal": the other grid parameters held at their nominal values (random ones never are: every '
            'draw must pass); "worst case": every tested value of the others must pass.'
        ),
        Table(["parameter", "passes, others at nominal", "passes, worst case", "does not diverge, worst case"], table),
    ]


def _pass_bins(rows: Sequence[Row], path: str, n: int = 5) -> list[str]:
    pairs = sorted((float(v), passed(r)) for r in rows if (v := value(r, path)) is not None)
    out = []
    for chunk in np.array_split(np.arange(len(pairs)), n):
        if not chunk.size:
            out.append("-")
            continue
        lo, hi = pairs[chunk[0]][0], pairs[chunk[-1]][0]
        rate = sum(pairs[i][1] for i in chunk) / chunk.size
        out.append(f"{lo:.3g} to {hi:.3g}: {rate:.0%}")
    return out


def _monte_carlo(spec: SweepSpec, rows: Sequence[Row]) -> list[Block]:
    """The pass rate over five equal-count bins of each drawn (continuous) parameter."""
    mc = [a for a in spec.axes if a.random and a.dist != "choice" and a.param != "noise.seed"]
    if not mc:
        return []
    return [
        Heading(2, "Pass rate by Monte Carlo parameter"),
        Paragraph("Runs split into five equal-count bins of each drawn parameter."),
        Table(
            ["parameter", *(f"bin {i + 1}" for i in range(5))],
            [[f"`{a.param}`", *_pass_bins(rows, a.param)] for a in mc],
        ),
    ]


def _max_xy(rows: Sequence[Row]) -> list[tuple[float, Row]]:
    """(max |e_XY|, row) of every completed run that measured it."""
    return [(e, r) for r in rows if completed(r) and (e := metric(r, "max_xy_m")) is not None]


def _spread(rows: Sequence[Row]) -> list[Block]:
    xy = np.array([e for e, _ in _max_xy(rows)], dtype=float)
    if not xy.size:
        return []
    q = np.percentile(xy, [5, 50, 95])
    return [
        Paragraph(
            f"max(|e_X|, |e_Y|) over completed runs: 5 % {q[0]:.4g} m, median {q[1]:.4g} m, "
            f"95 % {q[2]:.4g} m, worst {xy.max():.4g} m."
        )
    ]


def _figures(spec: SweepSpec, rows: Sequence[Row], out: Path) -> list[Block]:
    """Draw the figures into ``out`` and say what each shows (or why there is none)."""
    if not rows:
        return [Heading(2, "Figures"), Paragraph("(No results yet.)")]
    plot_errors(spec, rows, out / "errors.png")
    b: list[Block] = [Heading(2, "Figures"), Heading(3, "Tracking error distributions"), Image("errors.png", "errors")]
    what = plot_map(spec, rows, out / "map.png")
    if what is None:
        b.append(Paragraph("(No pass/fail map: fewer than two numeric parameters vary.)"))
    else:
        b.append(Heading(3, f"Pass/fail map: {what}"))
        if "plant.mass_scale" in what and "plant.inertia_scale" in what:
            b.append(Paragraph("Gold stars: the paper's two uncertainty cases (Section V-B2)."))
        b.append(Image("map.png", "map"))
    tau = tau_axis(spec)
    if tau is not None:
        stable, passing = margin(spec, rows, tau, completed), margin(spec, rows, tau, passed)
        plot_tau(spec, rows, tau, stable, out / "tau.png")
        b += [
            Heading(3, "Stability edge along tau"),
            Paragraph(f"Stable (no run diverged) for {stable.text('s', 'diverges')}; passes for {passing.text('s')}."),
            Image("tau.png", "tau"),
        ]
    env = plot_envelope(spec, rows, out, out / "envelope.png")
    if env:
        b += [Heading(3, f"Trajectory envelope ({env})"), Image("envelope.png", "envelope")]
    return b


def _worst(spec: SweepSpec, rows: Sequence[Row]) -> list[Block]:
    """The five completed runs with the largest horizontal error, with their parameters."""
    worst = sorted(_max_xy(rows), key=lambda er: -er[0])[:5]
    if not worst:
        return []
    return [
        Heading(2, "Worst completed runs"),
        Table(
            ["run", *(f"`{p}`" for p in spec.params), "max |e_XY| m"],
            [[run_id(r), *(_fmt(value(r, p)) for p in spec.params), f"{e:.4g}"] for e, r in worst],
        ),
    ]


def _bad(spec: SweepSpec, rows: Sequence[Row]) -> list[Block]:
    """The first ten runs that diverged or failed, with their parameters and why."""
    bad = [r for r in rows if not completed(r)][:10]
    if not bad:
        return []
    items = []
    for r in bad:
        vals = ", ".join(f"{p} = {_fmt(value(r, p))}" for p in spec.params)
        items.append(f"{run_id(r)} ({vals}): {outcome(r).value}: {detail(r)}")
    return [Heading(2, "Diverged and failed runs (first 10)"), BulletList(items)]


def report_blocks(spec: SweepSpec, rows: Sequence[Row], out: Path) -> list[Block]:
    """The whole report over ``rows`` (the spec's runs in the table), drawing its figures into ``out``."""
    analysis = [*_margins(spec, rows), *_monte_carlo(spec, rows), *_spread(rows)] if rows else []
    return [
        *_header(spec, rows),
        *_varied(spec),
        *analysis,
        *_figures(spec, rows, out),
        *_worst(spec, rows),
        *_bad(spec, rows),
    ]


def write_report(spec: SweepSpec, out_dir: str | Path) -> Path:
    """Write the figures, report.md and report.html into ``out_dir`` (the sweep's results folder); return report.md."""
    out = Path(out_dir)
    ids = {t.run_id for t in spec.runs}
    rows = [r for r in read_results(out, {p: spec.info(p) for p in spec.params}) if run_id(r) in ids]
    md, _ = write_document(report_blocks(spec, rows, out), out, f"dscquad sweep report: {spec.name}")
    return md

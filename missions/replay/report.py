"""The replay report: runs, claims, figures and settings as one document, written as report.md and report.html.

:func:`build_report` takes the scenario runs of one replay (completed or not)
and writes into an output folder::

    figures/fig3a.png ... fig5.png   the paper's figures, redrawn from this replay
    report.md                        figures linked relatively
    report.html                      self-contained (figures embedded)

The report's first line says whether the replay is complete.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.control.dsc import DscGains
from dscquad.quadrotor import QuadrotorParams
from missions.metrics import SETTLE_BAND_M, WINDOW_START_S
from missions.replay.claims import (
    FLIGHT_CHECK_HEADERS,
    NEAR_PERFECT_FRACTION,
    ROUGHNESS_RATIO_MAX,
    SMALL_LAG_TAUS,
    SMOOTHING_RATIO_MAX,
    Claim,
    evaluate_claims,
    flight_test_checks,
)
from missions.replay.figures import draw_figures
from missions.replay.runs import ReplaySettings, ScenarioRun, TlogInfo
from missions.report import (
    Block,
    BulletList,
    FigureResult,
    Heading,
    Link,
    Paragraph,
    Table,
    figure_blocks,
    software_blocks,
    write_document,
)
from missions.scenario import InitialState, PlantUncertainty, Scenario
from sitl.sensors import NoiseParams
from sitl.wind import WindParams


@dataclass
class Report:
    runs: list[ScenarioRun]
    claims: list[Claim]
    figures: list[FigureResult]
    md_path: Path
    html_path: Path

    @property
    def complete(self) -> bool:
        return (
            bool(self.runs)
            and all(r.ok for r in self.runs)
            and not any(f.failed for f in self.figures)
            and not any(c.measured.startswith("error") for c in self.claims)
        )


def _integrator() -> str:
    from sitl.model import QuadrotorModel

    doc = inspect.getdoc(QuadrotorModel.equations_of_motion) or "?"
    return (
        f"{doc.splitlines()[0].rstrip('.')} (sitl.model.QuadrotorModel); fixed step dt, inputs held over the step (ZOH)"
    )


def _source_of(doc: str) -> str:
    if "not in the paper" in doc or "docs/model.md" in doc or "is missing" in doc:
        return "chosen (the paper is silent)"
    if "(eq." in doc:
        return "paper " + doc[doc.index("(eq.") + 1 : doc.index(")", doc.index("(eq."))]
    return "paper"


#: The paper's symbols for the nominal model's fields (eq. 14) and the gains' (eq. 16), as inline math.
MODEL_SYMBOLS = {
    "mass_kg": "m", "ixx_kg_m2": "I_x", "iyy_kg_m2": "I_y", "izz_kg_m2": "I_z", "k_f_n_s2": "k_f",
    "k_m_nm_s2": "k_m", "c_t_n_s_m": "c_t", "c_r_nm_s2": "c_r", "arm_m": "l", "rotor_inertia_kg_m2": "I_r",
    "omega_min_rad_s": r"\omega_{min}", "omega_max_rad_s": r"\omega_{max}", "g_m_s2": "g",
}  # fmt: skip
AXIS_SYMBOLS = {"x": "X", "y": "Y", "z": "Z", "roll": r"\phi", "pitch": r"\theta", "yaw": r"\psi"}
GAIN_SYMBOLS = {"lam": r"\lambda_{{{a}}}", "eta1": r"\eta_{{1{a}}}", "eta2": r"\eta_{{2{a}}}", "c": "c_{{{a}}}"}
TOP_GAIN_SYMBOLS = {
    "tau_theta_s": r"\tau_\theta",
    "tau_phi_s": r"\tau_\phi",
    "max_tilt_rad": r"|\bar\theta|, |\bar\phi|",
}
#: The parameter docs name symbols in ASCII (they are also the vehicle's parameter docs): the paper's way here.
_DOC_MATH: tuple[tuple[str, Callable[[re.Match[str]], str]], ...] = (
    (r"\|(theta|phi)_bar\|", lambda m: f"$|\\bar\\{m.group(1)}|$"),
    (r"\blambda\b", lambda m: "$\\lambda$"),
    (r"\beta_([12])\b", lambda m: f"$\\eta_{m.group(1)}$"),
    (r"\btau_(theta|phi)\b", lambda m: f"$\\tau_\\{m.group(1)}$"),
    (r"\b(I_[xyzr]|k_[fm]|c_[tr])\b", lambda m: f"${m.group(1)}$"),
    (r"\b(mass|arm|gravity|slope) ([mlgc])\b", lambda m: f"{m.group(1)} ${m.group(2)}$"),
)


def doc_math(doc: str) -> str:
    """A parameter's doc with its symbols as the paper writes them (inline math).

    >>> print(doc_math("logistic robustness gain eta_1 (eq. 13)"))
    logistic robustness gain $\\eta_1$ (eq. 13)
    """
    for pattern, repl in _DOC_MATH:
        doc = re.sub(pattern, repl, doc)
    return doc


def _symbol(obj: Any, name: str, prefix: str) -> str:
    if name in MODEL_SYMBOLS:
        return f"${MODEL_SYMBOLS[name]}$"
    if prefix and name in GAIN_SYMBOLS:
        return "$" + GAIN_SYMBOLS[name].format(a=AXIS_SYMBOLS[prefix.rstrip(".")]) + "$"
    if name in TOP_GAIN_SYMBOLS:
        return f"${TOP_GAIN_SYMBOLS[name]}$"
    return ""


def _param_rows(obj: Any, default: Any, prefix: str = "", symbols: bool = False) -> list[list[str]]:
    rows = []
    for f in dataclasses.fields(obj):
        value, dvalue = getattr(obj, f.name), getattr(default, f.name)
        if "unit" not in f.metadata:
            continue
        src = _source_of(f.metadata["doc"])
        if value != dvalue:
            src = f"set by the scenario (default {dvalue:g})"
        doc = doc_math(f.metadata["doc"])
        row = [prefix + f.name, f"{value:g}", f.metadata["unit"], doc, src]
        if symbols:
            row.insert(1, _symbol(obj, f.name, prefix))
        rows.append(row)
    return rows


def _scenario_choices(sc: Scenario) -> list[str]:
    """The scenario's settings that differ from the defaults of their sections."""
    out = []
    for section, obj, default in (
        ("initial", sc.initial, InitialState()),
        ("plant", sc.plant_uncertainty, PlantUncertainty()),
        ("wind", sc.wind, WindParams()),
        ("noise", sc.noise, NoiseParams()),
    ):
        diffs = [
            f"{f.name} = {getattr(obj, f.name)!r}"
            for f in dataclasses.fields(obj)
            if getattr(obj, f.name) != getattr(default, f.name)
        ]
        if diffs:
            out.append(f"[{section}] " + ", ".join(diffs))
    return out


def _fmt_num(x: Any, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _tlog_summary(tl: TlogInfo) -> str:
    top = sorted(tl.types.items(), key=lambda kv: -kv[1])[:3]
    kinds = ", ".join(f"{k} {n}" for k, n in top) + (", ..." if len(tl.types) > 3 else "")
    bad = f", {tl.bad_messages} unparsed" if tl.bad_messages else ""
    return f"{tl.messages} messages over {tl.span_s:.1f} s ({kinds}){bad}"


def _status(
    runs: Sequence[ScenarioRun], claims: Sequence[Claim], figures: Sequence[FigureResult], complete: bool
) -> Paragraph:
    """The report's first line: COMPLETE, or INCOMPLETE with what failed."""
    if complete:
        return Paragraph(f"**COMPLETE**: all {len(runs)} scenarios completed and every figure was drawn.")
    failed = [r for r in runs if not r.ok]
    why = "; ".join(f"{r.key} FAILED ({r.why()})" for r in failed)
    broken = [f.title for f in figures if f.failed] + [c.key for c in claims if c.measured.startswith("error")]
    if broken:
        why = "; ".join(x for x in (why, "report errors in " + ", ".join(broken)) if x)
    return Paragraph(f"**INCOMPLETE**: {len(runs) - len(failed)} of {len(runs)} scenarios completed. {why}")


def _header(settings: ReplaySettings) -> list[Block]:
    """How the replay was flown: transport, start, wall time, command and controller."""
    b: list[Block] = [
        Paragraph(f"Transport: {settings.transport}. Started {settings.started_utc} UTC, took {settings.wall_s:.1f} s.")
    ]
    if settings.command:
        b.append(Paragraph(f"Command: `{settings.command}`"))
    if settings.controller:
        b.append(
            Paragraph(
                f"Controller: every scenario flown by `{settings.controller}` (--controller); the figures' and "
                "claims' words are the paper's, about its DSC cascade (theta_bar, theta_d are what this "
                "controller logs under those names, docs/controllers.md)."
            )
        )
    return b


def _scenario_section(runs: Sequence[ScenarioRun]) -> list[Block]:
    b: list[Block] = [Heading(2, "Scenarios")]
    failed = [r for r in runs if not r.ok]
    rows = []
    for r in runs:
        m = r.metrics or {}
        mx = m.get("max_error_m") or {}
        files = tuple(Link(Path(f).name, f) for f in r.files)
        tl = r.tlog
        tlog = "-" if tl is None else tl.error or _tlog_summary(tl)
        rows.append(
            [
                r.key,
                "completed" if r.ok else f"FAILED: {r.why()}",
                r.scenario.run.description if r.scenario else r.source,
                f"{m.get('steps', 0)} / {m.get('planned_steps', r.scenario.steps if r.scenario else '?')}",
                f"{r.wall_s:.1f}",
                ", ".join(f"{k.upper()} {_fmt_num(mx.get(k), '.2g')}" for k in "xyz") if mx else "-",
                _fmt_num(m.get("settle_time_xy_s"), ".2f"),
                tlog,
                files or "-",
            ]
        )
    b.append(
        Table(
            [
                "scenario",
                "status",
                "description",
                "steps",
                "wall (s)",
                f"max abs error t>={WINDOW_START_S:g}s (m)",
                "XY settle (s)",
                "telemetry log",
                "files",
            ],
            rows,
        )
    )
    if failed:
        b.append(
            Paragraph(
                "A FAILED run's data is kept for diagnosis as timeseries.partial.csv / metrics.partial.json next to "
                "FAILED.txt; it feeds no figure and no claim.",
            )
        )
    return b


def _claims_section(claims: Sequence[Claim]) -> list[Block]:
    b: list[Block] = [Heading(2, "Claims of Section V")]
    held = sum(c.holds is True for c in claims)
    not_held = sum(c.holds is False for c in claims)
    unmeasured = sum(c.holds is None for c in claims)
    b.append(Paragraph(f"{held} hold, {not_held} do not hold, {unmeasured} not measured."))
    b.append(
        Table(
            ["#", "where", "the paper says", "measured as", "tolerance", "this run", "holds", "note"],
            [
                [str(i + 1), c.where, c.paper, c.measure, c.tolerance, c.measured, c.verdict, c.note]
                for i, c in enumerate(claims)
            ],
        )
    )
    b.append(
        Paragraph(
            "Tolerances: 'about v' holds within half a decade of v (a factor sqrt(10) either way), since the paper "
            "gives orders of magnitude (1e-3 m, 1e-4 m); a stated range ('0.005 m to 0.010 m') is taken as printed; "
            f"'almost perfect' is a largest error of at most {NEAR_PERFECT_FRACTION:.0%} of the reference's "
            f"peak-to-peak over t >= {WINDOW_START_S:g} s; 'small lags' is a delay of at most {SMALL_LAG_TAUS:g} "
            f"filter time constants; 'smooth' is a dsc_smoothing_ratio of at most {SMOOTHING_RATIO_MAX:g} and a "
            f"second-difference RMS of at most {ROUGHNESS_RATIO_MAX:g}x the noise-free run's. Errors are of the "
            "true state (not the measurement). A claim that does not hold is a finding, not a replay failure: "
            "the exit code reflects failed runs only.",
        )
    )
    return b


def _checks_section(runs: Sequence[ScenarioRun]) -> list[Block]:
    checks = flight_test_checks(runs)
    n_hold = sum(c.verdict is not None and c.verdict.holds for c in checks)
    b: list[Block] = [Heading(2, "What else a flight test would check")]
    b.append(
        Paragraph(
            f"Beside the paper's claims (their words and verdicts above are unchanged), every run judged on every "
            f"criterion a flight test checks (docs/judging.md): {n_hold} "
            f"of {len(checks)} hold. Tracking is of the true state over t >= {WINDOW_START_S:g} s; saturation is the "
            "fraction of steps with a clipped motor speed; effort is the motor commands' RMS above 2 Hz over their "
            "mean; the limit-cycle detector looks at the motor commands, the attitude and U2/U3."
        )
    )
    b.append(Table(FLIGHT_CHECK_HEADERS, [c.row() for c in checks]))
    return b


def _settings_section(runs: Sequence[ScenarioRun]) -> list[Block]:
    b: list[Block] = [Heading(2, "Settings"), Paragraph(f"Integrator: {_integrator()}.")]
    loaded = [r for r in runs if r.scenario is not None]
    b.append(
        Table(
            ["scenario", "duration (s)", "dt (s)", "steps", "reference", "settings off their defaults"],
            [
                [
                    r.key,
                    f"{r.scenario.run.duration_s:g}",
                    f"{r.scenario.run.dt_s:g}",
                    str(r.scenario.steps),
                    r.scenario.reference_kind,
                    "\n".join(_scenario_choices(r.scenario)) or "-",
                ]
                for r in loaded
                if r.scenario is not None
            ],
        )
    )
    if loaded:
        first = loaded[0].scenario
        assert first is not None
        others = [
            r.key
            for r in loaded[1:]
            if r.scenario is not None and (r.scenario.nominal, r.scenario.gains) != (first.nominal, first.gains)
        ]
        b.append(
            Paragraph(
                "Nominal model (what the controller believes; the plant is it scaled by [plant] mass_scale and "
                "inertia_scale) and gains"
                + (
                    f", as used by {loaded[0].key}; {', '.join(others)} use other values (see their scenario files)."
                    if others
                    else ", the same in every scenario of this replay."
                ),
            )
        )
        b.append(
            Table(
                ["parameter", "symbol", "value", "unit", "meaning", "source"],
                _param_rows(first.nominal, QuadrotorParams(), symbols=True),
            )
        )
        grows = []
        dg = DscGains()
        for axis in ("x", "y", "z", "roll", "pitch", "yaw"):
            grows += _param_rows(getattr(first.gains, axis), getattr(dg, axis), f"{axis}.", symbols=True)
        grows += _param_rows(first.gains, dg, symbols=True)
        for row in grows:
            if row[5].startswith("paper"):
                row[5] = "paper eq. 16"
        b.append(Table(["gain", "symbol", "value", "unit", "meaning", "source"], grows))
        noisy = [r for r in loaded if r.scenario is not None and r.scenario.noise.enabled]
        for r in noisy:
            assert r.scenario is not None
            b.append(
                Paragraph(
                    f"Noise of {r.key} (chosen: the paper's eq. 18 with its levels is missing), "
                    f"seed {r.scenario.noise.seed}:",
                )
            )
            b.append(
                Table(
                    ["state", "SD", "unit", "source"],
                    [
                        row[:1] + row[1:3] + ["chosen (the paper is silent)"]
                        for row in _param_rows(r.scenario.noise, r.scenario.noise)
                    ],
                )
            )
    b.append(
        BulletList(
            [
                f"Metrics window: t >= {WINDOW_START_S:g} s (missions.metrics.WINDOW_START_S); settling band "
                f"{SETTLE_BAND_M:g} m (missions.metrics.SETTLE_BAND_M).",
                "Departures from the printed equations (signs, drag on airspeed): docs/model.md.",
            ],
        )
    )
    return b + software_blocks()


def _blocks(
    runs: Sequence[ScenarioRun],
    claims: Sequence[Claim],
    figures: Sequence[FigureResult],
    settings: ReplaySettings,
    complete: bool,
) -> list[Block]:
    return [
        Heading(1, "dscquad replay of Section V: DSC sliding-mode control of a quadrotor"),
        _status(runs, claims, figures, complete),
        *_header(settings),
        *_scenario_section(runs),
        *_claims_section(claims),
        *_checks_section(runs),
        Heading(2, "Figures"),
        *figure_blocks(figures),
        *_settings_section(runs),
    ]


def build_report(runs: Sequence[ScenarioRun], out_dir: str | Path, settings: ReplaySettings) -> Report:
    """Draw the figures, measure the claims and write report.md and report.html into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = list(runs)
    figures = draw_figures(runs, out)
    claims = evaluate_claims(runs)
    report = Report(runs, claims, figures, out / "report.md", out / "report.html")
    blocks = _blocks(runs, claims, figures, settings, report.complete)
    write_document(blocks, out, "dscquad replay report")
    return report

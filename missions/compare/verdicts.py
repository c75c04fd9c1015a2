"""The paper's two claims, judged against each baseline from a comparison's measures.

The claims (Section IV-B and the abstract):

1. *terms*: dynamic surface control removes backstepping's "explosion of terms";
2. *uncertainty*: its sliding modes are robust to model uncertainty;
3. *noise*: ... and to measurement noise.

Each comparison is a list of criteria, each a plain comparison of two
measured numbers (lower is better).  Against one baseline a claim **holds**
when DSC is at least as good on every criterion, **does not hold** when it is
worse on every one, and holds **in part** otherwise; the text names each
criterion with both numbers, so a reader can weigh them.  Claim 1 is a count
(docs/controllers.md, ``TERM_COUNTS``), with the measured cost per step beside it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from autopilot.control.backstepping import TERM_COUNTS
from autopilot.control.declaration import Role
from autopilot.control.registry import label, with_role
from missions.compare.measures import Measures
from missions.compare.robustness import SweepOutcome
from missions.replay.runs import NOISE, NOMINAL, UNCERTAIN

#: The controller the claims are about (its declaration's role: the paper's DSC cascade).
(DSC,) = with_role(Role.SUBJECT)
#: The baselines claim 1 is judged against (integrator backstepping: the explosion of terms is its).
TERMS_BASELINES: tuple[str, ...] = with_role(Role.TERMS_BASELINE)


@dataclass(frozen=True)
class Criterion:
    """One number of DSC against the same number of a baseline; lower is better unless ``higher_better``."""

    what: str
    dsc: float
    other: float
    unit: str
    fmt: str = ".3g"
    higher_better: bool = False

    @property
    def measured(self) -> bool:
        return not (math.isnan(self.dsc) or math.isnan(self.other))

    @property
    def dsc_better_or_equal(self) -> bool:
        return self.dsc >= self.other if self.higher_better else self.dsc <= self.other

    def _show(self, x: float) -> str:
        if math.isinf(x) or (self.higher_better and x == 0.0 and "margin" in self.what):
            return "fails at nominal"
        return f"{format(x, self.fmt)} {self.unit}".strip()

    def text(self, other: str) -> str:
        if not self.measured:
            return f"{self.what}: not measured"
        return f"{self.what}: DSC {self._show(self.dsc)} vs {other} {self._show(self.other)}"


@dataclass
class Verdict:
    claim: str
    baseline: str
    holds: bool | None
    """True: holds; False: does not hold; None: in part (or not measured)."""
    summary: str
    criteria: list[Criterion] = field(default_factory=list)

    @property
    def word(self) -> str:
        if self.holds is True:
            return "holds"
        if self.holds is False:
            return "does not hold"
        return "in part" if any(c.measured for c in self.criteria) or self.claim == "terms" else "not measured"


def _judge(claim: str, baseline: str, criteria: list[Criterion]) -> Verdict:
    measured = [c for c in criteria if c.measured]
    if not measured:
        return Verdict(claim, baseline, None, "not measured (a flight or sweep is missing)", criteria)
    better = [c for c in measured if c.dsc_better_or_equal]
    worse = [c for c in measured if not c.dsc_better_or_equal]
    holds: bool | None = True if not worse else (False if not better else None)
    name = label(baseline)
    parts = []
    if better:
        parts.append("DSC is at least as good on " + "; ".join(c.text(name) for c in better))
    if worse:
        parts.append(f"{name} is better on " + "; ".join(c.text(name) for c in worse))
    return Verdict(claim, baseline, holds, ". ".join(parts) + ".", criteria)


def _m(measures: Sequence[Measures], kind: str, scenario: str) -> Measures | None:
    for m in measures:
        if m.controller == kind and m.scenario == scenario and m.ok:
            return m
    return None


def _margin_hi(sweeps: Sequence[SweepOutcome], kind: str, spec: str) -> float:
    """The largest passing value of the margin (nan: not measured; 0: fails at nominal)."""
    for s in sweeps:
        if s.controller == kind and s.spec == spec and s.margin is not None and not s.error:
            return 0.0 if s.margin.hi is None else s.margin.hi
    return math.nan


def _margin_lo(sweeps: Sequence[SweepOutcome], kind: str, spec: str) -> float:
    """The smallest passing value of the margin (nan: not measured; inf: fails at nominal)."""
    for s in sweeps:
        if s.controller == kind and s.spec == spec and s.margin is not None and not s.error:
            return math.inf if s.margin.lo is None else s.margin.lo
    return math.nan


def verdict_terms(measures: Sequence[Measures], baseline: str) -> Verdict:
    dsc_cost = _cost(measures, DSC)
    bs_cost = _cost(measures, baseline)
    t = TERM_COUNTS
    ratio = t["backstepping/nu1_ddot"] / t["dsc/theta_d_dot"]
    cost = ""
    if math.isfinite(dsc_cost) and math.isfinite(bs_cost):
        cost = (
            f" Evaluating them is another matter: organised as a chain of intermediate quantities, a "
            f"backstepping control call took {bs_cost:.1f} us against DSC's {dsc_cost:.1f} us "
            f"({bs_cost / dsc_cost:.2f}x, median over the nominal flight, wall time on this machine as loaded "
            f"while it ran; benchmarks/controllers.py times the controllers alone), not the {ratio:.0f}x the term "
            "counts suggest: the explosion is in the size of the expressions, not in the run time."
        )
    summary = (
        f"Holds. All DSC needs of the horizontal loop is theta_d_dot = (theta_bar - theta_d)/tau (eq. 11): "
        f"{t['dsc/theta_d_dot']} terms when fully expanded, against {t['backstepping/nu1_dot']} for the first and "
        f"{t['backstepping/nu1_ddot']:,} for the second derivative of the virtual control that backstepping must "
        f"evaluate ({t['paper/theta_bar_ddot']:,} for the paper's eq. 8 differentiated twice, which also contains "
        "U2, U3, U4: an algebraic loop)." + cost
    )
    return Verdict("terms", baseline, True, summary)


def _cost(measures: Sequence[Measures], kind: str) -> float:
    m = _m(measures, kind, NOMINAL)
    return m.step_median_us if m is not None else math.nan


def verdict_uncertainty(measures: Sequence[Measures], sweeps: Sequence[SweepOutcome], baseline: str) -> Verdict:
    crit: list[Criterion] = []
    for scenario in UNCERTAIN:
        d, o = _m(measures, DSC, scenario), _m(measures, baseline, scenario)
        crit.append(
            Criterion(
                f"max |e_XY| on {scenario}",
                d.max_xy_m * 1e3 if d else math.nan,
                o.max_xy_m * 1e3 if o else math.nan,
                "mm",
            )
        )
    crit.append(
        Criterion(
            "heaviest plant of the mass margin (compare-mass)",
            _margin_hi(sweeps, DSC, "compare-mass"),
            _margin_hi(sweeps, baseline, "compare-mass"),
            "x nominal",
            ".4g",
            higher_better=True,
        )
    )
    crit.append(
        Criterion(
            "lightest plant of the mass margin (compare-mass)",
            _margin_lo(sweeps, DSC, "compare-mass"),
            _margin_lo(sweeps, baseline, "compare-mass"),
            "x nominal",
            ".4g",
        )
    )
    return _judge("uncertainty", baseline, crit)


def verdict_noise(measures: Sequence[Measures], sweeps: Sequence[SweepOutcome], baseline: str) -> Verdict:
    d, o = _m(measures, DSC, NOISE), _m(measures, baseline, NOISE)

    def v(m: Measures | None, attr: str, scale: float = 1.0) -> float:
        return float(getattr(m, attr)) * scale if m is not None else math.nan

    crit = [
        Criterion(f"max |e_XY| on {NOISE}", v(d, "max_xy_m", 1e3), v(o, "max_xy_m", 1e3), "mm"),
        Criterion("RMS step change of the attitude setpoint before any filter (theta_bar, phi_bar)",
                  v(d, "d_att_raw_rms_deg"), v(o, "d_att_raw_rms_deg"), "deg/step"),
        Criterion("RMS step change of the motor commands", v(d, "d_motor_rms_rad_s"), v(o, "d_motor_rms_rad_s"),
                  "rad/s/step"),
        Criterion("steps with a clipped motor speed", v(d, "clipped_fraction", 100), v(o, "clipped_fraction", 100),
                  "%"),
        Criterion(
            "noisiest passing noise of the noise margin (compare-noise)",
            _margin_hi(sweeps, DSC, "compare-noise"),
            _margin_hi(sweeps, baseline, "compare-noise"),
            "x the SDs",
            ".4g",
            higher_better=True,
        ),
    ]  # fmt: skip
    return _judge("noise", baseline, crit)


def all_verdicts(
    measures: Sequence[Measures], sweeps: Sequence[SweepOutcome], controllers: Sequence[str]
) -> list[Verdict]:
    """Claim 1 (against each compared terms baseline: backstepping), then claims 2 and 3 against every
    controller but DSC."""
    if DSC not in controllers:
        return []
    out = [verdict_terms(measures, b) for b in controllers if b in TERMS_BASELINES]
    for b in controllers:
        if b != DSC:
            out.append(verdict_uncertainty(measures, sweeps, b))
    for b in controllers:
        if b != DSC:
            out.append(verdict_noise(measures, sweeps, b))
    return out

"""The paper's quantitative claims of Section V, each measured on a replay's completed runs.

The tolerances for the paper's loose words ("about", "almost perfect",
"smooth") are the constants below; the report prints them next to each claim.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from autopilot.control.dsc import AxisGains, smoothed_signum
from missions.judge import Bounds, Criterion, Verdict, bounds_for, judge_run
from missions.metrics import SETTLE_BAND_M, WINDOW_START_S, settle_time, wrap_angle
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
from missions.scenario import Scenario

# --- tolerances for the paper's loose words ------------------------------------------------------------
#: "about 10^k m" holds when the measurement is within half a decade of it: [v / sqrt(10), v * sqrt(10)].
ABOUT_FACTOR = math.sqrt(10.0)
#: "almost perfect tracking": the largest error over the metrics window is at most this fraction of the
#: reference's peak-to-peak range on that axis (1 % is below what the paper's full-scale plots show).
NEAR_PERFECT_FRACTION = 0.01
#: "small lags" of the DSC filters: the best-aligning delay of theta_d behind theta_bar is at most this many tau.
SMALL_LAG_TAUS = 2.0
#: theta, phi "driven to" theta_d, phi_d: RMS(theta - theta_d) at most this fraction of RMS(theta_d).
ATTITUDE_FOLLOW_FRACTION = 0.05
#: "smoothing effect of the DSC filters" (Fig. 5): dsc_smoothing_ratio (std of the step-to-step change of
#: theta_d over that of theta_bar, from missions.metrics) at most this.
SMOOTHING_RATIO_MAX = 0.1
#: X, Y "still smooth under noise": RMS of the second difference of the true X (Y) under noise at most this
#: many times the noise-free run's.
ROUGHNESS_RATIO_MAX = 1.5
#: The paper's "within 3 s" (Fig. 3b); settling uses missions.metrics.SETTLE_BAND_M.
CONVERGE_WITHIN_S = 3.0


@dataclass
class Claim:
    key: str
    where: str
    paper: str
    measure: str
    tolerance: str
    measured: str = ""
    holds: bool | None = None
    note: str = ""

    @property
    def verdict(self) -> str:
        return {True: "yes", False: "no", None: "not measured"}[self.holds]


def _window(r: ScenarioRun) -> np.ndarray:
    return r.col("t") >= WINDOW_START_S - 1e-9


def _about(measured: float, paper: float) -> bool:
    return paper / ABOUT_FACTOR <= measured <= paper * ABOUT_FACTOR


def _about_text(paper: float) -> str:
    return f"within half a decade of {paper:g} m: [{paper / ABOUT_FACTOR:.2g}, {paper * ABOUT_FACTOR:.2g}] m"


def _lag_s(r: ScenarioRun, bar: str, filt: str, max_s: float = 1.0) -> float:
    """The delay k dt that best aligns filt(t) with bar(t - k dt), over the metrics window."""
    t = r.col("t")
    w = _window(r)
    x, y = r.col(bar)[w], r.col(filt)[w]
    dt = float(np.median(np.diff(t)))
    kmax = min(int(max_s / dt), x.size // 2)
    rms = [np.sqrt(np.mean((y[k:] - x[: x.size - k]) ** 2)) for k in range(kmax + 1)]
    return int(np.argmin(rms)) * dt


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def _steady_altitude_offset(sc: Scenario) -> float:
    """Eq. 5 + 13 at rest: the Z error at which the robustness term makes up the plant's extra weight."""
    need = sc.nominal.g_m_s2 * (sc.plant.mass_kg / sc.nominal.mass_kg - 1.0)
    gz: AxisGains = sc.gains.z
    lo, hi = (0.0, 1.0) if need >= 0 else (-1.0, 0.0)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if smoothed_signum(mid, gz) < need:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi) / gz.lam


def _claims_dsc(runs: dict[str, ScenarioRun]) -> list[Claim]:
    c1 = Claim(
        "dsc-lag",
        "V-A, Fig. 3a",
        r"the DSC filters make $\theta_d$, $\phi_d$ track $\bar\theta$, $\bar\phi$ closely with only small lags",
        r"delay that best aligns $\theta_d$ with $\bar\theta$ ($\phi_d$ with $\bar\phi$), "
        rf"$t \ge {WINDOW_START_S:g}$ s, {NOMINAL}",
        rf"delay $\le {SMALL_LAG_TAUS:g} \tau$ ($\tau$ from the scenario's gains)",
    )
    c2 = Claim(
        "attitude-follows",
        "V-A, Fig. 3a",
        r"the sliding mode controllers (12) drive $\theta$ and $\phi$ to $\theta_d$ and $\phi_d$",
        rf"RMS($\theta - \theta_d$) / RMS($\theta_d$), same for $\phi$, $t \ge {WINDOW_START_S:g}$ s, {NOMINAL}",
        rf"$\le$ {ATTITUDE_FOLLOW_FRACTION:g}",
    )
    try:
        (r,) = need(runs, NOMINAL)
    except MissingRun as exc:
        c1.measured = c2.measured = f"not measured: {exc}"
        return [c1, c2]
    assert r.scenario is not None
    g = r.scenario.gains
    lag_th, lag_ph = _lag_s(r, "theta_bar", "theta_d"), _lag_s(r, "phi_bar", "phi_d")
    tau = max(g.tau_theta_s, g.tau_phi_s)
    c1.measured = rf"$\theta$ {lag_th:.3f} s, $\phi$ {lag_ph:.3f} s ($\tau$ = {tau:g} s)"
    c1.holds = max(lag_th, lag_ph) <= SMALL_LAG_TAUS * tau + 1e-12
    w = _window(r)
    f_th = _rms((r.col("theta") - r.col("theta_d"))[w]) / _rms(r.col("theta_d")[w])
    f_ph = _rms((r.col("phi") - r.col("phi_d"))[w]) / _rms(r.col("phi_d")[w])
    c2.measured = rf"$\theta$ {f_th:.3f}, $\phi$ {f_ph:.3f}"
    c2.holds = max(f_th, f_ph) <= ATTITUDE_FOLLOW_FRACTION
    return [c1, c2]


def _claims_tracking(runs: dict[str, ScenarioRun]) -> list[Claim]:
    c1 = Claim(
        "zero-ic-tracking",
        "V-A, Fig. 3b",
        "with zero IC we have almost perfect tracking for all references",
        rf"max $|e|$ of $X$, $Y$, $Z$, $\psi$ over $t \ge {WINDOW_START_S:g}$ s as a fraction of the reference's "
        "peak-to-peak, "
        f"{NOMINAL}",
        rf"$\le$ {NEAR_PERFECT_FRACTION:.0%} on every axis",
    )
    c2 = Claim(
        "nonzero-ic-converge",
        "V-A, Fig. 3b",
        "with nonzero horizontal IC the convergence in $X$ and $Y$ is fast, both within 3 s",
        f"settle time: after it $|e_X|$ and $|e_Y|$ stay below {SETTLE_BAND_M:g} m, {OFFSET}",
        rf"$\le$ {CONVERGE_WITHIN_S:g} s",
    )
    try:
        (r,) = need(runs, NOMINAL)
        w = _window(r)
        parts, fracs = [], []
        for ax, ref, unit, scale in (
            ("x", "x_d", "m", 1.0),
            ("y", "y_d", "m", 1.0),
            ("z", "z_d", "m", 1.0),
            ("psi", "psi_d", "deg", 180.0 / math.pi),
        ):
            err = r.col(ax) - r.col(ref)
            if ax == "psi":
                err = wrap_angle(err)
            e = float(np.max(np.abs(err[w]))) * scale
            span = float(np.ptp(r.col(ref))) * scale
            frac = e / span if span > 0 else (0.0 if e == 0 else math.inf)
            fracs.append(frac)
            label = "$\\psi$" if ax == "psi" else f"${ax.upper()}$"
            parts.append(f"{label} {e:.2g} {unit} ({100 * frac:.2g} %)")
        c1.measured = ", ".join(parts)
        c1.holds = max(fracs) <= NEAR_PERFECT_FRACTION
    except MissingRun as exc:
        c1.measured = f"not measured: {exc}"
    try:
        (r,) = need(runs, OFFSET)
        assert r.scenario is not None
        ts = settle_time(r.col("t"), r.col("x") - r.col("x_d"), r.col("y") - r.col("y_d"))
        ic = r.scenario.initial
        c2.note = f"IC $X(0)$ = {ic.north_m:g} m, $Y(0)$ = {ic.east_m:g} m (the paper does not print its IC)"
        if ts is None:
            c2.measured, c2.holds = "never settles", False
        else:
            c2.measured, c2.holds = f"{ts:.2f} s", ts <= CONVERGE_WITHIN_S
    except MissingRun as exc:
        c2.measured = f"not measured: {exc}"
    return [c1, c2]


def _claims_wind(runs: dict[str, ScenarioRun]) -> list[Claim]:
    c1 = Claim(
        "wind-horizontal",
        "V-B1, Fig. 4a",
        "the horizontal tracking is affected by about 1e-3 m (wind [10 10 10] m/s after t = 5 s)",
        f"max $|X|$, $|Y|$ from the wind's onset on, zero references, {WIND}",
        _about_text(1e-3),
    )
    c2 = Claim(
        "wind-vertical",
        "V-B1, Fig. 4a",
        "the vertical tracking is affected by about 1e-4 m",
        f"max $|Z|$ from the wind's onset on, zero references, {WIND}",
        _about_text(1e-4),
    )
    try:
        (r,) = need(runs, WIND)
    except MissingRun as exc:
        c1.measured = c2.measured = f"not measured: {exc}"
        return [c1, c2]
    assert r.scenario is not None
    wp = r.scenario.wind
    onset = 0.0 if wp.kind == "constant" else wp.onset_s
    m = r.col("t") >= onset - 1e-9
    ex = float(np.max(np.abs((r.col("x") - r.col("x_d"))[m])))
    ey = float(np.max(np.abs((r.col("y") - r.col("y_d"))[m])))
    ez = float(np.max(np.abs((r.col("z") - r.col("z_d"))[m])))
    note = f"wind {wp.kind} [{wp.north_m_s:g} {wp.east_m_s:g} {wp.down_m_s:g}] m/s from t = {onset:g} s"
    c1.measured, c1.holds, c1.note = f"$X$ {ex:.2e} m, $Y$ {ey:.2e} m", all(_about(v, 1e-3) for v in (ex, ey)), note
    c2.measured, c2.holds, c2.note = f"$Z$ {ez:.2e} m", _about(ez, 1e-4), note
    return [c1, c2]


def _claims_uncertainty(runs: dict[str, ScenarioRun]) -> list[Claim]:
    out = []
    for key in UNCERTAIN:
        ca = Claim(
            f"altitude-{key}",
            "V-B2, Fig. 4b",
            "the altitude tracking is affected by 0.005 m to 0.010 m due to mass uncertainty",
            rf"max $|Z - Z_{{nominal}}|$ over $t \ge {WINDOW_START_S:g}$ s, {key} against {NOMINAL}",
            "inside [0.005, 0.010] m (a stated range: no widening)",
        )
        ch = Claim(
            f"horizontal-{key}",
            "V-B2, Fig. 4b",
            "the horizontal tracking is affected by about 0.01 m due to both mass and RI uncertainty",
            r"max $|X - X_{nominal}|$, $|Y - Y_{nominal}|$ over "
            rf"$t \ge {WINDOW_START_S:g}$ s, {key} against {NOMINAL}",
            _about_text(0.01),
        )
        out += [ca, ch]
        try:
            nom, r = need(runs, NOMINAL, key)
        except MissingRun as exc:
            ca.measured = ch.measured = f"not measured: {exc}"
            continue
        assert r.scenario is not None
        n = min(nom.col("t").size, r.col("t").size)
        w = _window(r)[:n]
        d = {ax: float(np.max(np.abs(r.col(ax)[:n] - nom.col(ax)[:n])[w])) for ax in "xyz"}
        label = uncertainty_label(r.scenario)
        pred = _steady_altitude_offset(r.scenario)
        ca.measured, ca.holds = f"{d['z']:.4f} m ({label})", 0.005 <= d["z"] <= 0.010
        ca.note = f"eq. 5 + 13 at rest predict {abs(pred):.4f} m for these gains (robustness term = g (m/m_nom - 1))"
        ch.measured = f"$X$ {d['x']:.4f} m, $Y$ {d['y']:.4f} m ({label})"
        ch.holds = all(_about(d[ax], 0.01) for ax in "xy")
    return out


def _claims_noise(runs: dict[str, ScenarioRun]) -> list[Claim]:
    c1 = Claim(
        "noise-z",
        "V-B3, Fig. 4c",
        "the zoomed in view in $Z$ shows the noisy trajectory with an average error of about 0.001 m",
        rf"mean $|Z - Z_d|$ over $t \ge {WINDOW_START_S:g}$ s, {NOISE}",
        _about_text(1e-3),
    )
    c2 = Claim(
        "noise-yaw",
        "V-B3, Fig. 4c",
        "yaw tracking becomes a little noisy but is essentially unchanged",
        rf"max $|\psi - \psi_d|$ over $t \ge {WINDOW_START_S:g}$ s as a fraction of $\psi_d$'s peak-to-peak, {NOISE}",
        rf"$\le$ {NEAR_PERFECT_FRACTION:.0%} (as 'almost perfect')",
    )
    c3 = Claim(
        "noise-dsc-smoothing",
        "V-B3, Fig. 5",
        "$X$ and $Y$ stay smooth under noisy measurements due to the smoothing effect of the DSC filters",
        rf"dsc_smoothing_ratio (metrics.json): std of the step change of $\theta_d$ over that of $\bar\theta$, {NOISE}",
        rf"$\le$ {SMOOTHING_RATIO_MAX:g} on $\theta$ and $\phi$",
    )
    c4 = Claim(
        "noise-xy-smooth",
        "V-B3, Fig. 4c",
        "the $X$ and $Y$ tracking trajectories are still smooth under noisy measurements",
        rf"RMS second difference of true $X$ ($Y$) over $t \ge {WINDOW_START_S:g}$ s, {NOISE} over {NOMINAL}",
        rf"$\le$ {ROUGHNESS_RATIO_MAX:g}",
    )
    try:
        (r,) = need(runs, NOISE)
    except MissingRun as exc:
        for c in (c1, c2, c3, c4):
            c.measured = f"not measured: {exc}"
        return [c1, c2, c3, c4]
    w = _window(r)
    ez = float(np.mean(np.abs((r.col("z") - r.col("z_d"))[w])))
    c1.measured, c1.holds = f"{ez:.2e} m", _about(ez, 1e-3)
    assert r.scenario is not None
    c1.note = c3.note = "noise SDs are chosen (the paper's eq. 18 is missing): see Settings"
    epsi = math.degrees(float(np.max(np.abs(wrap_angle(r.col("psi") - r.col("psi_d"))[w]))))
    span = math.degrees(float(np.ptp(r.col("psi_d"))))
    frac = epsi / span if span > 0 else math.inf
    c2.measured, c2.holds = f"{epsi:.3f} deg ({100 * frac:.2g} %)", frac <= NEAR_PERFECT_FRACTION
    ratio = (r.metrics or {}).get("dsc_smoothing_ratio") or {}
    th, ph = ratio.get("theta"), ratio.get("phi")
    if th is None or ph is None:
        c3.measured = "not measured: dsc_smoothing_ratio missing from metrics.json"
    else:
        c3.measured, c3.holds = rf"$\theta$ {th:.3f}, $\phi$ {ph:.3f}", max(th, ph) <= SMOOTHING_RATIO_MAX
    try:
        (nom,) = need(runs, NOMINAL)
        wn = _window(nom)
        rx = _rms(np.diff(r.col("x")[w], 2)) / _rms(np.diff(nom.col("x")[wn], 2))
        ry = _rms(np.diff(r.col("y")[w], 2)) / _rms(np.diff(nom.col("y")[wn], 2))
        jx = _rms(np.diff(r.col("x")[w], 3)) / _rms(np.diff(nom.col("x")[wn], 3))
        c4.measured, c4.holds = f"X {rx:.3f}, Y {ry:.3f}", max(rx, ry) <= ROUGHNESS_RATIO_MAX
        c4.note = f"smooth to the acceleration level; the third difference (jerk) of X is {jx:.0f}x the noise-free one"
    except MissingRun as exc:
        c4.measured = f"not measured: {exc}"
    return [c1, c2, c3, c4]


CLAIM_GROUPS: tuple[Callable[[dict[str, ScenarioRun]], list[Claim]], ...] = (
    _claims_dsc,
    _claims_tracking,
    _claims_wind,
    _claims_uncertainty,
    _claims_noise,
)


def evaluate_claims(runs: Sequence[ScenarioRun]) -> list[Claim]:
    """Every quantitative claim of Section V, measured on the completed runs."""
    by_key = {r.key: r for r in runs}
    out: list[Claim] = []
    for group in CLAIM_GROUPS:
        try:
            out += group(by_key)
        except Exception as exc:  # noqa: BLE001 - one broken measurement must not hide the others
            out.append(
                Claim(
                    group.__name__.removeprefix("_claims_"), "?", "?", "?", "?", f"error: {type(exc).__name__}: {exc}"
                )
            )
    return out


# --- what else a flight test would check (missions.judge, docs/judging.md) -------------------------------------
@dataclass(frozen=True)
class FlightCheck:
    """The judge's verdict on one of the replay's runs, beside the paper's claims (which it does not change)."""

    scenario: str
    verdict: Verdict | None
    """None: the run did not complete (``why``)."""
    why: str = ""

    def row(self) -> list[str]:
        v = self.verdict
        if v is None:
            return [self.scenario, "not judged", self.why] + ["-"] * 6

        def m(c: Criterion, scale: float = 1.0, fmt: str = ".3g") -> str:
            chk = v.check(c)
            return "-" if chk is None or not math.isfinite(chk.measured) else format(chk.measured * scale, fmt)

        osc = v.oscillation
        return [
            self.scenario,
            v.word,
            v.why() or "-",
            " / ".join(m(c, 1e3) for c in (Criterion.TRACKING_X, Criterion.TRACKING_Y, Criterion.TRACKING_Z)),
            m(Criterion.TRACKING_YAW),
            m(Criterion.SATURATION, 100.0, ".2g"),
            m(Criterion.EFFORT, 100.0, ".2g"),
            f"{osc.frequency_hz:.3g} Hz" if osc.detected else "none",
            v.bounds.basis,
        ]


FLIGHT_CHECK_HEADERS = [
    "scenario",
    "verdict",
    "failed (measured > bound)",
    "max |e| x / y / z (mm)",
    "max |e_psi| (deg)",
    "clipped steps (%)",
    "effort (% of mean motor speed)",
    "limit cycle",
    "bounds",
]


def flight_test_checks(runs: Sequence[ScenarioRun], bounds: Bounds | None = None) -> list[FlightCheck]:
    """Every run judged on every criterion of the judge (default :class:`missions.judge.Bounds`)."""
    out = []
    for r in runs:
        if not r.ok or r.scenario is None:
            out.append(FlightCheck(r.key, None, r.why() or r.outcome.value))
            continue
        out.append(FlightCheck(r.key, judge_run(r, bounds_for(r.scenario, bounds))))
    return out

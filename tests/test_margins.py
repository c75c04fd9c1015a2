"""dscquad margins: the loops linearized from the code against analytic loops, and their predictions against flights."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import warnings
from pathlib import Path
from typing import ClassVar

import control
import numpy as np
import pytest

from autopilot.control.base import ControlOutput, allocate
from dscquad.parameters import check, param
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState
from missions.margins import compute_margins, margins_blocks, summary_blocks
from missions.margins.analysis import linearized_time_constant
from missions.margins.crosscheck import CASES, crosscheck, dominant_cycle, simulate_cycle
from missions.margins.loops import ATTITUDE_AND_ALTITUDE, Actuation, linearize
from missions.margins.operating_point import hover
from missions.report import render_markdown
from missions.scenario import load_scenario, with_controller
from sitl.actuators import MotorLag, MotorLagParams
from sitl.esc import ActuatorParams

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002
ROLL = ATTITUDE_AND_ALTITUDE[0]


@pytest.fixture(autouse=True)
def _quiet() -> None:
    warnings.simplefilter("ignore")  # python-control's notes on its own interpolation


def _double_integrator_zoh(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """phi'' = u held over dt (exact ZOH of 1/s^2): the analytic plant of one attitude axis."""
    plant = control.c2d(control.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), np.zeros((2, 1))), dt, "zoh")
    return np.asarray(plant.A), np.asarray(plant.B)


def _loop_at(sys: control.StateSpace, hz: np.ndarray) -> np.ndarray:
    return np.array([complex(sys(np.exp(2j * math.pi * f * DT))) for f in hz])


def test_dsc_roll_loop_is_eq12_and_eq13_on_a_zoh_double_integrator() -> None:
    """Eq. 12 at hover: l U2 / I_x = -(lam + k) p - k lam phi, k = eta_2 + eta_1 c / 2 (eq. 13's slope at 0).

    With lam = 50, eta_1 = 20, c = 80, eta_2 = 50: L(s) = (900 s + 42500) / s^2 in continuous time (143.4 Hz,
    87 deg); at 500 Hz with the command held, L(z) = K (zI - A_d)^-1 B_d.  The loop linearized from the code is
    that, above the horizontal loop (which closes through it near 1 Hz).
    """
    g = load_scenario("nominal").gains.roll
    k = g.eta2 + g.eta1 * g.c / 2.0
    assert (g.lam, k) == (50.0, 850.0)
    a_d, b_d = _double_integrator_zoh(DT)
    gain = np.array([[k * g.lam, g.lam + k]])
    analytic = control.ss(a_d, b_d, gain, np.zeros((1, 1)), DT)
    numeric = linearize(hover(load_scenario("nominal")), Actuation(0.0, 0)).loop(ROLL)
    hz = np.array([20.0, 50.0, 100.0, 178.0, 240.0])
    np.testing.assert_allclose(_loop_at(numeric, hz), _loop_at(analytic, hz), rtol=0.02)
    gm, pm, _, _, wgc, _ = control.stability_margins(analytic)
    row = compute_margins(load_scenario("nominal"), reference_times_s=()).loop("attitude", "roll")
    assert row.crossover_hz == pytest.approx(wgc / (2 * math.pi), rel=0.005)
    assert row.phase_margin_deg == pytest.approx(pm, abs=0.5)
    # The continuous-time loop crosses over at 143.4 Hz with 87.0 deg: the hold and the sampling take 62 deg of it.
    cont = control.tf([900.0, 42500.0], [1.0, 0.0, 0.0])
    _, pm_c, _, _, wgc_c, _ = control.stability_margins(cont)
    assert (wgc_c / (2 * math.pi), pm_c) == (pytest.approx(143.4, abs=0.1), pytest.approx(87.0, abs=0.1))


def test_nominal_roll_loop_has_the_issues_margins_and_the_delay_eats_them() -> None:
    """Ideal motors: 178 Hz crossover, ~24 deg, ~0.4 ms; each step of link delay takes dt off the delay margin."""
    sc = load_scenario("nominal")
    rows = {
        d: compute_margins(dataclasses.replace(sc, actuators=ActuatorParams(link_delay_steps=d)), reference_times_s=())
        for d in (0, 1, 2)
    }
    roll = {d: r.loop("attitude", "roll") for d, r in rows.items()}
    assert roll[0].crossover_hz == pytest.approx(178.0, abs=2.0)
    assert roll[0].phase_margin_deg == pytest.approx(24.5, abs=1.0)
    assert roll[0].delay_margin_s == pytest.approx(0.38e-3, abs=0.03e-3)
    assert rows[0].stable and roll[0].limit_cycle_hz is None
    dm0 = roll[0].delay_margin_s
    assert dm0 is not None
    for d in (1, 2):
        assert roll[d].delay_margin_s == pytest.approx(dm0 - d * DT, abs=1e-9)
        assert not rows[d].stable and roll[d].limit_cycle_hz is not None
    assert roll[1].limit_cycle_hz == pytest.approx(79.0, abs=1.0)
    assert roll[2].limit_cycle_hz == pytest.approx(45.0, abs=1.0)
    # The other loops keep positive margins with the delay: the cycle is the attitude loops'.
    for m in rows[1].loops:
        if m.loop != "attitude" or m.axis == "yaw":
            assert m.delay_margin_s is not None and m.delay_margin_s > 0.0 and m.limit_cycle_hz is None


def test_motor_lag_alone_leaves_the_roll_loop_a_negative_phase_margin() -> None:
    sc = dataclasses.replace(load_scenario("nominal"), actuators=CASES[2][1])
    report = compute_margins(sc, reference_times_s=())
    roll = report.loop("attitude", "roll")
    assert report.motor_time_constant_linearized_s == pytest.approx(0.01875)
    assert roll.phase_margin_deg is not None and roll.phase_margin_deg < 0.0
    assert not report.stable


@pytest.mark.parametrize("f_hz", [10.0, 19.0, 25.0])
def test_the_up_down_motor_lags_describing_function_is_the_mean_time_constants(f_hz: float) -> None:
    """Why the lag is linearized with the mean of up and down: its first harmonic is that lag's (any amplitude)."""

    def first_harmonic(params: MotorLagParams, amplitude: float) -> complex:
        lag = MotorLag(params, DT, (700.0,) * 4)
        t = np.arange(round(20.0 / DT)) * DT
        cmd = 700.0 + amplitude * np.sin(2 * math.pi * f_hz * t)
        out = np.array([lag.apply(MotorCommand(0, c, c, c, c)).omega_1_rad_s for c in cmd])
        keep = t >= 5.0
        e = np.exp(-2j * math.pi * f_hz * t[keep])
        return complex(np.sum((out[keep] - out[keep].mean()) * e) / np.sum((cmd[keep] - 700.0) * e))

    x500 = MotorLagParams()
    tau = linearized_time_constant(x500.time_constant_up_s, x500.time_constant_down_s)
    sym = first_harmonic(MotorLagParams(tau, tau), 50.0)
    for amplitude in (5.0, 50.0):
        asym = first_harmonic(x500, amplitude)
        assert abs(asym) == pytest.approx(abs(sym), rel=0.03)
        assert math.degrees(np.angle(asym)) == pytest.approx(math.degrees(np.angle(sym)), abs=1.5)


@pytest.mark.parametrize("controller", ["dsc", pytest.param("backstepping", marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_the_predicted_limit_cycle_is_the_simulated_one_within_15_percent(
    controller: str, case: tuple[str, ActuatorParams]
) -> None:
    """Where the loop's delay margin is below the modelled delay (or negative), the flown U2 cycles where predicted."""
    (check_,) = crosscheck(load_scenario("nominal"), controller, cases=(case,))
    assert check_.delay_margin_s is not None and check_.delay_margin_s < 0.0
    assert check_.simulated is not None and check_.simulated.amplitude > 0.5  # a cycle of newtons, not a ripple
    assert check_.error is not None and check_.error < 0.15, check_


def test_a_loop_with_margin_predicts_no_cycle_and_flies_none() -> None:
    """The PID keeps its margins with one step of delay: no cycle predicted, and U2 stays quiet."""
    sc = dataclasses.replace(
        with_controller(load_scenario("nominal"), "pid"), actuators=ActuatorParams(link_delay_steps=1)
    )
    report = compute_margins(sc, reference_times_s=())
    assert report.stable
    assert all(m.limit_cycle_hz is None for m in report.loops)
    roll = report.loop("attitude", "roll")
    assert roll.delay_margin_s is not None and roll.delay_margin_s > 5e-3
    cycle = simulate_cycle(sc, sc.actuators)
    assert cycle is not None and cycle.amplitude < 0.1


def test_dominant_cycle_finds_a_tone_under_a_ramp_and_noise() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(2000) * DT
    x = 0.3 * t + 2.0 * np.sin(2 * math.pi * 45.4 * t) + 0.1 * rng.standard_normal(t.size)
    assert dominant_cycle(x, DT).frequency_hz == pytest.approx(45.4, abs=0.3)


# -- a user's controller, linearized numerically like the built-ins ------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PdGains:
    kp: float = param("1/s^2", 0.0, 1e6, "attitude stiffness", 400.0)
    kd: float = param("1/s", 0.0, 1e4, "attitude damping", 40.0)
    rate_filter: float = param("-", 0.0, 1.0, "first-order rate filter coefficient per step", 0.5, lo_open=True)

    def __post_init__(self) -> None:
        check(self)


class PdHover:
    """A user's cascade: PD position -> attitude setpoint -> PD attitude on a filtered rate (its float state)."""

    kind: ClassVar[str] = "pd-hover"
    Gains: ClassVar[type] = PdGains
    signal_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, model: QuadrotorParams, gains: PdGains) -> None:
        self.model, self.gains = model, gains
        self.reset()

    def reset(self) -> None:
        self.rates_filtered = [0.0, 0.0, 0.0]

    def set_gains(self, gains: PdGains) -> None:
        self.gains = gains

    def set_model(self, model: QuadrotorParams) -> None:
        self.model = model

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        m, g = self.model, self.gains
        f = self.rates_filtered
        for i, w in enumerate((state.omega_x_rad_s, state.omega_y_rad_s, state.omega_z_rad_s)):
            f[i] += g.rate_filter * (w - f[i])
        theta_d = (2.0 * (state.north_m - ref.north_m) + 2.0 * state.v_north_m_s) / m.g_m_s2
        phi_d = -(2.0 * (state.east_m - ref.east_m) + 2.0 * state.v_east_m_s) / m.g_m_s2
        u1 = m.mass_kg * (m.g_m_s2 + 4.0 * (state.down_m - ref.down_m) + 4.0 * state.v_down_m_s)
        u2 = m.ixx_kg_m2 / m.arm_m * (-g.kp * (state.roll_rad - phi_d) - g.kd * f[0])
        u3 = m.iyy_kg_m2 / m.arm_m * (-g.kp * (state.pitch_rad - theta_d) - g.kd * f[1])
        u4 = m.izz_kg_m2 * (-25.0 * (state.yaw_rad - ref.yaw_rad) - 10.0 * f[2])
        speeds, clipped = allocate(m, u1, u2, u3, u4)
        return ControlOutput(
            MotorCommand(state.time_us, *speeds), u1, u2, u3, u4, theta_d, phi_d, theta_d, phi_d, clipped
        )


def test_a_users_controller_is_linearized_through_its_own_state() -> None:
    """Its filtered rates are found as its state; its roll loop is kp + kd F(z) on the ZOH double integrator."""
    sc = with_controller(load_scenario("nominal"), "python:test_margins:PdHover")
    g = PdGains()
    a_d, b_d = _double_integrator_zoh(DT)
    # rate filter F(z) = a z / (z - (1 - a)); states (phi, p, p_f): p_f' = (1 - a) p_f + a p', with p' = row 2.
    a = g.rate_filter
    big_a = np.zeros((3, 3))
    big_a[:2, :2] = a_d
    big_a[2, :2] = a * a_d[1]
    big_a[2, 2] = 1.0 - a
    big_b = np.vstack([b_d, a * b_d[1:2]])
    # U at step k uses p_f updated with p_k: u = -(kp phi_k + kd ((1 - a) p_f,k-1 + a p_k)) = -(kp phi + kd p_f,k).
    analytic = control.ss(big_a, big_b, np.array([[g.kp, 0.0, g.kd]]), np.zeros((1, 1)), DT)
    numeric = linearize(hover(sc), Actuation(0.0, 0)).loop(ROLL)
    hz = np.array([10.0, 30.0, 60.0, 120.0])
    np.testing.assert_allclose(_loop_at(numeric, hz), _loop_at(analytic, hz), rtol=0.03)
    report = compute_margins(sc, reference_times_s=())
    assert report.stable
    assert {(m.loop, m.axis) for m in report.loops} >= {("attitude", "roll"), ("horizontal", "east")}


# -- the command and the blocks -----------------------------------------------------------------------------------


def test_dscquad_margins_nominal_writes_the_roll_delay_margin_figures_and_report(tmp_path: Path) -> None:
    out = tmp_path / "m"
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", "margins", "nominal", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    assert "delay margin 0.38" in proc.stdout
    doc = json.loads((out / "margins.json").read_text())
    roll = next(m for m in doc["loops"] if (m["loop"], m["axis"], m["about"]) == ("attitude", "roll", "hover"))
    assert roll["delay_margin_s"] == pytest.approx(0.38e-3, abs=0.03e-3)
    assert set(roll) >= {"gain_margin_db", "phase_margin_deg", "delay_margin_s", "crossover_hz", "limit_cycle_hz"}
    kinds = {(m["loop"], m["axis"]) for m in doc["loops"]}
    assert kinds == {("attitude", a) for a in ("roll", "pitch", "yaw")} | {("altitude", "z")} | {
        ("horizontal", "north"),
        ("horizontal", "east"),
    }
    assert any(m["about"] == "the reference at t = 10 s" for m in doc["loops"])
    for fig in ("bode", "nyquist"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
    assert "| attitude | roll | hover | U2 |" in (out / "margins.md").read_text()


@pytest.mark.slow
def test_dscquad_margins_crosscheck_writes_the_predicted_and_flown_cycles(tmp_path: Path) -> None:
    out = tmp_path / "m"
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", "margins", "nominal", "--out", str(out), "--crosscheck"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    cases = json.loads((out / "crosscheck.json").read_text())["cases"]
    assert [c["case"] for c in cases] == [name for name, _ in CASES]
    assert all(c["error"] < 0.15 for c in cases)
    assert (out / "figures" / "crosscheck.png").stat().st_size > 10_000
    assert "Cross-check against the simulator" in (out / "margins.md").read_text()


def test_an_unknown_scenario_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "m"
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", "margins", "no-such-scenario", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "no-such-scenario" in proc.stderr
    assert not out.exists()


def test_an_output_folder_that_is_a_file_is_refused_before_any_work(tmp_path: Path) -> None:
    taken = tmp_path / "results"
    taken.write_text("not a folder")
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", "margins", "nominal", "--out", str(taken)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and str(taken) in proc.stderr
    assert taken.read_text() == "not a folder"


def test_margins_blocks_are_a_section_another_report_can_render() -> None:
    report = compute_margins(load_scenario("nominal"), "pid", reference_times_s=())
    text = render_markdown(margins_blocks(report, ["figures/margins_bode.png"], level=3))
    assert text.startswith("### Stability margins (pid)")
    assert "| attitude | roll | hover | U2 |" in text and "![margins_bode.png](figures/margins_bode.png)" in text


def test_summary_blocks_give_one_row_per_case_and_name_the_unstable_ones() -> None:
    sc = load_scenario("nominal")
    cases = [
        ("ideal", compute_margins(sc, reference_times_s=(), loops=("attitude/roll",))),
        (
            "1 step",
            compute_margins(
                dataclasses.replace(sc, actuators=ActuatorParams(link_delay_steps=1)),
                reference_times_s=(),
                loops=("attitude/roll",),
            ),
        ),
    ]
    text = render_markdown(summary_blocks(cases))
    ideal, delayed = (line for line in text.splitlines() if line.startswith(("| ideal", "| 1 step")))
    assert "| stable" in ideal and "0.382 |" in ideal
    assert "**unstable**" in delayed and "-1.62 |" in delayed and "79 |" in delayed

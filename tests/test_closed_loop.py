"""Section V replayed in one process: the six built-in scenarios against the paper's claims.

Each 20 s flight is run once per session (``flight`` in conftest) and shared.
Predictions are computed from the scenario's own gains and parameters, never
hard-coded: the steady-state error of a sliding loop S = e' + lam e with the
smoothed signum of eq. 13 under a constant acceleration disturbance a is the
root of  eta1 tanh(c lam e / 2) + eta2 lam e = a,  linearised  e = a / ((eta1 c/2 + eta2) lam).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import errors, window
from scipy.optimize import brentq

from autopilot.control.dsc import AxisGains
from dscquad.types import RunOutcome
from missions.metrics import compute_metrics
from missions.runner import run_in_process
from missions.scenario import builtin_names, load_scenario

pytestmark = pytest.mark.slow  # full 20 s closed-loop flights (about 0.5 s each)

SCENARIOS = ("nominal", "offset-start", "wind", "mass20-inertia10", "mass35-inertia15", "noise")


def linear_prediction(a: float, g: AxisGains) -> float:
    """Steady error under disturbance a with eq. 13 linearised at S = 0."""
    return a / ((g.eta1 * g.c / 2.0 + g.eta2) * g.lam)


def exact_prediction(a: float, g: AxisGains) -> float:
    """Steady error under disturbance a with eq. 13 in full (S = lam e, e' = 0)."""
    def residual(e: float) -> float:
        return g.eta1 * math.tanh(g.c * g.lam * e / 2.0) + g.eta2 * g.lam * e - a

    return float(brentq(residual, -10.0, 10.0, xtol=1e-15))


def test_the_six_paper_cases_are_built_in():
    assert set(SCENARIOS) <= set(builtin_names())


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_flies_the_full_20_s_with_applied_u_inside_eq1(flight, name):
    rec = flight(name)
    assert rec.outcome is RunOutcome.COMPLETED, rec.detail
    assert rec.table.shape[0] == rec.scenario.steps == 10_000
    np.testing.assert_allclose(rec.column("t"), np.arange(10_000) * 0.002, atol=1e-12)
    assert np.all(np.isfinite(rec.table))
    # The allocation already clips to the (nominal = plant) motor limits, so the motors never have to.
    assert rec.column("clipped").sum() == 0
    p = rec.scenario.plant
    kf, km, wmin, wmax = p.k_f_n_s2, p.k_m_nm_s2, p.omega_min_rad_s, p.omega_max_rad_s
    assert np.all(rec.column("u1_applied") >= 4 * kf * wmin**2 - 1e-9)
    assert np.all(rec.column("u1_applied") <= 4 * kf * wmax**2 + 1e-9)
    for k in ("u2", "u3"):
        assert np.max(np.abs(rec.column(f"{k}_applied"))) <= kf * wmax**2 + 1e-9
    assert np.max(np.abs(rec.column("u4_applied"))) <= 2 * km * wmax**2 + 1e-9
    # Where the demand was feasible the motors delivered it exactly (eq. 1 inverted, then eq. 1).
    ok = rec.column("alloc_clipped") == 0
    for k in ("u1", "u2", "u3", "u4"):
        np.testing.assert_allclose(rec.column(f"{k}_applied")[ok], rec.column(k)[ok], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "name, saturates",
    [("nominal", False), ("wind", False), ("mass20-inertia10", False), ("mass35-inertia15", False),
     ("offset-start", True), ("noise", True)],
)  # fmt: skip
def test_allocation_saturation_is_recorded(flight, name, saturates):
    """The demanded roll/pitch forces exceed eq. 1's +-k_f w_max^2 in the offset start and under noise."""
    rec = flight(name)
    alloc = rec.column("alloc_clipped")
    assert (alloc.sum() > 0) == saturates
    demanded = np.maximum(np.abs(rec.column("u2")), np.abs(rec.column("u3")))
    limit = rec.scenario.plant.k_f_n_s2 * rec.scenario.plant.omega_max_rad_s**2
    if saturates:
        assert demanded.max() > limit  # ...which is why it clipped
    from missions.metrics import compute_metrics

    m = compute_metrics(rec).core
    assert m is not None and m.clipped_fraction == pytest.approx(float(np.mean(alloc > 0.5)))


def test_nominal_tracks_eq15_within_the_paper_figures(flight):
    """Fig. 3b (black): |e_X|, |e_Y| <= 15 mm and |e_Z| <= 1 mm over [3, 20] s; yaw within 0.1 deg."""
    rec = flight("nominal")
    w = window(rec)
    e = errors(rec)
    assert np.max(np.abs(e["x"][w])) <= 0.015
    assert np.max(np.abs(e["y"][w])) <= 0.015
    assert np.max(np.abs(e["z"][w])) <= 1e-3
    yaw_err = np.abs(rec.column("psi") - rec.column("psi_d"))[w]
    assert np.degrees(np.max(yaw_err)) <= 0.1
    # The reference really moves: a 1 m circle, a 1 m climb and +-30 deg of yaw.
    assert np.ptp(rec.column("x_d")[w]) > 1.9 and np.ptp(rec.column("y_d")[w]) > 1.9
    assert rec.column("z_d")[-1] == pytest.approx(-1.0, abs=1e-12)
    assert np.max(np.abs(rec.column("psi_d"))) == pytest.approx(math.radians(30.0), rel=1e-3)


def test_nominal_dsc_filters_lag_their_input_by_about_tau(flight):
    """Fig. 3a: theta_d follows theta_bar with a small lag; theta_d' = (theta_bar - theta_d)/tau is its derivative."""
    rec = flight("nominal")
    tau = rec.scenario.gains.tau_theta_s
    dt = rec.scenario.run.dt_s
    w = window(rec)
    th_bar, th_d = rec.column("theta_bar"), rec.column("theta_d")
    rel_lag = np.sqrt(np.mean((th_d - th_bar)[w] ** 2)) / np.sqrt(np.mean(th_bar[w] ** 2))
    assert rel_lag < 0.2
    # Exact ZOH update: theta_d[k+1] = theta_bar[k] + (theta_d[k] - theta_bar[k]) e^{-dt/tau}.
    pred = th_bar[:-1] + (th_d[:-1] - th_bar[:-1]) * math.exp(-dt / tau)
    np.testing.assert_allclose(th_d[1:], pred, atol=1e-13)
    assert th_d[0] == 0.0 and rec.column("phi_d")[0] == 0.0


def test_offset_start_settles_within_3_s_and_forgets_its_start(flight):
    """Fig. 3b (blue): from 0.5 m N / 0.5 m W of the reference, |e_X|, |e_Y| < 0.05 m within 3 s."""
    rec, nom = flight("offset-start"), flight("nominal")
    assert (rec.column("x")[0], rec.column("y")[0]) == (0.5, -0.5)
    metrics = compute_metrics(rec).core
    assert metrics is not None and metrics.settle_time_xy_s is not None and metrics.settle_time_xy_s <= 3.0
    e = errors(rec)
    after = rec.column("t") >= 3.0
    assert np.max(np.abs(e["x"][after])) < 0.05 and np.max(np.abs(e["y"][after])) < 0.05
    assert np.max(np.abs(e["x"][:10])) > 0.4  # it really started off the reference
    # Exponential stability: the offset run converges onto the zero-start run.
    late = rec.column("t") >= 6.0
    for axis in ("x", "y", "z"):
        assert np.max(np.abs(rec.column(axis) - nom.column(axis))[late]) < 1e-4


def test_wind_causes_the_predicted_steady_offsets(flight):
    """Fig. 4a: V_wind = [10 10 10] m/s from 5 s. Steady e = a_wind / ((eta1 c/2 + eta2) lam), a_wind = c_t 10 / m."""
    rec = flight("wind")
    sc = rec.scenario
    plant = sc.plant
    t = rec.column("t")
    e = errors(rec)
    before, steady = t < sc.wind.onset_s, t >= 15.0
    for axis in ("x", "y", "z"):
        assert np.max(np.abs(e[axis][before])) < 1e-12  # hovering on the hold reference until the gust arrives
    wind = {"x": sc.wind.north_m_s, "y": sc.wind.east_m_s, "z": sc.wind.down_m_s}
    axis_gains = {"x": sc.gains.x, "y": sc.gains.y, "z": sc.gains.z}
    for axis in ("x", "y", "z"):
        a_wind = plant.c_t_n_s_m * wind[axis] / plant.mass_kg
        dev = e[axis][steady]
        assert np.ptp(dev) < 1e-3 * np.mean(dev)  # it is steady
        linear = linear_prediction(a_wind, axis_gains[axis])
        exact = exact_prediction(a_wind, axis_gains[axis])
        print(f"wind e_{axis}: {np.mean(dev):.4e} m, linearised {linear:.4e} m, eq. 13 root {exact:.4e} m")
        assert np.mean(dev) == pytest.approx(linear, rel=0.15)
        assert np.mean(dev) == pytest.approx(exact, rel=1e-2)
    # Horizontal and vertical offsets are of the paper's orders (1e-3 m and 1e-4 m).
    assert 1e-3 < np.mean(e["x"][steady]) < 1e-2 and 1e-4 < np.mean(e["z"][steady]) < 1e-3
    # It leans into the wind: thrust tilted to cancel the drag, tan(theta) = a_x / (g + a_z).
    a = plant.c_t_n_s_m * 10.0 / plant.mass_kg
    lean = math.atan(a / (plant.g_m_s2 + a))
    assert np.mean(rec.column("theta")[steady]) == pytest.approx(lean, rel=1e-2)
    assert np.mean(rec.column("phi")[steady]) == pytest.approx(-lean, rel=1e-2)


@pytest.mark.parametrize("name", ["mass20-inertia10", "mass35-inertia15"])
def test_heavier_plant_stays_stable_and_sags_by_the_predicted_amount(flight, name):
    """Fig. 4b: plant heavier than nominal. Altitude error <= 0.02 m; it sags (e_Z > 0) by the eq. 13 root.

    The controller's thrust is m_nom/m_plant of what is needed, a constant
    disturbance g (m_plant/m_nom - 1) on the Z sliding loop.
    """
    rec = flight(name)
    sc = rec.scenario
    assert sc.plant.mass_kg > sc.nominal.mass_kg and sc.plant.izz_kg_m2 > sc.nominal.izz_kg_m2
    w = window(rec)
    e = errors(rec)
    assert np.max(np.abs(e["z"][w])) <= 0.02
    assert np.max(np.abs(e["x"][w])) <= 0.03 and np.max(np.abs(e["y"][w])) <= 0.03
    a = sc.nominal.g_m_s2 * (sc.plant.mass_kg / sc.nominal.mass_kg - 1.0)
    late = rec.column("t") >= 8.0
    assert np.mean(e["z"][late]) == pytest.approx(exact_prediction(a, sc.gains.z), rel=1e-2)
    assert np.all(e["z"][late] > 0.0)


def test_noise_case_matches_the_paper_and_the_dsc_filters_smooth(flight):
    """Fig. 4c/5: mean |e_Z| about 1 mm, X/Y within 2 cm, and the DSC output is at least 5x smoother."""
    rec, nom = flight("noise"), flight("nominal")
    assert rec.scenario.noise.enabled and all(sd > 0 for sd in rec.scenario.noise.sds())
    w = window(rec)
    e = errors(rec)
    mean_ez = float(np.mean(np.abs(e["z"][w])))
    assert 0.5e-3 <= mean_ez <= 2e-3
    assert np.max(np.abs(e["x"][w])) <= 0.02 and np.max(np.abs(e["y"][w])) <= 0.02
    ratios = {}
    for name in ("theta", "phi"):
        d_bar = np.std(np.diff(rec.column(f"{name}_bar")))
        d_d = np.std(np.diff(rec.column(f"{name}_d")))
        ratios[name] = d_d / d_bar
        assert d_d <= d_bar / 5.0
    stray = {axis: np.abs(rec.column(axis) - nom.column(axis)) for axis in ("x", "y")}
    print(
        f"noise: mean |e_Z| = {mean_ez * 1e3:.3f} mm;"
        f" DSC smoothing theta {ratios['theta']:.4f}, phi {ratios['phi']:.4f};"
        f" max |x - x_nominal| = {stray['x'].max():.4f} m ({stray['x'][w].max():.4f} m over [3, 20] s),"
        f" max |y - y_nominal| = {stray['y'].max():.4f} m ({stray['y'][w].max():.4f} m over [3, 20] s)"
    )
    # Over [3, 20] s the noisy path stays within 2 cm of the noise-free one (about 1 cm here); in the
    # first seconds, while the noisy transient settles, the gap is larger (about 2 cm).
    assert stray["x"][w].max() <= 0.02 and stray["y"][w].max() <= 0.02
    assert stray["x"].max() <= 0.05 and stray["y"].max() <= 0.05
    assert stray["x"].max() > 1e-4  # the noise does reach the vehicle


def test_zero_idle_speed_and_a_demand_for_no_thrust_do_not_divide_by_zero(tmp_path: Path) -> None:
    """omega_min = 0 is in range; then U1 can clamp to 0 and eq. 8 must not divide by it."""
    path = tmp_path / "s.toml"
    path.write_text(
        '[scenario]\nname = "t"\nduration_s = 1.0\n\n[reference]\nkind = "hold"\n\n'
        "[nominal]\nomega_min_rad_s = 0.0\n\n[initial]\nv_down_m_s = -20.0\n",
        encoding="utf-8",
    )
    rec = run_in_process(load_scenario(path))
    assert rec.outcome is RunOutcome.COMPLETED
    assert rec.table.shape[0] == 500

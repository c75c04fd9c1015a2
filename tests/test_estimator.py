"""The navigation filter (autopilot.estimator) against the truth of the paper's model.

The truth is the paper's closed loop (DscController + PaperTrajectory on the
plant of eq. 2), flown on the true state unless a test says otherwise; the
sensor suite turns it into samples and the estimator turns those back into a
state.  With perfect sensors the remaining error is the strapdown's
discretisation of instantaneous samples (docs/estimator.md), not rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest

from autopilot.control.dsc import DscController, DscGains
from autopilot.estimator import Estimator, EstimatorParams, EstimatorStatus
from autopilot.estimator.fusion import fuse_rows
from autopilot.references import PaperTrajectory
from dscquad.geo import GeoOrigin
from dscquad.quadrotor import QuadrotorParams
from dscquad.sensor_types import GnssFix, SensorSamples
from dscquad.types import VehicleState
from sitl.model import QuadrotorModel
from sitl.sensor_suite import PositionSource, SensorSuite, SensorSuiteParams

DT = 0.002
ORIGIN = GeoOrigin()
REST = VehicleState(0, *([0.0] * 12))
SOURCES = (PositionSource.GPS, PositionSource.RTK, PositionSource.MOCAP)


@dataclass
class Flight:
    t: np.ndarray
    truth: np.ndarray
    estimate: np.ndarray
    statuses: list[EstimatorStatus]
    estimator: Estimator
    suite: SensorSuite

    def error(self) -> np.ndarray:
        """estimate - truth per state (yaw wrapped), rows = steps."""
        e: np.ndarray = self.estimate - self.truth
        e[:, 5] = (e[:, 5] + math.pi) % (2 * math.pi) - math.pi
        return e

    def max_error(self, after_s: float = 0.0, before_s: float = math.inf) -> dict[str, float]:
        w = (self.t >= after_s) & (self.t < before_s)
        e = np.abs(self.error()[w])
        return {
            "position_m": float(e[:, 0:3].max()),
            "attitude_rad": float(e[:, 3:6].max()),
            "velocity_m_s": float(e[:, 6:9].max()),
            "rates_rad_s": float(e[:, 9:12].max()),
        }


def fly(
    sensors: SensorSuiteParams,
    seconds: float,
    *,
    initial_estimate: VehicleState | None = REST,
    params: EstimatorParams | None = None,
    on_estimate: bool = False,
    status_every: int = 0,
    tamper: Callable[[SensorSamples], SensorSamples] | None = None,
) -> Flight:
    """The paper's trajectory (eq. 15) from rest; the controller flies the truth unless ``on_estimate``."""
    plant = QuadrotorParams()
    model = QuadrotorModel(plant, DT, REST)
    ctrl, ref = DscController(plant, DscGains()), PaperTrajectory()
    suite = SensorSuite(sensors, ORIGIN, DT)
    est = Estimator(params or EstimatorParams(), ORIGIN, initial_estimate)
    t, truth, estimate, statuses = [], [], [], []
    for k in range(round(seconds / DT)):
        x = model.state
        samples = suite.step(x, model.specific_force_body())
        est.update(tamper(samples) if tamper else samples)
        e = est.state()
        t.append(x.time_s)
        truth.append(x.values())
        estimate.append(e.values())
        if status_every and k % status_every == 0:
            statuses.append(est.status())
        model.step(ctrl.step(e if on_estimate else x, ref.sample(x.time_s)).command)
    return Flight(np.array(t), np.array(truth), np.array(estimate), statuses, est, suite)


def _with_latency(p: SensorSuiteParams, latency_s: float) -> SensorSuiteParams:
    return replace(
        p,
        gps=replace(p.gps, latency_s=latency_s),
        rtk=replace(p.rtk, latency_s=latency_s),
        mocap=replace(p.mocap, latency_s=latency_s),
    )


# ---------------------------------------------------------------- perfect sensors


@pytest.mark.parametrize("source", SOURCES)
def test_with_perfect_sensors_the_estimate_tracks_the_truth_over_a_maneuvering_flight(source):
    """10 s of eq. 15 (1 m circle, 1 m climb, +-30 deg yaw): errors below 5e-5 (m, rad, m/s, rad/s)."""
    f = fly(SensorSuiteParams.ideal(source), 10.0)
    err = f.max_error()
    assert err["position_m"] < 5e-5
    assert err["attitude_rad"] < 5e-5
    assert err["velocity_m_s"] < 1e-4
    assert err["rates_rad_s"] < 5e-5
    assert np.ptp(f.truth[:, 0]) > 1.5 and np.ptp(f.truth[:, 5]) > math.radians(50)  # it did maneuver
    st = f.estimator.status()
    assert not st.position_aiding_lost and st.horizontal_position_valid and st.position_resets == 0


@pytest.mark.parametrize("source, latency_s", [(PositionSource.GPS, 0.12), (PositionSource.GPS, 0.2),
                                               (PositionSource.MOCAP, 0.01)])  # fmt: skip
def test_position_latency_is_compensated_by_fusing_against_the_buffered_past_state(source, latency_s):
    """Delayed fixes fused at their time of validity: as good as no latency; stamped on arrival: far worse."""
    p = _with_latency(SensorSuiteParams.ideal(source), latency_s)
    err = fly(p, 8.0).max_error()
    assert err["position_m"] < 5e-5 and err["velocity_m_s"] < 1e-4 and err["attitude_rad"] < 5e-5

    def on_arrival(s: SensorSamples) -> SensorSamples:  # the naive filter: pretend a fix is valid when it arrives
        if s.gnss is not None and s.imu is not None:
            return s._replace(gnss=s.gnss._replace(time_us=s.imu.time_us))
        if s.vision is not None and s.imu is not None:
            return s._replace(vision=s.vision._replace(time_us=s.imu.time_us))
        return s

    naive = fly(p, 8.0, tamper=on_arrival).max_error()
    assert naive["position_m"] > 100 * err["position_m"]


def test_with_a_250_hz_imu_the_estimate_between_samples_is_extrapolated_to_the_control_step():
    """The IMU every other 2 ms step: state(t) is stamped t and stays within 3 mm / 3 mrad of the truth."""
    p = SensorSuiteParams.ideal(PositionSource.GPS, imu_rate_hz=250.0)
    plant = QuadrotorParams()
    model = QuadrotorModel(plant, DT, REST)
    ctrl, ref = DscController(plant, DscGains()), PaperTrajectory()
    suite, est = SensorSuite(p, ORIGIN, DT), Estimator(EstimatorParams(), ORIGIN, REST)
    worst = np.zeros(12)
    for k in range(2500):
        x = model.state
        est.update(suite.step(x, model.specific_force_body()))
        e = est.state(x.time_us)
        assert e.time_us == x.time_us
        if k > 50:  # after the first samples (the one at t = 0 is taken before the motors spin)
            worst = np.maximum(worst, np.abs(np.subtract(e.values(), x.values())))
        model.step(ctrl.step(e, ref.sample(x.time_s)).command)
    assert worst[0:3].max() < 3e-3 and worst[3:6].max() < 3e-3 and worst[6:9].max() < 0.01


# ---------------------------------------------------------------- convergence and biases


@pytest.mark.parametrize(
    "source, settle_s, bound_deg",
    [(PositionSource.MOCAP, 2.0, 0.5), (PositionSource.GPS, 6.0, 2.0)],
)
def test_from_a_30_deg_attitude_error_the_estimate_converges(source, settle_s, bound_deg):
    """Initial roll and yaw both 30 deg off, the filter told so (init_attitude_sd_rad = 0.6 rad)."""
    wrong = REST._replace(roll_rad=math.radians(30.0), yaw_rad=math.radians(30.0))
    f = fly(
        SensorSuiteParams.ideal(source), 10.0, initial_estimate=wrong, params=EstimatorParams(init_attitude_sd_rad=0.6)
    )
    assert math.degrees(f.max_error(before_s=0.5)["attitude_rad"]) > 10.0  # it really started wrong
    assert math.degrees(f.max_error(after_s=settle_s)["attitude_rad"]) < bound_deg


def test_with_the_default_initial_uncertainty_a_30_deg_error_still_converges_without_a_reset():
    """EKF2_ANGERR_INIT = 0.1 rad assumes an aligned start; 30 deg (5 sigma) is absorbed, more slowly."""
    wrong = REST._replace(roll_rad=math.radians(30.0), yaw_rad=math.radians(30.0))
    f = fly(SensorSuiteParams.ideal(PositionSource.GPS), 10.0, initial_estimate=wrong)
    late = f.max_error(after_s=8.0)
    assert math.degrees(late["attitude_rad"]) < 3.0 and late["position_m"] < 0.1
    assert f.estimator.status().position_resets == 0


GYRO_BIAS = (0.01, -0.02, 0.015)
ACCEL_BIAS = (0.1, -0.1, 0.2)


def _biased(source: PositionSource) -> SensorSuiteParams:
    p = SensorSuiteParams.ideal(source)
    return replace(p, imu=p.imu.with_offsets(GYRO_BIAS, ACCEL_BIAS))


def test_gyro_and_accel_biases_are_estimated_with_motion_capture():
    """10 s of eq. 15 with mocap: gyro bias within 1e-4 rad/s, accelerometer bias within 0.01 m/s^2."""
    f = fly(_biased(PositionSource.MOCAP), 10.0)
    st = f.estimator.status()
    np.testing.assert_allclose(st.gyro_bias_rad_s, GYRO_BIAS, atol=1e-4)
    np.testing.assert_allclose(st.accel_bias_m_s2, ACCEL_BIAS, atol=0.01)
    assert f.max_error(after_s=9.0)["rates_rad_s"] < 1e-4  # the body rates come out bias-free


@pytest.mark.slow  # a 20 s flight
def test_gyro_and_accel_biases_are_estimated_with_gps():
    """20 s with GPS (noise floor 0.5 m): gyro within 2e-3 rad/s; accel within 0.05 (N, E) and 0.01 (down) m/s^2."""
    f = fly(_biased(PositionSource.GPS), 20.0)
    st = f.estimator.status()
    np.testing.assert_allclose(st.gyro_bias_rad_s, GYRO_BIAS, atol=2e-3)
    np.testing.assert_allclose(st.accel_bias_m_s2[:2], ACCEL_BIAS[:2], atol=0.05)
    assert st.accel_bias_m_s2[2] == pytest.approx(ACCEL_BIAS[2], abs=0.01)


# ---------------------------------------------------------------- outages and bad data


def test_a_gps_outage_is_flagged_within_the_timeout_and_cleared_when_fixes_return():
    latency = 0.12
    p = SensorSuiteParams.ideal(PositionSource.GPS)
    p = replace(p, gps=replace(p.gps, latency_s=latency, outage_start_s=4.0, outage_duration_s=3.0))
    f = fly(p, 9.0, status_every=1)
    timeout = f.estimator.params.aiding_timeout_s
    lost = np.array([s.position_aiding_lost for s in f.statuses])
    t = f.t
    last_fix_fused = 3.8 + latency  # the last fix before the window is valid at 3.8 s and arrives 0.12 s later
    first_fix_back = 7.0 + latency
    assert not lost[t < last_fix_fused + timeout].any()
    assert lost[(t > last_fix_fused + timeout + DT) & (t < first_fix_back)].all()
    assert not lost[t >= first_fix_back].any()
    # 3 s of dead reckoning is within EKF2_NOAID_TOUT (5 s): the position stays valid, its variance grows.
    assert all(s.horizontal_position_valid for s in f.statuses)
    var_n = np.array([s.covariance_diagonal[6] for s in f.statuses])
    assert var_n[np.searchsorted(t, first_fix_back) - 1] > 10 * var_n[np.searchsorted(t, last_fix_fused)]
    assert np.isfinite(f.estimate).all()
    assert f.max_error(after_s=first_fix_back + 1.0)["position_m"] < 0.01


def test_a_long_outage_invalidates_the_horizontal_position_after_the_dead_reckoning_limit():
    p = SensorSuiteParams.ideal(PositionSource.GPS)
    p = replace(p, gps=replace(p.gps, outage_start_s=2.0, outage_duration_s=6.0))
    f = fly(p, 9.0, status_every=1)
    t = f.t
    valid = np.array([s.horizontal_position_valid for s in f.statuses])
    limit = f.estimator.params.dead_reckoning_limit_s
    assert valid[t < 1.8 + limit].all()
    assert not valid[(t > 1.8 + limit + DT) & (t < 8.0)].any()
    assert valid[t >= 8.0].all()
    assert not f.statuses[-1].gnss_fix_ok or f.statuses[-1].horizontal_position_valid


def test_no_fix_samples_are_counted_but_never_fused():
    est = Estimator(EstimatorParams(), ORIGIN, REST)
    nan = math.nan
    from dscquad.sensor_types import GnssFixType, ImuSample

    est.feed_imu(ImuSample(2000, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81))
    before = est.state()
    est.feed_gnss(GnssFix(2000, GnssFixType.NO_FIX, nan, nan, nan, nan, nan, nan, 0, math.inf, math.inf, math.inf))
    assert est.state() == before and not est.status().gnss_fix_ok


def test_an_outlier_fix_is_rejected_and_a_persistent_offset_is_reset_to_after_the_reset_timeout():
    """A 50 m jump fails the 5-sigma gate; after reset_timeout_s of rejections the filter believes it."""

    def jump(s: SensorSamples) -> SensorSamples:
        if s.gnss is not None and s.gnss.time_us >= 2_000_000:
            lat, lon = ORIGIN.to_global(*ORIGIN.to_local(s.gnss.lat_deg, s.gnss.lon_deg))
            north, east = ORIGIN.to_local(lat, lon)
            lat, lon = ORIGIN.to_global(north + 50.0, east)
            return s._replace(gnss=s.gnss._replace(lat_deg=lat, lon_deg=lon))
        return s

    params = EstimatorParams(reset_timeout_s=3.0)
    f = fly(SensorSuiteParams.ideal(PositionSource.GPS), 7.0, params=params, status_every=1, tamper=jump)
    t = f.t
    rejecting = (t > 2.1) & (t < 4.9)
    assert max(s.gnss_position_test_ratio for s, r in zip(f.statuses, rejecting) if r) > 1.0
    assert np.abs(f.error()[rejecting, 0]).max() < 0.05  # the jump was not believed...
    assert f.statuses[-1].position_resets == 1
    assert f.error()[-1, 0] == pytest.approx(50.0, abs=0.05)  # ...until it had persisted for 3 s


# ---------------------------------------------------------------- alignment without an initial state


@pytest.mark.parametrize(
    "source, roll_deg, pitch_deg, yaw_deg",
    [
        (PositionSource.GPS, 0.0, 0.0, 0.0),
        (PositionSource.GPS, 3.0, -4.0, 120.0),
        (PositionSource.MOCAP, -2.0, 5.0, -150.0),
    ],
)
def test_on_the_ground_the_filter_aligns_itself_from_the_accelerometer_and_a_heading_source(
    source, roll_deg, pitch_deg, yaw_deg
):
    """Tilt from the accelerometer, yaw from the magnetometer (GPS) or the vision yaw (mocap, no magnetometer)."""
    r, p, y = (math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg))
    at_rest = REST._replace(north_m=5.0, east_m=-3.0, roll_rad=r, pitch_rad=p, yaw_rad=y)
    sensors = replace(SensorSuiteParams.ideal(source), mag_enabled=source is not PositionSource.MOCAP)
    suite = SensorSuite(sensors, ORIGIN, DT)
    est = Estimator(EstimatorParams(), ORIGIN)
    assert not est.status().initialised
    reaction = (9.81 * math.sin(p), -9.81 * math.sin(r) * math.cos(p), -9.81 * math.cos(r) * math.cos(p))
    for k in range(1000):  # 2 s at rest on a tilted ground: the specific force is the ground reaction
        est.update(suite.step(at_rest._replace(time_us=k * 2000), reaction))
    st, e = est.status(), est.state()
    assert st.initialised and st.yaw_aligned and st.position_initialised and st.horizontal_position_valid
    assert (e.roll_rad, e.pitch_rad) == pytest.approx((r, p), abs=1e-6)
    assert math.remainder(e.yaw_rad - y, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    assert (e.north_m, e.east_m, e.down_m) == pytest.approx((5.0, -3.0, 0.0), abs=1e-6)


# ---------------------------------------------------------------- closed loop on the estimate


@pytest.mark.slow  # two 20 s flights
@pytest.mark.parametrize("source", [PositionSource.GPS, PositionSource.MOCAP])
def test_the_dsc_cascade_flying_on_the_estimate_stays_within_1e_4_m_of_the_state_level_run(source):
    state_level = fly(SensorSuiteParams.ideal(source), 20.0)
    on_estimate = fly(SensorSuiteParams.ideal(source), 20.0, on_estimate=True)
    d = np.abs(on_estimate.truth - state_level.truth)
    assert d[:, 0:3].max() < 1e-4  # metres
    assert d[:, 3:6].max() < 1e-4  # rad
    assert d[:, 6:9].max() < 1e-4  # m/s
    ref = PaperTrajectory()
    tail = on_estimate.t >= 3.0
    e_x = on_estimate.truth[tail, 0] - np.array([ref.sample(t).north_m for t in on_estimate.t[tail]])
    assert np.abs(e_x).max() < 0.015  # and it still meets the nominal tracking bound (test_closed_loop.py)


def test_a_fused_gnss_fix_equals_textbook_sequential_scalar_kalman_updates():
    """Cross-check of the batch fusion: velocity rows then position rows, one scalar at a time, by hand."""
    from dscquad.sensor_types import GnssFixType, ImuSample

    est = Estimator(EstimatorParams(), ORIGIN, REST)
    for k in range(1, 26):  # 50 ms of hover: a covariance with correlations
        est.feed_imu(ImuSample(k * 2000, 0.01, -0.02, 0.03, 0.1, -0.05, -9.7))
    x0, P = est.state(), est.P.copy()
    z_p, z_v = (0.3, -0.2, 0.1), (0.05, -0.04, 0.02)
    lat, lon = ORIGIN.to_global(z_p[0], z_p[1])
    fix = GnssFix(
        int(est.time_us or 0), GnssFixType.FIX_3D, lat, lon, ORIGIN.alt_amsl_m - z_p[2], *z_v, 10, 0.0, 0.0, 0.0
    )
    p = est.params
    var_h, var_v, var_vel = (
        p.gnss_position_noise_m**2,
        (1.5 * p.gnss_position_noise_m) ** 2,
        p.gnss_velocity_noise_m_s**2,
    )
    est.feed_gnss(fix)

    def scalar_updates(P, rows):
        dx = np.zeros(P.shape[0])
        for i, y, r in rows:
            s = P[i, i] + r
            k = P[:, i] / s
            dx += k * (y - dx[i])
            P = P - np.outer(k, P[i, :])
        return P, dx

    vel0, pos0 = np.array(x0[7:10]), np.array(x0[1:4])
    P, dx_v = scalar_updates(P, [(3 + i, z_v[i] - vel0[i], var_vel) for i in range(3)])
    pos1 = pos0 + dx_v[6:9]
    P, dx_p = scalar_updates(P, [(6 + i, z_p[i] - pos1[i], (var_h, var_h, var_v)[i]) for i in range(3)])
    np.testing.assert_allclose(est.P, P, atol=1e-14)
    x1 = est.state()
    np.testing.assert_allclose(x1[1:4], pos1 + dx_p[6:9], atol=1e-12)
    np.testing.assert_allclose(x1[7:10], vel0 + dx_v[3:6] + dx_p[3:6], atol=1e-12)


def test_a_group_fused_at_once_equals_its_rows_fused_one_after_the_other() -> None:
    # The claim of autopilot.estimator.fusion: with independent noises, K = P H^T S^-1 over the group is the
    # sequential Kalman update, row by row.
    rng = np.random.default_rng(3)
    a = rng.normal(size=(16, 16))
    P0 = a @ a.T + 16 * np.eye(16)
    rows = [(((10, 1.0), (4, -0.12)), 0.3, 0.04), (((11, 1.0), (5, -0.12)), -0.2, 0.04), (((12, 1.0),), 0.1, 0.09)]
    ok, _, P_group, dx_group = fuse_rows(P0, rows, gate_sd=1e3)
    assert ok
    P, dx = P0, np.zeros(16)
    for h, y, r in rows:
        # Each later row sees the innovation left after the corrections so far: y - H dx.
        y_left = y - sum(c * dx[i] for i, c in h)
        ok1, _, P, step = fuse_rows(P, [(h, y_left, r)], gate_sd=1e3)
        assert ok1
        dx = dx + step
    assert np.allclose(P_group, P, rtol=0, atol=1e-12) and np.allclose(dx_group, dx, rtol=0, atol=1e-12)


def test_a_group_with_one_innovation_beyond_its_gate_is_rejected_whole() -> None:
    P0 = np.eye(16)
    rows = [(((10, 1.0),), 0.1, 1.0), (((11, 1.0),), 10.0, 1.0)]  # S = 2 each: ratio 100 / (4 * 2) for the second
    ok, ratio, P, dx = fuse_rows(P0, rows, gate_sd=2.0)
    assert not ok and ratio == pytest.approx(100.0 / 8.0)
    assert P is P0 and not dx.any()


# ---------------------------------------------------------------- on the ground (the land detector says at rest)


@pytest.mark.parametrize("at_rest", [True, False])
def test_at_rest_the_filter_holds_still_where_it_stood_and_levels_a_tilt_it_never_felt(at_rest):
    """Resting on the ground with a 10 deg roll and 8 deg pitch error (what a rigid touchdown that levels the
    airframe leaves, the gyro never having felt it) and default GPS noise: told it rests, the filter fuses zero
    velocity, holds its position and levels its tilt on the accelerometer (EKF2's on-ground aiding); not told,
    the tilt error turns gravity into a horizontal acceleration, and the estimate moves and wanders with GPS."""
    sensors = SensorSuiteParams()  # default noise: GPS with its slow 1 m / 2 m errors
    suite = SensorSuite(sensors, ORIGIN, DT)
    truth = REST._replace(north_m=2.0, east_m=1.0)
    est = Estimator(EstimatorParams(), ORIGIN, initial=truth._replace(roll_rad=math.radians(10.0),
                                                                    pitch_rad=math.radians(8.0)))  # fmt: skip
    est.set_at_rest(at_rest)
    level = (0.0, 0.0, -9.81)  # the ground holds it: the specific force is +g up
    worst_speed = worst_offset = 0.0
    for k in range(2500):  # 5 s
        est.update(suite.step(truth._replace(time_us=k * 2000), level))
        e = est.state()
        if k >= 1000:  # after 2 s
            worst_speed = max(worst_speed, math.hypot(e.v_north_m_s, e.v_east_m_s, e.v_down_m_s))
            worst_offset = max(worst_offset, math.hypot(e.north_m - 2.0, e.east_m - 1.0, e.down_m))
    tilt = math.degrees(math.hypot(e.roll_rad, e.pitch_rad))
    if at_rest:
        assert worst_speed < 0.05 and worst_offset < 0.01  # still, where it stood (not where GPS wanders)
        assert tilt < 2.0  # levelled to within the accelerometer's turn-on bias (about 1.5 deg here)
    else:
        assert worst_speed > 0.1 and worst_offset > 0.3


def test_leaving_the_rest_releases_the_constraints_without_moving_the_estimate():
    """Take-off: set_at_rest(False) changes nothing at once (continuous), and the hold no longer applies."""
    suite = SensorSuite(SensorSuiteParams.ideal(PositionSource.GPS), ORIGIN, DT)
    est = Estimator(EstimatorParams(), ORIGIN, initial=REST)
    est.set_at_rest(True)
    for k in range(500):
        est.update(suite.step(REST._replace(time_us=k * 2000), (0.0, 0.0, -9.81)))
    before = est.state()
    est.set_at_rest(False)
    assert est.state() == before and not est.at_rest

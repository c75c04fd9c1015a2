"""Where the PID's gains come from: PX4 v1.14's defaults on this airframe, and the one-knob bandwidth scaling.

The tuning itself is in docs/controllers.md ("Tuning for eq. 15", "Tuning by margins") and the scripts
``docs/tune_pid.py`` and ``docs/tune_pid_margins.py``; :class:`autopilot.control.pid.PidGains`' defaults and
its presets are their results.
"""

from __future__ import annotations

from dataclasses import replace

from autopilot.control.pid import PidGains
from dscquad.quadrotor import QuadrotorParams

#: The bandwidth factor of the first tuning (docs/controllers.md, "Tuning for eq. 15"): preset
#: ``eq15-k2.75`` is bandwidth_scaled(px4_defaults(), TUNED_BANDWIDTH_SCALE), rounded to 4 digits,
#: without the gyro filter and the hover-thrust estimator, with a first-order D-term filter.
TUNED_BANDWIDTH_SCALE = 2.75

#: The per-loop factors of the margin-based tuning (docs/controllers.md, "Tuning by margins";
#: ``docs/tune_pid_margins.py`` derives them): PidGains() is px4_defaults() with each loop's P gains
#: times its factor and I gains times its square, PX4's filters, rounded to 4 digits.
MARGIN_SCALES = {"rate": 1.9, "attitude": 1.95, "velocity": 2.8, "position": 1.95}


def px4_defaults(model: QuadrotorParams | None = None) -> PidGains:
    """PX4 v1.14's default parameters in this cascade's units, before tuning (docs/controllers.md).

    Position and velocity gains are PX4's as they are (PX4 already states them
    in m/s per m and m/s^2 per m/s).  Rate gains are PX4's normalised torque per
    rad/s times alpha_max = l k_f w_max^2 / I_x (roll, pitch) or
    2 k_m w_max^2 / I_z (yaw): the angular acceleration full torque gives this
    airframe (161 rad/s^2 and 80.5 rad/s^2 for eq. 14).
    """
    m = model if model is not None else QuadrotorParams()
    a_xy = m.arm_m * m.k_f_n_s2 * m.omega_max_rad_s**2 / m.ixx_kg_m2
    a_z = 2.0 * m.k_m_nm_s2 * m.omega_max_rad_s**2 / m.izz_kg_m2
    return PidGains(
        pos_xy_p=0.95,
        pos_z_p=1.0,
        vel_xy_p=1.8,
        vel_xy_i=0.4,
        vel_xy_d=0.2,
        vel_z_p=4.0,
        vel_z_i=2.0,
        vel_z_d=0.0,
        vel_deriv_lp_hz=5.0,
        att_roll_p=6.5,
        att_pitch_p=6.5,
        att_yaw_p=2.8,
        rate_roll_p=0.15 * a_xy,
        rate_roll_i=0.2 * a_xy,
        rate_roll_d=0.003 * a_xy,
        rate_roll_int_lim_rad_s2=0.3 * a_xy,
        rate_pitch_p=0.15 * a_xy,
        rate_pitch_i=0.2 * a_xy,
        rate_pitch_d=0.003 * a_xy,
        rate_pitch_int_lim_rad_s2=0.3 * a_xy,
        rate_yaw_p=0.2 * a_z,
        rate_yaw_i=0.1 * a_z,
        rate_yaw_d=0.0,
        rate_yaw_int_lim_rad_s2=0.3 * a_z,
        rate_deriv_lp_hz=30.0,
    )


def bandwidth_scaled(gains: PidGains, k: float) -> PidGains:
    """Every loop k times faster, the ratios between loops kept (the tuning procedure's one knob).

    P gains (1/s) and filter cut-offs scale by k, I gains (1/s^2) by k^2; the
    dimensionless D gains, the limits and the integrator limits stay.
    """
    g = gains
    return replace(
        g,
        pos_xy_p=g.pos_xy_p * k,
        pos_z_p=g.pos_z_p * k,
        vel_xy_p=g.vel_xy_p * k,
        vel_xy_i=g.vel_xy_i * k * k,
        vel_z_p=g.vel_z_p * k,
        vel_z_i=g.vel_z_i * k * k,
        vel_deriv_lp_hz=g.vel_deriv_lp_hz * k,
        att_roll_p=g.att_roll_p * k,
        att_pitch_p=g.att_pitch_p * k,
        att_yaw_p=g.att_yaw_p * k,
        rate_roll_p=g.rate_roll_p * k,
        rate_roll_i=g.rate_roll_i * k * k,
        rate_pitch_p=g.rate_pitch_p * k,
        rate_pitch_i=g.rate_pitch_i * k * k,
        rate_yaw_p=g.rate_yaw_p * k,
        rate_yaw_i=g.rate_yaw_i * k * k,
        rate_deriv_lp_hz=g.rate_deriv_lp_hz * k,
    )

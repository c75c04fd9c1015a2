"""The stateless stages of the PX4-style cascade (:mod:`autopilot.control.pid`), one PX4 function each.

Plain float math in the order PX4 writes it (the 500 Hz path: no numpy on 3-vectors); the
controller's step calls them in turn and keeps every state (integrators, filters) itself.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from autopilot.control.px4_math import body_axes, limit_tilt, quat_from_dcm
from dscquad.conventions import quat_mul

if TYPE_CHECKING:
    from autopilot.control.pid import PidGains

#: AttitudeControl::update: qd_red is unusable when the two thrust axes are (nearly) opposite.
_ANTIPARALLEL = 1.0 - 1e-5

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def thrust_setpoint(
    g: PidGains,
    u1_full: float,
    t_hover: float,
    grav: float,
    ac_n: float,
    ac_e: float,
    ac_d: float,
    ev_n: float,
    ev_e: float,
    ev_d: float,
) -> tuple[float, float, float, Vec3, bool, float, float, float]:
    """PositionControl::_accelerationControl and the saturations of _velocityControl.

    From the acceleration setpoint ``ac_*`` (NED) and the velocity error ``ev_*``: the thrust vector
    (N, NED), the body z axis the velocity loop asked for before the tilt limit, whether a limit
    acted, and the velocity error the integrators take (vertical anti-windup, horizontal tracking
    anti-windup).  Scalars in and out: the 500 Hz path packs no tuples it does not need.
    """
    t_min = max(g.thrust_min_frac, 1e-3) * u1_full  # PX4 keeps a tiny minimum to infer the direction
    t_max = g.thrust_max_frac * u1_full
    zsf = grav if g.acc_decouple else grav - ac_d  # -(z specific force)
    nb = math.sqrt(ac_n * ac_n + ac_e * ac_e + zsf * zsf)
    raw = (-ac_n / nb, -ac_e / nb, zsf / nb)
    bz = limit_tilt(raw, g.tilt_max_rad)
    limited = bz is not raw
    coll = min((ac_d * (t_hover / grav) - t_hover) / bz[2], -t_min)  # negative: up
    tx, ty, tz = bz[0] * coll, bz[1] * coll, bz[2] * coll

    # Vertical anti-windup, then vertical-priority saturation keeping a horizontal margin.
    if (tz >= -t_min and ev_d >= 0.0) or (tz <= -t_max and ev_d <= 0.0):
        ev_d = 0.0
    txy = math.sqrt(tx * tx + ty * ty)
    t_h = min(txy, g.thrust_xy_margin_frac * u1_full)
    tz_max = math.sqrt(max(t_max * t_max - t_h * t_h, 0.0))
    if tz < -tz_max:
        tz, limited = -tz_max, True
    rem = t_max * t_max - tz * tz
    txy_max = math.sqrt(rem) if rem > 0.0 else 0.0
    if txy > txy_max:
        tx, ty, limited = tx / txy * txy_max, ty / txy * txy_max, True
    # Tracking anti-windup on the horizontal integrator (Rundqwist 1990, as PX4).
    prod = grav / t_hover
    pa_n, pa_e = tx * prod, ty * prod
    if ac_n * ac_n + ac_e * ac_e > pa_n * pa_n + pa_e * pa_e:
        arw = 2.0 / g.vel_xy_p
        ev_n -= arw * (ac_n - pa_n)
        ev_e -= arw * (ac_e - pa_e)
    return tx, ty, tz, raw, limited, ev_n, ev_e, ev_d


def attitude_setpoint(
    tx: float, ty: float, tz: float, raw: Vec3, limited: bool, yaw_rad: float
) -> tuple[float, Vec3, Quat, float, float, float, float]:
    """ControlMath::thrustToAttitude: U1 (N), the desired body z axis, the attitude setpoint quaternion,
    its pitch and roll, and the pitch and roll the velocity loop asked for before the limits (for the log)."""
    u1 = math.sqrt(tx * tx + ty * ty + tz * tz)
    bzd = (-tx / u1, -ty / u1, -tz / u1)
    (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = body_axes(bzd, yaw_rad)
    qd = quat_from_dcm(x0, y0, z0, x1, y1, z1, x2, y2, z2)
    theta_d = math.asin(max(-1.0, min(1.0, -x2)))  # Euler angles of the setpoint, for the log
    phi_d = math.atan2(y2, z2)
    if not limited:
        theta_bar, phi_bar = theta_d, phi_d
    else:  # what the velocity loop asked for before the tilt limit and the thrust saturation
        (_, _, rx2), (_, _, ry2), _ = body_axes(raw, yaw_rad)
        theta_bar = math.asin(max(-1.0, min(1.0, -rx2)))
        phi_bar = math.atan2(ry2, raw[2])
    return u1, bzd, qd, theta_d, phi_d, theta_bar, phi_bar


def rate_setpoint(g: PidGains, phi: float, th: float, psi: float, bzd: Vec3, qd: Quat, yaw_rate_rad_s: float) -> Vec3:
    """AttitudeControl::update: the body-rate setpoint (rad/s), reduced (tilt) attitude first, yaw weighted,
    with the yaw-rate feed-forward, limited to the rate limits."""
    sf, cf = math.sin(0.5 * phi), math.cos(0.5 * phi)
    st, ct = math.sin(0.5 * th), math.cos(0.5 * th)
    sp, cp = math.sin(0.5 * psi), math.cos(0.5 * psi)
    qv = (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )  # Z-Y-X Euler -> quaternion, body to world
    qw, qx, qy, qz = qv
    ez = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), qw * qw - qx * qx - qy * qy + qz * qz)
    cx = ez[1] * bzd[2] - ez[2] * bzd[1]
    cy = ez[2] * bzd[0] - ez[0] * bzd[2]
    cz = ez[0] * bzd[1] - ez[1] * bzd[0]
    w0 = ez[0] * bzd[0] + ez[1] * bzd[1] + ez[2] * bzd[2] + 1.0  # unit vectors: |a||b| = 1
    nq = math.sqrt(w0 * w0 + cx * cx + cy * cy + cz * cz)
    qred = (w0 / nq, cx / nq, cy / nq, cz / nq) if nq > 1e-12 else (0.0, 1.0, 0.0, 0.0)
    if abs(qred[1]) > _ANTIPARALLEL or abs(qred[2]) > _ANTIPARALLEL:
        qred = qd
    else:
        qred = quat_mul(qred, qv)
    qmix = quat_mul((qred[0], -qred[1], -qred[2], -qred[3]), qd)
    if qmix[0] < 0.0:
        qmix = (-qmix[0], -qmix[1], -qmix[2], -qmix[3])
    yw = g.att_yaw_weight
    mw = min(max(qmix[0], -1.0), 1.0)
    mz = min(max(qmix[3], -1.0), 1.0)
    qdw = quat_mul(qred, (math.cos(yw * math.acos(mw)), 0.0, 0.0, math.sin(yw * math.asin(mz))))
    qe = quat_mul((qw, -qx, -qy, -qz), qdw)
    sgn = 2.0 if qe[0] >= 0.0 else -2.0  # canonical: the short way round
    # Yaw-rate feed-forward about the world z axis, in body axes (last row of R_B->W).
    yr = yaw_rate_rad_s
    rs_x = sgn * qe[1] * g.att_roll_p + 2.0 * (qx * qz - qw * qy) * yr
    rs_y = sgn * qe[2] * g.att_pitch_p + 2.0 * (qy * qz + qw * qx) * yr
    rs_z = sgn * qe[3] * g.att_yaw_p / yw + (qw * qw - qx * qx - qy * qy + qz * qz) * yr
    rs_x = min(max(rs_x, -g.rate_roll_max_rad_s), g.rate_roll_max_rad_s)
    rs_y = min(max(rs_y, -g.rate_pitch_max_rad_s), g.rate_pitch_max_rad_s)
    rs_z = min(max(rs_z, -g.rate_yaw_max_rad_s), g.rate_yaw_max_rad_s)
    return rs_x, rs_y, rs_z

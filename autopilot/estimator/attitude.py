"""Plain-float attitude helpers for the estimator's hot loop (numpy on 3-vectors costs ~20x).

Quaternions are (w, x, y, z) of R_B->W (Hamilton, scalar first); Z-Y-X Euler as
dscquad.conventions; their product is dscquad.conventions.quat_mul, the angle wrap its wrap_pi.

>>> from dscquad.conventions import quat_mul
>>> q = quat_mul(quat_exp(0.0, 0.0, 0.5), quat_exp(0.0, 0.0, 0.25))
>>> round(unit_quaternion_to_euler(*q)[2], 12)
0.75
"""

from __future__ import annotations

import math

from dscquad.conventions import unit_quaternion_to_euler, wrap_pi

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def quat_exp(rx: float, ry: float, rz: float) -> Quat:
    """The unit quaternion of the rotation vector (rx, ry, rz), rad."""
    a2 = rx * rx + ry * ry + rz * rz
    if a2 < 1e-12:  # 2nd-order series: exact to rounding for |r| < 1e-6
        return (1.0 - a2 / 8.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    a = math.sqrt(a2)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), rx * s, ry * s, rz * s)


def normalise(q: Quat) -> Quat:
    """q / |q|, with a non-negative scalar part."""
    w, x, y, z = q
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return (w * n, x * n, y * n, z * n)


def dcm(q: Quat) -> tuple[float, float, float, float, float, float, float, float, float]:
    """R_B->W of the unit quaternion, row-major."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        1.0 - 2.0 * (yy + zz),
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        1.0 - 2.0 * (xx + zz),
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        1.0 - 2.0 * (xx + yy),
    )


def yaw_jacobian(q: Quat) -> tuple[float, float, float]:
    """d(yaw)/d(dtheta) for a world-frame rotation error: (tan(theta) cos(psi), tan(theta) sin(psi), 1)."""
    _, pitch, yaw = unit_quaternion_to_euler(*q)
    t = math.tan(pitch)
    return (t * math.cos(yaw), t * math.sin(yaw), 1.0)


def heading_from_mag(field: Vec3, roll_rad: float, pitch_rad: float, declination_rad: float) -> float:
    """Yaw (rad) that a body at this roll and pitch must have to read ``field`` (body, gauss)."""
    mx, my, mz = field
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    hy = cf * my - sf * mz
    hx = ct * mx + st * (sf * my + cf * mz)
    return wrap_pi(declination_rad - math.atan2(hy, hx))

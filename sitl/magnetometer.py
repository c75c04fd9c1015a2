"""A three-axis magnetometer: a fixed earth field in NED, rotated into the body frame.

    m_B = R_B->W^T m_W + hard_iron_B + n,     n ~ N(0, diag(s_xy^2, s_xy^2, s_z^2))

as PX4's SIH ``SensorMagSim`` (field from the World Magnetic Model at the
home position, white noise, ``SIM_MAG_OFFSET_*`` as the hard-iron offset).
The default field is the WMM2025 value at PX4 SITL's home in Zurich
(docs/sensors.md).  Heading follows from the horizontal components:
``psi = declination - atan2(m_h_y, m_h_x)`` with ``m_h`` the field de-rotated
by roll and pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from dscquad.conventions import wrap_pi
from dscquad.parameters import check, param
from dscquad.sensor_types import MagSample
from dscquad.types import VehicleState
from sitl.random_stream import NormalStream, check_seed


@dataclass(frozen=True)
class MagParams:
    """Earth field and sensor errors; defaults and their sources: docs/sensors.md."""

    rate_hz: float = param("Hz", 0.0, 500.0, "sample rate", 20.0, lo_open=True)
    earth_field_north_gauss: float = param("gauss", -1.0, 1.0, "earth field, north (WMM2025, Zurich)", 0.2151986)
    earth_field_east_gauss: float = param("gauss", -1.0, 1.0, "earth field, east (WMM2025, Zurich)", 0.0128684)
    earth_field_down_gauss: float = param("gauss", -1.0, 1.0, "earth field, down (WMM2025, Zurich)", 0.4324238)
    noise_sd_xy_gauss: float = param("gauss", 0.0, 1.0, "white noise on x_B and y_B", 0.02)
    noise_sd_z_gauss: float = param("gauss", 0.0, 1.0, "white noise on z_B", 0.03)
    hard_iron_x_gauss: float = param("gauss", -2.0, 2.0, "hard-iron offset, x_B", 0.0)
    hard_iron_y_gauss: float = param("gauss", -2.0, 2.0, "hard-iron offset, y_B", 0.0)
    hard_iron_z_gauss: float = param("gauss", -2.0, 2.0, "hard-iron offset, z_B", 0.0)
    seed: int = 5

    def __post_init__(self) -> None:
        check(self)
        check_seed(self.seed, "seed")

    def ideal(self) -> MagParams:
        return replace(
            self,
            noise_sd_xy_gauss=0.0,
            noise_sd_z_gauss=0.0,
            hard_iron_x_gauss=0.0,
            hard_iron_y_gauss=0.0,
            hard_iron_z_gauss=0.0,
        )

    @property
    def declination_rad(self) -> float:
        """Angle from true north to the field's horizontal component, positive east."""
        return math.atan2(self.earth_field_east_gauss, self.earth_field_north_gauss)


def heading_from_field(
    field_body_gauss: tuple[float, float, float], roll_rad: float, pitch_rad: float, declination_rad: float
) -> float:
    """Yaw (rad, [-pi, pi) by :func:`~dscquad.conventions.wrap_pi`) of the body whose magnetometer reads
    ``field_body_gauss`` at that roll and pitch.

    >>> p = MagParams()
    >>> round(heading_from_field((p.earth_field_north_gauss, p.earth_field_east_gauss,
    ...     p.earth_field_down_gauss), 0.0, 0.0, p.declination_rad), 12)
    0.0
    """
    mx, my, mz = field_body_gauss
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    # m_h = Ry(pitch) Rx(roll) m_B: the field in the yaw-only (level) frame.
    hy = cf * my - sf * mz
    hx = ct * mx + st * (sf * my + cf * mz)
    psi = declination_rad - math.atan2(hy, hx)
    return wrap_pi(psi)


class MagnetometerModel:
    """Turns the true attitude into a :class:`MagSample`; one call per sample period."""

    def __init__(self, params: MagParams) -> None:
        self.params = params
        self.period_s = 1.0 / params.rate_hz
        self._noise = NormalStream(params.seed, 3)
        self._field = (params.earth_field_north_gauss, params.earth_field_east_gauss, params.earth_field_down_gauss)

    def sample(self, truth: VehicleState) -> MagSample:
        p = self.params
        n = self._noise.next()
        sf, cf = math.sin(truth.roll_rad), math.cos(truth.roll_rad)
        st, ct = math.sin(truth.pitch_rad), math.cos(truth.pitch_rad)
        sp, cp = math.sin(truth.yaw_rad), math.cos(truth.yaw_rad)
        mn, me, md = self._field
        # R_B->W^T m_W (rows of R^T = columns of the matrix under eq. 2).
        bx = ct * cp * mn + ct * sp * me - st * md
        by = (sf * st * cp - cf * sp) * mn + (sf * st * sp + cf * cp) * me + sf * ct * md
        bz = (cf * st * cp + sf * sp) * mn + (cf * st * sp - sf * cp) * me + cf * ct * md
        sxy, sz = p.noise_sd_xy_gauss, p.noise_sd_z_gauss
        return MagSample(
            truth.time_us,
            bx + p.hard_iron_x_gauss + sxy * n[0],
            by + p.hard_iron_y_gauss + sxy * n[1],
            bz + p.hard_iron_z_gauss + sz * n[2],
        )

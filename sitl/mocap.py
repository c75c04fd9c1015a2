"""Motion capture (OptiTrack, Vicon, Qualisys) as PX4 takes it: an external-vision pose.

Reports the position in the local NED frame and the attitude quaternion of
R_B->W, each with white noise, optionally the NED velocity.  The arena's frame
is assumed aligned with the local NED frame (a real setup must rotate its
ENU/"Y-up" frame into NED before sending VISION_POSITION_ESTIMATE or ODOMETRY).

Attitude noise is a small body-frame rotation: q_meas = q_true (x) Exp(n),
n ~ N(0, sigma^2 I3).  Rate and latency are the sensor suite's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from dscquad.conventions import euler_to_quaternion
from dscquad.conventions import quat_mul as _quat_mul
from dscquad.parameters import check, param
from dscquad.sensor_types import VisionPose
from dscquad.types import VehicleState
from sitl.random_stream import NormalStream, check_seed


@dataclass(frozen=True)
class MocapParams:
    """A motion-capture system; defaults and their sources: docs/sensors.md."""

    rate_hz: float = param("Hz", 0.0, 500.0, "pose rate", 100.0, lo_open=True)
    latency_s: float = param("s", 0.0, 1.0, "delay from the time of validity to delivery", 0.01)
    position_noise_sd_m: float = param("m", 0.0, 1.0, "white noise on each position axis", 0.001)
    attitude_noise_sd_rad: float = param("rad", 0.0, 1.0, "white noise on each attitude axis (body)", 0.005)
    provides_velocity: bool = False
    """True: also report the NED velocity (as ODOMETRY), with ``velocity_noise_sd_m_s``."""
    velocity_noise_sd_m_s: float = param("m/s", 0.0, 10.0, "white noise on each velocity axis", 0.01)
    seed: int = 3

    def __post_init__(self) -> None:
        check(self)
        check_seed(self.seed, "seed")

    def ideal(self) -> MocapParams:
        """This system with no noise (rate and latency kept)."""
        return replace(self, position_noise_sd_m=0.0, attitude_noise_sd_rad=0.0, velocity_noise_sd_m_s=0.0)



def _quat_exp(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


class MocapModel:
    """Turns the true state at a pose's time of validity into a :class:`VisionPose`."""

    def __init__(self, params: MocapParams) -> None:
        self.params = params
        self.period_s = 1.0 / params.rate_hz
        self._noise = NormalStream(params.seed, 9)

    def sample(self, truth: VehicleState) -> VisionPose:
        p = self.params
        n = self._noise.next()
        sp, sa, sv = p.position_noise_sd_m, p.attitude_noise_sd_rad, p.velocity_noise_sd_m_s
        q = euler_to_quaternion(truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
        if sa > 0.0:
            q = _quat_mul(q, _quat_exp(sa * n[3], sa * n[4], sa * n[5]))
        if q[0] < 0.0:  # the same rotation, scalar part made non-negative
            q = (-q[0], -q[1], -q[2], -q[3])
        velocity = None
        if p.provides_velocity:
            velocity = (truth.v_north_m_s + sv * n[6], truth.v_east_m_s + sv * n[7], truth.v_down_m_s + sv * n[8])
        return VisionPose(
            truth.time_us,
            truth.north_m + sp * n[0],
            truth.east_m + sp * n[1],
            truth.down_m + sp * n[2],
            q[0],
            q[1],
            q[2],
            q[3],
            p.position_noise_sd_m,
            p.attitude_noise_sd_rad,
            velocity,
        )

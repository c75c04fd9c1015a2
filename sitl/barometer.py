"""A barometer: static pressure and temperature from the ISA, with noise, offset and drift.

The true altitude AMSL (``origin.alt_amsl_m - down_m``) gives the pressure of
the International Standard Atmosphere's troposphere; the sensor adds white
noise, a fixed offset and a drift (a constant rate plus a random walk), as
PX4's barometer simulators (Gazebo ``gazebo_barometer_plugin``, SIH
``SensorBaroSim``) do.  The sample also carries the pressure altitude that the
*measured* pressure gives, which is what an estimator fuses.

>>> round(isa_pressure_pa(0.0), 6), round(isa_altitude_m(isa_pressure_pa(488.0)), 9)
(101325.0, 488.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from dscquad.parameters import check, param
from dscquad.sensor_types import BaroSample
from sitl.random_stream import NormalStream, check_seed

#: ISA sea-level pressure (Pa), temperature (K), lapse rate (K/m); g0 (m/s^2), R of dry air (J/(kg K)).
P0_PA, T0_K, LAPSE_K_M, G0_M_S2, R_AIR = 101325.0, 288.15, 0.0065, 9.80665, 287.05287
_EXPONENT = G0_M_S2 / (R_AIR * LAPSE_K_M)  # 5.2559


def isa_pressure_pa(altitude_amsl_m: float) -> float:
    """ISA troposphere: p = p0 (1 - L h / T0)^(g0 / (R L))."""
    pressure_pa: float = P0_PA * (1.0 - LAPSE_K_M * altitude_amsl_m / T0_K) ** _EXPONENT
    return pressure_pa


def isa_altitude_m(pressure_pa: float) -> float:
    """The inverse of :func:`isa_pressure_pa`: the pressure altitude."""
    altitude_m: float = T0_K / LAPSE_K_M * (1.0 - (pressure_pa / P0_PA) ** (1.0 / _EXPONENT))
    return altitude_m


def isa_temperature_c(altitude_amsl_m: float) -> float:
    return T0_K - LAPSE_K_M * altitude_amsl_m - 273.15


@dataclass(frozen=True)
class BaroParams:
    """Pressure errors; defaults and their sources: docs/sensors.md."""

    rate_hz: float = param("Hz", 0.0, 500.0, "sample rate", 50.0, lo_open=True)
    pressure_noise_sd_pa: float = param("Pa", 0.0, 1000.0, "white noise on the pressure", 1.0)
    offset_pa: float = param("Pa", -1e4, 1e4, "fixed pressure offset", 0.0)
    drift_rate_pa_s: float = param("Pa/s", -100.0, 100.0, "constant pressure drift rate", 0.0)
    drift_random_walk_pa_rt_s: float = param("Pa/sqrt(s)", 0.0, 100.0, "random-walk density of the drift", 0.0)
    temperature_offset_c: float = param("degC", -100.0, 100.0, "offset of the reported temperature from ISA", 0.0)
    seed: int = 4

    def __post_init__(self) -> None:
        check(self)
        check_seed(self.seed, "seed")

    def ideal(self) -> BaroParams:
        return replace(
            self, pressure_noise_sd_pa=0.0, offset_pa=0.0, drift_rate_pa_s=0.0, drift_random_walk_pa_rt_s=0.0
        )


class BarometerModel:
    """Turns the true altitude AMSL into a :class:`BaroSample`; one call per sample period."""

    def __init__(self, params: BaroParams) -> None:
        self.params = params
        self.period_s = 1.0 / params.rate_hz
        self._noise = NormalStream(params.seed, 2)
        self._walk_pa = 0.0
        self._walk_sd = params.drift_random_walk_pa_rt_s * math.sqrt(self.period_s)
        self._start_us: int | None = None

    def pressure_error_pa(self, time_us: int) -> float:
        """The slow part of the error (offset + drift) at ``time_us``, without the white noise."""
        start = self._start_us if self._start_us is not None else time_us
        return self.params.offset_pa + self.params.drift_rate_pa_s * (time_us - start) * 1e-6 + self._walk_pa

    def sample(self, time_us: int, altitude_amsl_m: float) -> BaroSample:
        if self._start_us is None:
            self._start_us = time_us
        p = self.params
        n = self._noise.next()
        self._walk_pa += self._walk_sd * n[1]
        pressure = isa_pressure_pa(altitude_amsl_m) + self.pressure_error_pa(time_us) + p.pressure_noise_sd_pa * n[0]
        return BaroSample(
            time_us,
            pressure,
            isa_temperature_c(altitude_amsl_m) + p.temperature_offset_c,
            isa_altitude_m(pressure),
        )

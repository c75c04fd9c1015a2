"""The flight battery: a LiPo pack under the load the motors draw (not in the paper; off unless ``[battery]``).

A simple pack, as PX4 models one (``battery_status``: linear open-circuit voltage
between empty and charged, a series internal resistance):

* **state of charge** by coulomb counting: ``q <- q - I dt``, remaining
  ``= 1 - discharged / capacity`` (clamped at 0);
* **open-circuit voltage** per cell, linear in the remaining fraction between
  ``BAT1_V_EMPTY`` and ``BAT1_V_CHARGED``: ``V_oc = n (V_e + r (V_c - V_e))``;
* **sag**: the terminal voltage ``V = V_oc - I R``, R = n x the per-cell
  ``BAT1_R_INTERNAL``.

**The load.**  Each rotor's thrust is the model's ``T_i = k_f w_i^2`` (eq. 1); the
shaft power that holds it is momentum theory's ideal induced power over a
figure of merit, ``P_i = T_i^1.5 / (FM sqrt(2 rho A))``, A = pi r^2 the disc, and
the pack delivers ``P = sum P_i / eta + V I_avionics`` (eta: motor and ESC
efficiency).  The current follows from ``P = V I = (V_oc - I R) I``:
``I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R)`` (the smaller root; beyond the
pack's maximum power ``V_oc^2 / 4R`` the current is that of the maximum).  Why
not the paper's yaw-drag coefficient (``P = k_m w^3``): its k_m (1e-6 N m s^2,
a tenth of k_f in metres) describes the yaw dynamics, not a propeller, and
would put a 2 kg hover at 1.4 kW where momentum theory with a 10-inch rotor
gives 0.25 kW, the order a 2 kg quadrotor draws (docs/battery.md).

>>> b = Battery(BatteryParams(enabled=True), k_f_n_s2=1e-5)
>>> round(b.current_a, 2), round(b.voltage_v, 2), b.remaining  # on, before a step: the avionics' draw
(0.5, 16.19, 1.0)
>>> b.step((700.0,) * 4, 0.002); round(b.current_a, 1), round(b.voltage_v, 2)
(15.4, 15.89)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from dscquad.parameters import ParamError, check, param
from dscquad.sensor_types import BatteryReading

#: How often the autopilot hears the pack's reading, s (chosen: 10 Hz, a power module's rate; the simulator
#: process sends BATTERY_STATUS this often, the in-process loop hands the reading over as often).
BATTERY_PERIOD_S = 0.1


@dataclass(frozen=True)
class BatteryParams:
    """A scenario's ``[battery]``; pack defaults are PX4's ``BAT1_*`` where PX4 has one (docs/battery.md)."""

    enabled: bool = False
    n_cells: int = param("cells", 1, 14, "cells in series (BAT1_N_CELLS)", 4)
    capacity_mah: float = param("mAh", 1.0, 1e6, "capacity (BAT1_CAPACITY; PX4's default -1 is unknown)", 5000.0)
    v_charged_v: float = param("V", 3.0, 4.35, "cell voltage when full (BAT1_V_CHARGED)", 4.05)
    v_empty_v: float = param("V", 2.5, 4.0, "cell voltage when empty (BAT1_V_EMPTY)", 3.6)
    r_internal_ohm: float = param("ohm", 0.0, 0.5, "internal resistance per cell (BAT1_R_INTERNAL)", 0.005)
    initial_remaining: float = param("1", 0.0, 1.0, "state of charge at start (chosen: full)", 1.0)
    rotor_radius_m: float = param("m", 0.01, 2.0, "propeller radius for the load (10-inch, as the x500)", 0.127)
    figure_of_merit: float = param("1", 0.1, 1.0, "rotor figure of merit (chosen: a small rotor's 0.65)", 0.65)
    efficiency: float = param("1", 0.1, 1.0, "motor and ESC efficiency (chosen)", 0.8)
    air_density_kg_m3: float = param("kg/m^3", 0.1, 2.0, "air density (ISA sea level)", 1.225)
    avionics_current_a: float = param("A", 0.0, 20.0, "current besides the motors (chosen)", 0.5)

    def __post_init__(self) -> None:
        check(self)
        if not isinstance(self.enabled, bool):
            raise ParamError(f"enabled = {self.enabled!r}: expected true or false")
        if self.v_empty_v >= self.v_charged_v:
            raise ParamError(f"v_empty_v = {self.v_empty_v} must be below v_charged_v = {self.v_charged_v}")


class Battery:
    """The pack, stepped with the rotor speeds held over each simulation step."""

    def __init__(self, params: BatteryParams, k_f_n_s2: float) -> None:
        self.params = params
        p = params
        self._k_f = k_f_n_s2
        self._r_ohm = p.n_cells * p.r_internal_ohm
        self._rotor = 1.0 / (p.figure_of_merit * math.sqrt(2.0 * p.air_density_kg_m3 * math.pi * p.rotor_radius_m**2))
        self.discharged_mah = (1.0 - p.initial_remaining) * p.capacity_mah
        # Powered on, before any step: the avionics already draw their current (a power module reads it at boot;
        # a first reading of 0 A before the first step was what a ground station saw of a disarmed vehicle).
        self.current_a = p.avionics_current_a
        self.voltage_v = max(0.0, self.open_circuit_v - self.current_a * self._r_ohm)

    @property
    def remaining(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, 1.0 - self.discharged_mah / self.params.capacity_mah)

    @property
    def open_circuit_v(self) -> float:
        p = self.params
        return p.n_cells * (p.v_empty_v + self.remaining * (p.v_charged_v - p.v_empty_v))

    def power_w(self, rotor_speeds_rad_s: Sequence[float]) -> float:
        """Electrical power the motors draw at these speeds (momentum theory over FM and eta), W."""
        shaft = 0.0
        for w in rotor_speeds_rad_s:
            thrust = self._k_f * w * w
            shaft += thrust * math.sqrt(thrust) * self._rotor
        return shaft / self.params.efficiency

    def step(self, rotor_speeds_rad_s: Sequence[float], dt_s: float) -> None:
        """Draw the motors' power (and the avionics') over ``dt_s``: current, sag, charge."""
        v_oc = self.open_circuit_v
        p_motors = self.power_w(rotor_speeds_rad_s)
        r = self._r_ohm
        if r > 0.0:
            disc = v_oc * v_oc - 4.0 * r * p_motors
            i_motors = (v_oc - math.sqrt(disc)) / (2.0 * r) if disc > 0.0 else v_oc / (2.0 * r)
        else:
            i_motors = p_motors / v_oc if v_oc > 0.0 else 0.0
        self.current_a = i_motors + self.params.avionics_current_a
        self.voltage_v = max(0.0, v_oc - self.current_a * r)
        self.discharged_mah += self.current_a * dt_s / 3.6

    def reading(self, time_us: int) -> BatteryReading:
        """What the autopilot's power module measures now."""
        return BatteryReading(time_us, self.voltage_v, self.current_a, self.discharged_mah, self.remaining)

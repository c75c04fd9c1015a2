"""The per-step log's columns, shared by the in-process runner and both processes.

Truth columns are written by the simulator side, control columns by the
autopilot side; a run's timeseries.csv is the two joined on ``t``.
"""

from __future__ import annotations

from typing import Any

from dscquad.sensor_types import BatteryReading
from dscquad.types import VehicleState

#: Columns of the truth log (SITL side), after t.
TRUTH_COLUMNS = (
    "x",
    "y",
    "z",
    "phi",
    "theta",
    "psi",
    "vx",
    "vy",
    "vz",
    "p",
    "q",
    "r",
    "clipped",
    "u1_applied",
    "u2_applied",
    "u3_applied",
    "u4_applied",
)
#: Columns of the controller log (autopilot side), after t.
CONTROL_COLUMNS = (
    "x_d",
    "y_d",
    "z_d",
    "psi_d",
    "u1",
    "u2",
    "u3",
    "u4",
    "theta_bar",
    "phi_bar",
    "theta_d",
    "phi_d",
    "omega1",
    "omega2",
    "omega3",
    "omega4",
    "alloc_clipped",
)
COLUMNS = ("t", *TRUTH_COLUMNS, *CONTROL_COLUMNS)
#: Columns a sensor-level run's controller log adds after the control columns: the estimate the
#: controller flew on (the truth stays in the truth columns), and the estimator's aiding flag.
ESTIMATE_COLUMNS = (
    "x_est",
    "y_est",
    "z_est",
    "phi_est",
    "theta_est",
    "psi_est",
    "vx_est",
    "vy_est",
    "vz_est",
    "p_est",
    "q_est",
    "r_est",
    "aiding_lost",
)
#: A sensor-level run's columns: the state-level ones, then the estimate (state-level outputs are unchanged).
HIL_COLUMNS = (*COLUMNS, *ESTIMATE_COLUMNS)
#: Columns a run with a flight battery (``[battery]`` enabled, docs/battery.md) adds last, from the
#: simulator side: the pack after each step's draw (terminal voltage, current, state of charge, charge
#: drawn). The ULog's battery_status reads them (missions/ulog/flight_log.py). Without a battery, none.
BATTERY_COLUMNS = ("battery_voltage_v", "battery_current_a", "battery_remaining", "battery_discharged_mah")
UNITS = {
    "t": "s",
    "x": "m",
    "y": "m",
    "z": "m",
    "phi": "rad",
    "theta": "rad",
    "psi": "rad",
    "vx": "m/s",
    "vy": "m/s",
    "vz": "m/s",
    "p": "rad/s",
    "q": "rad/s",
    "r": "rad/s",
    "clipped": "1",
    "u1_applied": "N",
    "u2_applied": "N",
    "u3_applied": "N",
    "u4_applied": "N m",
    "alloc_clipped": "1",
    "x_d": "m",
    "y_d": "m",
    "z_d": "m",
    "psi_d": "rad",
    "u1": "N",
    "u2": "N",
    "u3": "N",
    "u4": "N m",
    "theta_bar": "rad",
    "phi_bar": "rad",
    "theta_d": "rad",
    "phi_d": "rad",
    "omega1": "rad/s",
    "omega2": "rad/s",
    "omega3": "rad/s",
    "omega4": "rad/s",
    "x_est": "m",
    "y_est": "m",
    "z_est": "m",
    "phi_est": "rad",
    "theta_est": "rad",
    "psi_est": "rad",
    "vx_est": "m/s",
    "vy_est": "m/s",
    "vz_est": "m/s",
    "p_est": "rad/s",
    "q_est": "rad/s",
    "r_est": "rad/s",
    "aiding_lost": "1",
    "battery_voltage_v": "V",
    "battery_current_a": "A",
    "battery_remaining": "1",
    "battery_discharged_mah": "mAh",
}


def table_columns(hil: bool, battery: bool) -> tuple[str, ...]:
    """A run's columns: ``COLUMNS`` or, at sensor level, ``HIL_COLUMNS``; then ``BATTERY_COLUMNS`` with a pack."""
    return (*(HIL_COLUMNS if hil else COLUMNS), *(BATTERY_COLUMNS if battery else ()))


def truth_row(time_us: int, truth: VehicleState, inputs: Any) -> tuple[float, ...]:
    """The true state at the start of a step and what the motors applied over it.

    ``clipped``: the plant's motors saturated a commanded speed (sitl.model.read_motors);
    ``u*_applied``: eq. 1 of the speeds the motors actually ran at.
    """
    return (
        time_us * 1e-6,
        *truth[1:],
        1.0 if inputs.clipped else 0.0,
        inputs.u1_n,
        inputs.u2_n,
        inputs.u3_n,
        inputs.u4_nm,
    )


def control_row(ref: Any, out: Any) -> tuple[float, ...]:
    """The reference, the cascade's demanded U (eq. 5, 12) and signals, and the command.

    ``alloc_clipped``: the allocation (eq. 1 inverted) had to clip a motor speed
    to the limits of the controller's nominal model, i.e. the demanded U was
    not feasible.
    """
    c = out.command
    return (
        ref.north_m,
        ref.east_m,
        ref.down_m,
        ref.yaw_rad,
        out.u1_n,
        out.u2_n,
        out.u3_n,
        out.u4_nm,
        out.theta_bar_rad,
        out.phi_bar_rad,
        out.theta_d_rad,
        out.phi_d_rad,
        c.omega_1_rad_s,
        c.omega_2_rad_s,
        c.omega_3_rad_s,
        c.omega_4_rad_s,
        1.0 if out.allocation_clipped else 0.0,
    )


def estimate_row(estimate: VehicleState, aiding_lost: bool) -> tuple[float, ...]:
    """The estimate the controller flew on at a step, and whether position aiding was lost (1) then."""
    return (*estimate[1:], 1.0 if aiding_lost else 0.0)


def battery_row(pack: BatteryReading) -> tuple[float, float, float, float]:
    """The pack's columns (``BATTERY_COLUMNS``) of a reading."""
    return (pack.voltage_v, pack.current_a, pack.remaining, pack.discharged_mah)

"""What every controller is: a pure object from (state, reference) to a motor command.

A controller is a plain object with no I/O and no wall clock (time is the
``time_us`` of the state it is given).  The vehicle, the in-process runner and
the autopilot process fly any object that satisfies :class:`Controller`.  The
paper's SMC/DSC cascade (:mod:`autopilot.control.dsc`) is one implementation.

Every controller here demands the four inputs U of eq. 1 and turns them into
motor speeds with :func:`allocate` (eq. 1 inverted against its *nominal*
model), so that every controller reports the same signals to the log:

* ``u1_n .. u4_nm``: the demanded U (eq. 1's rows);
* ``theta_d_rad``, ``phi_d_rad``: the attitude setpoint its attitude loop tracks;
* ``theta_bar_rad``, ``phi_bar_rad``: what its horizontal loop asked for before
  any filtering (for the DSC cascade, eq. 8's synthetic controls);
* ``signals``: further named signals, one value per name in ``signal_names``.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple, Protocol, runtime_checkable

from autopilot.control.allocation import Allocation
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState


class ControlOutput(NamedTuple):
    """The command and the cascade's internal signals of one step."""

    command: MotorCommand
    u1_n: float
    u2_n: float
    u3_n: float
    u4_nm: float
    theta_bar_rad: float
    phi_bar_rad: float
    theta_d_rad: float
    phi_d_rad: float
    allocation_clipped: bool
    signals: tuple[float, ...] = ()
    """One value per name of the controller's ``signal_names``."""


@runtime_checkable
class Controller(Protocol):
    """The interface a controller meets (see docs/controllers.md)."""

    kind: ClassVar[str]
    """A short name for logs and reports ("dsc", "pid"...)."""
    Gains: ClassVar[type[Any]]
    """Its gains type: a frozen dataclass of checked parameters."""
    signal_names: ClassVar[tuple[str, ...]]
    model: QuadrotorParams
    gains: Any

    def reset(self) -> None:
        """Back to the state at construction (filters, integrators, previous step)."""

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        """One control step for ``state`` (measured or estimated) and ``ref``."""
        ...

    def set_gains(self, gains: Any) -> None:
        """New gains (a frozen dataclass of the controller's own type); take effect on the next step."""

    def set_model(self, model: QuadrotorParams) -> None:
        """A new nominal model; takes effect on the next step."""


def allocate(
    model: QuadrotorParams, u1_n: float, u2_n: float, u3_n: float, u4_nm: float
) -> tuple[tuple[float, float, float, float], bool]:
    """Invert eq. 1: motor speeds (rad/s) that give U, clipped to the motor limits.

    The speeds are in the model's airframe's motor order (``model.airframe``, dscquad/airframe.py):
    every controller and the simulator share this one allocation, :class:`autopilot.control.allocation.Allocation`
    (computed once per model: the last model's is kept, as a controller asks for the same one every step).

    Returns the four speeds and whether any was clipped.  Hover (U1 = m g, no
    torque) is the same speed on all four motors, sqrt(m g / (4 k_f)):

    >>> p = QuadrotorParams()
    >>> speeds, clipped = allocate(p, p.mass_kg * p.g_m_s2, 0.0, 0.0, 0.0)
    >>> [round(w, 3) for w in speeds], clipped
    ([700.357, 700.357, 700.357, 700.357], False)
    """
    global _LAST
    last = _LAST
    if last[0] is not model:
        last = _LAST = (model, Allocation.of(model))
    return last[1].speeds(u1_n, u2_n, u3_n, u4_nm)


_LAST: tuple[QuadrotorParams | None, Allocation] = (None, Allocation.of(QuadrotorParams()))
"""The model :func:`allocate` was last asked for and its allocation (one tuple: read and replaced at once)."""


def rotor_sum(model: QuadrotorParams, speeds: tuple[float, float, float, float]) -> float:
    """Omega of eq. 2's gyroscopic term for the model's airframe: the rotors' net speed about +z_B, rad/s.

    >>> rotor_sum(QuadrotorParams(), (1.0, 2.0, 3.0, 4.0))  # the paper's -w1 + w2 - w3 + w4
    2.0
    """
    w1, w2, w3, w4 = speeds
    if model.airframe.is_paper:
        return -w1 + w2 - w3 + w4
    return model.airframe.mix(0.0, 0.0, speeds).rotor_sum_rad_s


def applied_u(model: QuadrotorParams, speeds: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(U2, U3, U4) that the speeds give on the model's airframe (eq. 1), for a controller's saturation logic."""
    kf, km = model.k_f_n_s2, model.k_m_nm_s2
    if model.airframe.is_paper:
        s1, s2, s3, s4 = (w * w for w in speeds)
        return kf * (s2 - s4), kf * (s1 - s3), km * (s1 - s2 + s3 - s4)
    m = model.airframe.mix(kf, km, speeds)
    return m.u2_n, m.u3_n, m.u4_nm

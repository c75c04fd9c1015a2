"""The controller's parameters: its gains (eq. 16) and its nominal model.

The nominal model is what the controller *believes* about the vehicle
(eq. 14); it is a separate object from the SITL's plant parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dscquad.params import check, param
from dscquad.vehicle_params import QuadrotorParams as NominalModel

__all__ = ["AxisGains", "ControllerGains", "NominalModel"]


@dataclass(frozen=True)
class AxisGains:
    """Sliding surface slope and smoothed-signum gains of one axis (eq. 3, 13)."""

    lam: float = param("1/s", 0.0, 1e4, "sliding surface slope lambda (eq. 3)", lo_open=True)
    eta1: float = param("per axis, see docs", 0.0, 1e5, "logistic robustness gain eta_1 (eq. 13)")
    eta2: float = param("1/s", 0.0, 1e5, "linear robustness gain eta_2 (eq. 13)")
    c: float = param("per axis, see docs", 0.0, 1e5, "logistic slope c (eq. 13)", lo_open=True)

    def __post_init__(self) -> None:
        check(self)


def _axis(lam: float, eta1: float, eta2: float, c: float) -> AxisGains:
    return AxisGains(lam=lam, eta1=eta1, eta2=eta2, c=c)


@dataclass(frozen=True)
class ControllerGains:
    """Eq. 16 as printed, plus the tilt limit the paper does not need (docs/model.md)."""

    x: AxisGains = field(default_factory=lambda: _axis(2.0, 3.0, 1.0, 5.0))
    y: AxisGains = field(default_factory=lambda: _axis(2.0, 3.0, 1.0, 5.0))
    z: AxisGains = field(default_factory=lambda: _axis(3.0, 4.0, 5.0, 50.0))
    roll: AxisGains = field(default_factory=lambda: _axis(50.0, 20.0, 50.0, 80.0))
    pitch: AxisGains = field(default_factory=lambda: _axis(50.0, 20.0, 50.0, 80.0))
    yaw: AxisGains = field(default_factory=lambda: _axis(10.0, 10.0, 10.0, 10.0))
    tau_theta_s: float = param("s", 0.0, 10.0, "DSC filter time constant tau_theta (eq. 9)", 0.1, lo_open=True)
    tau_phi_s: float = param("s", 0.0, 10.0, "DSC filter time constant tau_phi (eq. 9)", 0.1, lo_open=True)
    max_tilt_rad: float = param(
        "rad",
        0.0,
        1.4,
        "limit on the synthetic controls |theta_bar|, |phi_bar| (docs/model.md)",
        math.radians(35.0),
        lo_open=True,
    )

    def __post_init__(self) -> None:
        check(self)

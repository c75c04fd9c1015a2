"""The PID's margin-based tuning (docs/controllers.md, "Tuning by margins").

    python docs/tune_pid_margins.py           # prints the loop margins and the chosen scales

Numpy only (the loops evaluated on a frequency grid; a margins tool can cross-check).

Method.  Each loop of the cascade is linearised about hover, per axis, and broken at its own input
with every inner loop closed (docs/controllers.md writes the models out):

* rate (roll = pitch, yaw): plant M(s) e^{-s dt/2} / s (motor lag M = 1/(tau_m s + 1) on the torque,
  the zero-order hold's half-step delay e^{-s dt/2}), P and I on the gyro through PX4's
  2nd-order Butterworth (IMU_GYRO_CUTOFF 40 Hz), D on the raw rate's derivative through the
  Butterworth at IMU_DGYRO_CUTOFF 30 Hz;
* attitude: P on the angle, around the closed rate loop and an integrator;
* horizontal velocity: a = g theta around the closed attitude loop, PID with D on the velocity
  derivative low-passed at MPC_VELD_LP;  vertical velocity: a = thrust / m through M and the delay;
* position: P around the closed velocity loop.

Starting from PX4's defaults on this airframe (``px4_defaults``) with PX4's filter cut-offs, the loops
are tuned from the inside out, each by one factor k (P gains x k, I gains x k^2, D kept): the largest
k on the grid 0.5, 0.55, ... 6 for which that loop has at least 45 deg of phase margin and 6 dB of
gain margin, and crosses over at no more than 0.4 of its inner loop's crossover (SEPARATION), on
both plants, the ideal (tau_m = 0) and the realistic (tau_m = 25 ms, the slower of the realism
ladder's 12.5 / 25 ms motor time constants).  The rate loops share one k_rate (roll, pitch and
yaw), the attitude loops one k_att, and so on: PX4's ratios *within* a loop are kept, its ratios
*between* loops are not.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autopilot.control.pid import PidGains  # noqa: E402
from autopilot.control.pid_tuning import px4_defaults  # noqa: E402

DT_S = 0.002
PLANTS = {"ideal": 0.0, "realistic": 0.025}
PM_MIN_DEG, GM_MIN_DB = 45.0, 6.0
GRID = np.round(np.arange(0.5, 6.0001, 0.05), 2)
#: Frequencies the loops are evaluated at (rad/s): far below the slowest and past the Nyquist frequency.
W = np.logspace(-2, math.log10(math.pi / DT_S), 6000)
S = 1j * W


def _butter2(cutoff_hz: float) -> np.ndarray:
    if cutoff_hz <= 0.0:
        return np.ones_like(S)
    w = 2.0 * math.pi * cutoff_hz
    return w * w / (S * S + math.sqrt(2.0) * w * S + w * w)


def _lag(tau_s: float) -> np.ndarray:
    delay = np.exp(-S * DT_S / 2.0)  # the zero-order hold's half step (exact on the grid)
    return delay if tau_s <= 0.0 else delay / (tau_s * S + 1)


def loops(g: PidGains, tau_m_s: float) -> dict[str, np.ndarray]:
    """The open loops' frequency responses on W, each broken at its input with the inner loops closed."""
    act = _lag(tau_m_s)
    gyro, dgyro = _butter2(g.gyro_cutoff_hz), _butter2(g.rate_deriv_lp_hz)
    if not g.dgyro_butterworth:
        dgyro = 1 / (S / (2 * math.pi * g.rate_deriv_lp_hz) + 1)
    veld = 1 / (S / (2 * math.pi * g.vel_deriv_lp_hz) + 1)
    out: dict[str, np.ndarray] = {}
    closed: dict[str, np.ndarray] = {}
    for axis, kp, ki, kd, katt in (
        ("roll", g.rate_roll_p, g.rate_roll_i, g.rate_roll_d, g.att_roll_p),
        ("yaw", g.rate_yaw_p, g.rate_yaw_i, g.rate_yaw_d, g.att_yaw_p),
    ):
        plant = act / S
        pi = kp + ki / S
        l_rate = plant * (pi * gyro + kd * S * dgyro)
        t_rate = plant * pi / (1 + l_rate)
        l_att = katt * t_rate / S
        out[f"{axis} rate"], out[f"{axis} attitude"] = l_rate, l_att
        closed[axis] = l_att / (1 + l_att)
    t_att = closed["roll"]
    l_vxy = t_att / S * (g.vel_xy_p + g.vel_xy_i / S + g.vel_xy_d * S * veld)
    t_vxy = t_att / S * (g.vel_xy_p + g.vel_xy_i / S) / (1 + l_vxy)
    out["horizontal velocity"], out["horizontal position"] = l_vxy, g.pos_xy_p * t_vxy / S
    l_vz = act / S * (g.vel_z_p + g.vel_z_i / S + g.vel_z_d * S * veld)
    t_vz = act / S * (g.vel_z_p + g.vel_z_i / S) / (1 + l_vz)
    out["vertical velocity"], out["vertical position"] = l_vz, g.pos_z_p * t_vz / S
    return out


def margins(loop: np.ndarray) -> tuple[float, float]:
    """(phase margin deg, gain margin dB): the worst over every gain crossover (|L| = 1) and every phase
    crossover (phase = -180 deg mod 360) on W; a margin with no crossover is inf."""
    mag = np.abs(loop)
    ph = np.degrees(np.unwrap(np.angle(loop)))
    pm = gm = math.inf
    for i in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
        x = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        phase = ph[i] + x * (ph[i + 1] - ph[i])
        pm = min(pm, (phase + 180.0) % 360.0 if (phase + 180.0) % 360.0 <= 180.0 else (phase + 180.0) % 360.0 - 360.0)
    shifted = (ph + 180.0) / 360.0
    for i in np.nonzero(np.diff(np.floor(shifted)))[0]:
        gm = min(gm, -20.0 * math.log10(0.5 * (mag[i] + mag[i + 1])))
    return float(pm), float(gm)


#: Each loop's inner loop, for the separation rule.
INNER = {
    "roll attitude": "roll rate",
    "yaw attitude": "yaw rate",
    "horizontal velocity": "roll attitude",
    "horizontal position": "horizontal velocity",
    "vertical position": "vertical velocity",
}
#: An outer loop crosses over at most this fraction of its inner loop's crossover (the cascade rule of thumb
#: asks the inner loop 3 to 5 times faster, e.g. Astrom & Hagglund, Advanced PID Control, 2006): the largest
#: of 1/2, 2/5, 1/3 for which the 1 m step's overshoot (tilt-limited, so not in the linear margins) stays
#: within the first tuning's 11 cm: 1/2 overshoots 45 cm, 2/5 4.1 cm (docs/controllers.md).
SEPARATION = 0.4


def crossover(loop: np.ndarray) -> float:
    """The lowest frequency (rad/s) at which |L| falls through 1."""
    return float(W[int(np.argmax(np.abs(loop) < 1.0))])


def _ok(g: PidGains, names: tuple[str, ...]) -> bool:
    for tau in PLANTS.values():
        ls = loops(g, tau)
        for n in names:
            pm, gm = margins(ls[n])
            if not (pm >= PM_MIN_DEG and gm >= GM_MIN_DB):
                return False
            if n in INNER and crossover(ls[n]) > SEPARATION * crossover(ls[INNER[n]]):
                return False
    return True


def _scaled(g: PidGains, stage: str, k: float) -> PidGains:
    r = dataclasses.replace
    b = BASE
    if stage == "rate":
        return r(
            g, rate_roll_p=b.rate_roll_p * k, rate_roll_i=b.rate_roll_i * k * k, rate_pitch_p=b.rate_pitch_p * k,
            rate_pitch_i=b.rate_pitch_i * k * k, rate_yaw_p=b.rate_yaw_p * k, rate_yaw_i=b.rate_yaw_i * k * k,
        )  # fmt: skip
    if stage == "attitude":
        return r(g, att_roll_p=b.att_roll_p * k, att_pitch_p=b.att_pitch_p * k, att_yaw_p=b.att_yaw_p * k)
    if stage == "velocity":
        return r(
            g, vel_xy_p=b.vel_xy_p * k, vel_xy_i=b.vel_xy_i * k * k, vel_z_p=b.vel_z_p * k, vel_z_i=b.vel_z_i * k * k
        )
    return r(g, pos_xy_p=b.pos_xy_p * k, pos_z_p=b.pos_z_p * k)


#: PX4's defaults on this airframe with PX4's filters: gyro 40 Hz, D term 30 Hz (2nd-order), MPC_VELD_LP 5 Hz.
BASE = dataclasses.replace(px4_defaults(), gyro_cutoff_hz=40.0, rate_deriv_lp_hz=30.0, dgyro_butterworth=True)
STAGES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("rate", ("roll rate", "yaw rate")),
    ("attitude", ("roll attitude", "yaw attitude")),
    ("velocity", ("horizontal velocity", "vertical velocity")),
    ("position", ("horizontal position", "vertical position")),
)


def tune() -> tuple[PidGains, dict[str, float]]:
    """Inside out: each stage's largest k on GRID whose loops keep the margins on both plants."""
    g, ks = BASE, {}
    for stage, names in STAGES:
        best = None
        for k in GRID:
            cand = _scaled(g, stage, float(k))
            if _ok(cand, names):
                best = (float(k), cand)
        if best is None:
            raise SystemExit(f"no k on the grid keeps {PM_MIN_DEG} deg / {GM_MIN_DB} dB on the {stage} loops")
        ks[stage], g = best
    return g, ks


def report(g: PidGains, title: str) -> None:
    print(title)
    for plant, tau in PLANTS.items():
        for name, loop in loops(g, tau).items():
            pm, gm = margins(loop)
            print(f"  {plant:9s} {name:20s} phase margin {pm:7.1f} deg, gain margin {gm:6.1f} dB")


def main() -> None:
    report(PidGains(), "current default gains")
    g, ks = tune()
    print("scales:", ks)
    report(g, "tuned by margins")
    for f in dataclasses.fields(PidGains):
        a, b = getattr(BASE, f.name), getattr(g, f.name)
        if a != b:
            print(f"  {f.name} = {b:.6g}")


if __name__ == "__main__":
    main()

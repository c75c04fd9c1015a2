"""N plants stepped together: the batch twin of :class:`sitl.simulator.Simulator`.

The scalar simulator pays Python's per-operation cost for every vehicle.  Here
each quantity is one numpy array over the N vehicles (the state is (12, N), in
eq. 2's order), so that cost is paid once per step for all of them.  What may
differ per vehicle: the plant, the initial state, the wind and the sensor
noise.  What the batch shares: the step dt and the clock.

One step is the pipeline of :mod:`sitl.model`, with the same names::

    read_motors -> forces_and_torques -> equations_of_motion (RK4) -> truth

and the arithmetic is the scalar code's, operation for operation, in the same
order, so the two give the same bits: sums and products are IEEE operations
that numpy rounds as Python does, and the sines and cosines come from
:mod:`dscquad.vecmath`, which gives ``math``'s bits.  Bit-for-bit agreement is
what makes a chaotic run (a tumbling vehicle, a filter at its stability edge)
come out the same on both paths.

The plant's constants are each vehicle's :class:`sitl.model.PlantConstants` (the scalar
model's own), stacked.  Eq. 1-2, the wind and the noise are written twice (tuples of
floats there, stacked rows of arrays here: one form for both would slow one of them);
tests/test_laws.py checks this twin against the scalar code bit for bit over random
plants, states, commands, winds and noise.

Sensors: :meth:`BatchSimulator.observe` adds the noise of :class:`sitl.sensors.Sensors`.
Each noisy vehicle has its own ``numpy.random.Generator`` seeded as ``Sensors``
seeds it, drawn ``randn(12)`` per step and scaled by the SDs as ``Sensors``
does, in blocks (a Generator's normal stream does not depend on the block size).
A vehicle without noise gets its truth back unchanged.

Failures are values.  :meth:`BatchSimulator.advance` returns, per vehicle, the
exception the scalar :meth:`sitl.simulator.Simulator.advance` would have raised
at this step: :class:`sitl.model.ModelDiverged` from the sanity check every
``Simulator.CHECK_EVERY`` steps (the scalar model's own bounds and messages),
or the ``ValueError`` that ``math.sin`` raises for an infinite angle inside the
RK4 stages.  The caller removes such vehicles with :meth:`BatchSimulator.keep`.

No ground plane: the batch is the paper's model in free air (the in-process
runner that sweeps use has none either).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from dscquad import vecmath
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, VehicleState
from sitl.model import ModelDiverged, PlantConstants, QuadrotorModel
from sitl.sensors import NoiseParams
from sitl.simulator import Simulator
from sitl.wind import WindParams

#: Steps of noise drawn at once per vehicle (memory: 2 x N x this x 12 floats).
NOISE_BLOCK = 64
_TRANSPOSE_TILE = 64
_QPP = [10, 9, 9]  # rows (q, p, p) of the state
_RRQ = [11, 11, 10]  # rows (r, r, q)

_WIND_NONE, _WIND_CONSTANT, _WIND_STEP, _WIND_GUST = 0, 1, 2, 3
_WIND_CODE = {"none": _WIND_NONE, "constant": _WIND_CONSTANT, "step": _WIND_STEP, "gust": _WIND_GUST}


class BatchMotorInputs(NamedTuple):
    """What the motors deliver over one step (eq. 1), per vehicle: the batch :class:`sitl.model.MotorInputs`."""

    u_n: np.ndarray
    """(4, N): U1 N, U2 N, U3 N, U4 N m."""
    rotor_sum_rad_s: np.ndarray
    """(N,): Omega = -w1 + w2 - w3 + w4."""
    clipped: np.ndarray
    """(N,) bool: a commanded speed was outside [omega_min, omega_max]."""


class BatchSimulator:
    """N plants + wind + sensors, stepped together; arrays are (N,) or (k, N) over the vehicles."""

    CHECK_EVERY = Simulator.CHECK_EVERY

    def __init__(
        self,
        plants: Sequence[QuadrotorParams],
        dt_s: float,
        initials: Sequence[VehicleState],
        winds: Sequence[WindParams],
        noises: Sequence[NoiseParams],
    ) -> None:
        n = len(plants)
        if not n or not all(len(s) == n for s in (initials, winds, noises)):
            raise ValueError("expected the same number (>= 1) of plants, initial states, winds and noises")
        if len({s.time_us for s in initials}) != 1:
            raise ValueError("expected every vehicle to start at the same time")
        if not (0.0 < dt_s <= 0.1):
            raise ValueError(f"dt_s = {dt_s!r}: expected a step in (0, 0.1] s")
        self.dt_s = dt_s
        self.dt_us = round(dt_s * 1e6)
        if abs(self.dt_us * 1e-6 - dt_s) > 1e-12:
            raise ValueError(f"dt_s = {dt_s!r}: expected a whole number of microseconds")
        self.n = n
        self.time_us = initials[0].time_us
        self.steps = 0
        self.plants = list(plants)
        if not all(p.airframe.is_paper for p in self.plants):
            raise ValueError("the batch plants fly the paper's '+' airframe only (missions.sweep.batch.batch_key)")
        self.winds = list(winds)
        self.x = np.array([s.values() for s in initials], dtype=float).T.copy()
        """(12, N): the true state now."""
        self.previous = self.x.copy()
        """(12, N): the true state at the start of the last step (what a runner logs for that step)."""
        self._spare = np.empty_like(self.x)
        self._trig = np.empty((6, n))
        self.clipped_steps = np.zeros(n, dtype=np.int64)

        # Plant constants: each vehicle's PlantConstants (QuadrotorModel's own), stacked.
        consts = [PlantConstants.of(q) for q in plants]

        def col(name: str) -> np.ndarray:
            return np.array([getattr(c, name) for c in consts], dtype=float)

        self.ct_m = col("ct_m")
        self.neg_ct_m = -self.ct_m
        self.inv_m = col("inv_m")
        self.g = col("g_m_s2")
        self.inertia = np.array([col("ix"), col("iy"), col("iz")])
        # Euler's term, rows (iy - iz, iz - ix, ix - iy), as QuadrotorModel._derivative takes the differences.
        self.euler = np.array(
            [[c.iy - c.iz for c in consts], [c.iz - c.ix for c in consts], [c.ix - c.iy for c in consts]]
        )
        self.cr = col("cr")
        self.arm = col("arm")
        self.rotor_inertia = col("rotor_inertia")
        self.kf = np.array([q.k_f_n_s2 for q in plants], dtype=float)
        self.km = np.array([q.k_m_nm_s2 for q in plants], dtype=float)
        self.omega_lo = np.array([q.omega_min_rad_s for q in plants], dtype=float)
        self.omega_hi = np.array([q.omega_max_rad_s for q in plants], dtype=float)

        # Wind (sitl.wind.WindParams.at, per vehicle).
        self.wind_code = np.array([_WIND_CODE[w.kind] for w in winds])
        self.wind_ned = np.array([[w.north_m_s, w.east_m_s, w.down_m_s] for w in winds], dtype=float).T.copy()
        self.wind_onset = np.array([w.onset_s for w in winds], dtype=float)
        self.wind_gust = np.array([w.gust_duration_s for w in winds], dtype=float)
        self._init_wind_masks()

        # Noise: one Generator per noisy vehicle, seeded as sitl.sensors.Sensors seeds it.  A block is drawn
        # vehicle by vehicle as (N, B, 12), scaled by the SDs and turned into (B, 12, N) for the steps.  A
        # vehicle without noise keeps -0.0 (times 1.0): x + -0.0 is x for every x (+0.0 would turn a -0.0
        # into +0.0), so its measurement is its truth, bit for bit.
        noisy = [nz.enabled and any(s > 0.0 for s in nz.sds()) for nz in noises]
        self._noisy = np.array(noisy, dtype=bool)
        self._rngs = [np.random.default_rng(nz.seed) if on else None for nz, on in zip(noises, noisy)]
        self._any_noise = any(noisy)
        self._sd = np.array([nz.sds() if on else (1.0,) * 12 for nz, on in zip(noises, noisy)]).reshape(n, 1, 12)
        self._alloc_noise()
        self._bi = NOISE_BLOCK
        self._meas = np.empty_like(self.x)

    def _alloc_noise(self) -> None:
        shape = (self.n, NOISE_BLOCK, 12) if self._any_noise else (0, NOISE_BLOCK, 12)
        self._draws = np.full(shape, -0.0)
        self._block = np.empty((NOISE_BLOCK, 12, shape[0]))

    # -- wind -------------------------------------------------------------------------------------------------------

    def _init_wind_masks(self) -> None:
        code = self.wind_code
        self._wind_constant = code == _WIND_CONSTANT
        self._wind_step = code == _WIND_STEP
        self._wind_gust_mask = code == _WIND_GUST
        self._any_step = bool(self._wind_step.any())
        self._any_gust = bool(self._wind_gust_mask.any())
        self._any_wind = bool((code != _WIND_NONE).any())

    def wind_at(self, time_s: float) -> np.ndarray | None:
        """(3, N) V_wind NED at ``time_s`` (as WindParams.at, per vehicle); None when no vehicle has wind then."""
        if not self._any_wind:
            return None
        on = self._wind_constant
        if self._any_step:
            on = on | (self._wind_step & (time_s >= self.wind_onset))
        if not self._any_gust:
            if not on.any():
                return None
            # The scalar returns the wind vector itself or (0.0, 0.0, 0.0): no multiply, and +0.0 when off.
            return np.where(on, self.wind_ned, 0.0)
        u = (time_s - self.wind_onset) / self.wind_gust
        gust = self._wind_gust_mask & (u >= 0.0) & (u <= 1.0)
        if not (on.any() or gust.any()):
            return None
        k = 0.5 * (1.0 - vecmath.cos(2.0 * np.pi * u))  # sitl.wind: 0.5 * (1 - cos(2 pi u))
        out = np.where(gust, k * self.wind_ned, 0.0)
        return np.where(on, self.wind_ned, out)

    # -- sensors ----------------------------------------------------------------------------------------------------

    def observe(self) -> np.ndarray:
        """(12, N) what the sensors report now: the truth plus each vehicle's noise (Sensors.measure)."""
        if not self._any_noise:
            return self.x
        if self._bi >= NOISE_BLOCK:
            self._refill()
        np.add(self.x, self._block[self._bi], out=self._meas)
        self._bi += 1
        return self._meas

    def _refill(self) -> None:
        draws = self._draws
        for j, rng in enumerate(self._rngs):
            if rng is not None:
                rng.standard_normal(out=draws[j])
        np.multiply(draws, self._sd, out=draws)  # Sensors: randn(12) * sds
        flat = draws.reshape(self.n, NOISE_BLOCK * 12)
        dest = self._block.reshape(NOISE_BLOCK * 12, self.n)
        for j in range(0, self.n, _TRANSPOSE_TILE):  # a tiled transpose: 6x faster than one strided copy
            np.copyto(dest[:, j : j + _TRANSPOSE_TILE], flat[j : j + _TRANSPOSE_TILE].T)
        self._bi = 0

    # -- the pipeline -----------------------------------------------------------------------------------------------

    def read_motors(self, speeds: np.ndarray) -> BatchMotorInputs:
        """(4, N) commanded speeds -> what the motors deliver (sitl.model.read_motors, per vehicle).

        Inside [omega_min, omega_max] a speed is applied as it is; outside it is clipped to the nearer limit
        and the step is flagged ``clipped``; zero or below stops the motor (not clipping); NaN stops it and
        counts as clipped.
        """
        lo, hi = self.omega_lo, self.omega_hi
        with np.errstate(invalid="ignore"):
            inside = (speeds >= lo) & (speeds <= hi)
        clipped = np.zeros(self.n, dtype=bool)
        w = speeds
        if not inside.all():
            nan = speeds != speeds
            stop = (speeds <= 0.0) | nan
            w = np.where(inside, speeds, np.where(stop, 0.0, np.where(speeds < lo, lo, hi)))
            clipped = (nan | ~(inside | stop)).any(axis=0)
        s = w * w
        s1, s2, s3, s4 = s
        kf, km = self.kf, self.km
        u = np.empty((4, self.n))
        u[0] = kf * (((s1 + s2) + s3) + s4)  # eq. 1, row 1
        u[1] = kf * (s2 - s4)  # eq. 1, row 2
        u[2] = kf * (s1 - s3)  # eq. 1, row 3
        u[3] = km * (((s1 - s2) + s3) - s4)  # eq. 1, row 4
        w1, w2, w3, w4 = w
        rotor = ((w2 - w1) - w3) + w4  # Omega = -w1 + w2 - w3 + w4 (Section III)
        return BatchMotorInputs(u, rotor, clipped)

    def forces_and_torques(self, inputs: BatchMotorInputs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(U1 (N,), body torques (3, N), rotor momentum h = I_r Omega (N,)), held over the step."""
        u = inputs.u_n
        torque = np.empty((3, self.n))
        np.multiply(u[1:3], self.arm, out=torque[0:2])  # eq. 2: [U2 l, U3 l, U4]
        torque[2] = u[3]
        return u[0], torque, self.rotor_inertia * inputs.rotor_sum_rad_s

    def _derivative(
        self,
        x: np.ndarray,
        a_thrust: np.ndarray,
        torque: np.ndarray,
        h: np.ndarray,
        wind: np.ndarray | None,
        out: np.ndarray,
    ) -> np.ndarray:
        """Eq. 2 as QuadrotorModel._derivative writes it, over all vehicles, into ``out`` (12, N).

        Products that share a factor are taken as one operation on stacked rows (the same products).
        """
        n = self.n
        trig = self._trig  # rows sin(phi, theta, psi), cos(phi, theta, psi)
        vecmath.sin(x[3:6], out=trig[0:3])
        vecmath.cos(x[3:6], out=trig[3:6])
        sf, st, cf, cth = trig[0], trig[1], trig[3], trig[4]
        psi_sc = trig[2::3]  # (sin psi, cos psi)
        phi_sc = trig[0::3]  # (sin phi, cos phi)
        p, q, r = x[9], x[10], x[11]
        out[0:3] = x[6:9]
        # eq. 2, line 3: V_dot = g + (1/m)(-c_t (V - V_wind) - R_B->W [0 0 U1]^T)
        air = x[6:9] if wind is None else x[6:9] - wind
        cfst = cf * st
        a = cfst * psi_sc  # (c phi s theta s psi, c phi s theta c psi)
        b = sf * psi_sc  # (s phi s psi, s phi c psi)
        rot = np.empty((3, n))
        np.add(a[1], b[0], out=rot[0])  # c phi s theta c psi + s phi s psi
        np.subtract(a[0], b[1], out=rot[1])  # c phi s theta s psi - s phi c psi
        np.multiply(cf, cth, out=rot[2])
        rot *= a_thrust
        np.multiply(self.neg_ct_m, air[0:2], out=out[6:8])
        out[6:8] -= rot[0:2]
        np.subtract(self.g, self.ct_m * air[2], out=out[8])
        out[8] -= rot[2]
        # eq. 2, line 2: Theta_dot = R_v^-1 omega
        sc_q = phi_sc * q  # (s phi q, c phi q)
        sc_r = phi_sc * r  # (s phi r, c phi r)
        bb = sc_q[0] + sc_r[1]  # s phi q + c phi r
        np.multiply(bb, st, out=out[3])
        out[3] /= cth
        out[3] += p
        np.subtract(sc_q[1], sc_r[0], out=out[4])
        np.divide(bb, cth, out=out[5])
        # eq. 2, line 4, with Euler's term -omega x (I omega) (docs/model.md, D1), rotational drag
        # -c_r omega|omega| (D2) and the gyro term -omega x (I_r Omega z_B).
        w = x[9:12]
        drag = self.cr * w
        drag *= np.abs(w)
        rates = out[9:12]
        np.multiply(self.euler, x[_QPP], out=rates)  # ((iy - iz) q, (iz - ix) p, (ix - iy) p)
        rates *= x[_RRQ]  # ... times (r, r, q)
        gyro = h * x[10:8:-1]  # (h q, h p)
        rates[0] -= gyro[0]
        rates[1] += gyro[1]
        rates -= drag
        rates += torque
        rates /= self.inertia
        return out

    def equations_of_motion(
        self, x: np.ndarray, u1: np.ndarray, torque: np.ndarray, h: np.ndarray, wind: np.ndarray | None, out: np.ndarray
    ) -> np.ndarray:
        """One classical RK4 step of eq. 2 for every vehicle, inputs held constant; the new state into ``out``."""
        dt = self.dt_s
        hd = 0.5 * dt
        a_thrust = u1 * self.inv_m
        f = self._derivative
        k1 = f(x, a_thrust, torque, h, wind, np.empty_like(x))
        xs = np.multiply(k1, hd)
        xs += x
        k2 = f(xs, a_thrust, torque, h, wind, np.empty_like(x))
        np.multiply(k2, hd, out=xs)
        xs += x
        k3 = f(xs, a_thrust, torque, h, wind, np.empty_like(x))
        np.multiply(k3, dt, out=xs)
        xs += x
        k4 = f(xs, a_thrust, torque, h, wind, np.empty_like(x))
        # x + dt/6 (k1 + 2 (k2 + k3) + k4), summed in the scalar model's order
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= dt / 6.0
        new: np.ndarray = np.add(x, k2, out=out)
        return new

    def advance(self, speeds: np.ndarray) -> tuple[BatchMotorInputs, dict[int, Exception]]:
        """Hold the (4, N) commanded speeds and the wind at the step start over one dt.

        Returns the motor inputs and, by vehicle index, the exception the scalar
        ``Simulator.advance`` would have raised for that vehicle at this step
        (its state is then not meaningful: remove it with :meth:`keep`).
        """
        with np.errstate(all="ignore"):  # a vehicle that diverges between checks may overflow before the check
            inputs = self.read_motors(speeds)
            u1, torque, h = self.forces_and_torques(inputs)
            wind = self.wind_at(self.time_us * 1e-6)
            new = self.equations_of_motion(self.x, u1, torque, h, wind, self._spare)
        faults: dict[int, Exception] = {}
        if not np.isfinite(new[3:6]).all():
            faults.update(self._domain_errors(speeds, new))
        self._spare = self.previous
        self.previous = self.x
        self.x = new
        self.time_us += self.dt_us
        self.steps += 1
        self.clipped_steps += inputs.clipped
        if self.steps % self.CHECK_EVERY == 0:
            for i, exc in self.check_sane().items():
                faults.setdefault(i, exc)
        return inputs, faults

    def _domain_errors(self, speeds: np.ndarray, new: np.ndarray) -> dict[int, Exception]:
        """Ask the scalar model what it does for the vehicles whose angles just went non-finite.

        ``math.sin`` raises ValueError for an infinite angle in an RK4 stage (numpy gives NaN); only a
        vehicle whose new angles are not finite can have had one, and the scalar step tells whether it did.
        """
        faults: dict[int, Exception] = {}
        t_us = self.time_us
        for i in np.flatnonzero(~np.isfinite(new[3:6]).all(axis=0)).tolist():
            model = QuadrotorModel(self.plants[i], self.dt_s, VehicleState(t_us, *self.x[:, i].tolist()))
            try:
                model.step(MotorCommand(t_us, *speeds[:, i].tolist()), self.winds[i].at(t_us * 1e-6))
            except (ArithmeticError, ValueError) as exc:
                faults[i] = exc
        return faults

    def check_sane(self) -> dict[int, ModelDiverged]:
        """By vehicle index, the ModelDiverged that QuadrotorModel.check_sane raises for its state now."""
        x = self.x
        m = QuadrotorModel
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(x).all(axis=0)
            bad |= np.abs(x[0:3]).max(axis=0) > m.MAX_POSITION_M
            bad |= np.abs(x[6:9]).max(axis=0) > m.MAX_SPEED_M_S
            bad |= np.abs(x[9:12]).max(axis=0) > m.MAX_RATE_RAD_S
            bad |= np.abs(x[4]) > m.MAX_TILT_RAD
        out: dict[int, ModelDiverged] = {}
        for i in np.flatnonzero(bad).tolist():
            # The scalar check itself, on this vehicle's state: the same bounds, order and message.
            model = QuadrotorModel(self.plants[i], self.dt_s, VehicleState(self.time_us, *x[:, i].tolist()))
            try:
                model.check_sane()
            except ModelDiverged as exc:
                out[i] = exc
        return out

    def keep(self, mask: np.ndarray) -> None:
        """Go on with the vehicles where ``mask`` (N,) is True only (indices renumber in order)."""
        idx = np.flatnonzero(mask)
        self.n = int(idx.size)
        for name in (
            "ct_m",
            "neg_ct_m",
            "inv_m",
            "g",
            "cr",
            "arm",
            "rotor_inertia",
            "kf",
            "km",
            "omega_lo",
            "omega_hi",
            "clipped_steps",
            "wind_code",
            "wind_onset",
            "wind_gust",
        ):
            setattr(self, name, getattr(self, name)[idx])
        for name in ("x", "previous", "inertia", "euler", "wind_ned"):
            setattr(self, name, getattr(self, name)[:, idx].copy())
        self._spare = np.empty_like(self.x)
        self._meas = np.empty_like(self.x)
        self._trig = np.empty((6, self.n))
        self.plants = [self.plants[i] for i in idx.tolist()]
        self.winds = [self.winds[i] for i in idx.tolist()]
        self._init_wind_masks()
        self._rngs = [self._rngs[i] for i in idx.tolist()]
        self._noisy = self._noisy[idx]
        self._any_noise = bool(self._noisy.any())
        self._sd = self._sd[idx]
        if self._any_noise:
            draws, block = self._draws[idx], self._block[:, :, idx]
            self._alloc_noise()
            self._draws[...], self._block[...] = draws, block
        else:
            self._alloc_noise()

    def truth_of(self, i: int) -> VehicleState:
        """Vehicle ``i``'s true state now, as the scalar simulator's ``truth``."""
        return VehicleState(self.time_us, *self.x[:, i].tolist())


__all__ = ["NOISE_BLOCK", "BatchMotorInputs", "BatchSimulator"]

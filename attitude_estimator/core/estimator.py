"""Causal 6D attitude estimator: gyro integration + error-state EKF on gravity (the hot path).

State and conventions
---------------------
* ``q`` (w, x, y, z): unit quaternion, sensor → world, internally always ENU (gravity reaction
  along +z); the output world frame is one entry of :mod:`.frames` (``r ⊗ q``).
* Body rates multiply on the right: ``q_{k+1} = q_k ⊗ exp(½ (ω_k − b) Δt_k)`` (paper eq 1.10),
  or ``normalise(q_k + ½ q_k ⊗ (ω_k − b) Δt_k)`` (eq 1.9, ``integrator="first_order"``).
* Error state ``x = (δθ, δb)``: world-frame attitude error (``q_true = exp(½δθ) ⊗ q``, rad) and
  gyro-bias error (rad/s). Because δθ lives in the world frame, the isotropic gyro noise enters
  as ``Q_θθ = σ_g² T I`` over an interval ``T`` and ``δθ̇ = −R(q) δb``, so the transition over
  a correction interval is ``F = [[I, −M], [0, I]]`` with ``M = Σ_k R(q_k) Δt_k``, summed per
  sample in :class:`.interval.TransitionSums`.

Gravity measurement (VQF's almost-inertial low-pass)
----------------------------------------------------
Each accelerometer sample is rotated into the world frame with the current gyro-propagated
orientation and low-pass filtered there (two cascaded first-order stages, time constant
``accel_lowpass_tau / 2`` each; a running mean during ``init_time`` after (re)initialisation).
Linear accelerations that average out over ``τ`` cancel, while gravity stays put. The filter's
corrections rotate the low-pass states along with ``q`` (as VQF's ``q_acc ⊗ LP(q_gyr ⊗ a)``).
The measurement is the horizontal part of the normalised filtered vector; its content is a
weighted mean of past attitude errors, modelled as ``δθ + Λ δb`` (see :mod:`.ekf`).
Shocks and sustained accelerations are taken out of it (:mod:`.shock`); corrections are
skipped while one is under way or the interval's mean specific force deviates from ``g`` by
more than ``gate_accel_deviation`` (relative), and soft-gated by the innovation's Mahalanobis
distance (:mod:`.ekf`). Rest detection (:mod:`.rest`) fuses the gyro mean as a direct bias
measurement; :mod:`.realign` recovers from gross errors.

Latency: the reported orientation is ``q ⊗ exp(½ (ω − b) τ_lat)``, the state predicted by the
gyro latency ``gyro_latency`` (sensor filter delay; BROAD's IMU lags its optical reference by
2–3 ms in every trial). The internal state and the covariance are not shifted.

Speed
-----
Per-sample work is pure-Python scalar maths (``math`` on floats; numpy on 3-vectors costs more
than the maths); the quaternion products of :meth:`AttitudeEstimator.update` are written out
inline (the same expressions as :func:`.scalar.multiply`). The Kalman algebra (filterpy) runs
only at ``correction_rate``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from attitude_estimator.core.ekf import GravityEkf
from attitude_estimator.core.frames import WorldFrame, world_frame
from attitude_estimator.core.interval import (
    NO_MOTION,
    NO_TRANSITION,
    LowPass,
    MotionSums,
    TransitionSums,
    level_low_pass,
)
from attitude_estimator.core.outcome import CORE_OUTCOMES, Outcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.core.realign import GrossErrorMonitor
from attitude_estimator.core.scalar import half_exp, multiply, rotate, tilt_quaternion, yaw
from attitude_estimator.core.shock import ShockEpisodes

_USED, _INITIALISED, _RESET, _GAP = Outcome.USED, Outcome.INITIALISED, Outcome.RESET, Outcome.GAP
_IDENTITY = (1.0, 0.0, 0.0, 0.0)
_new = tuple.__new__
"""``_new(NamedTupleType, (values...))`` builds a named tuple without the Python-level
``__new__`` of :class:`typing.NamedTuple`: 0.14 µs instead of 0.29 µs for ten fields, and the
hot path builds three per sample."""


class Snapshot(NamedTuple):
    """What one accepted sample left behind, enough to report it later (batch API).

    ``orientation`` (w, x, y, z) sensor → ENU as reported (latency-predicted); ``gyro_bias``
    rad/s; ``P`` the EKF covariance (6×6) at the last correction and ``sums`` the interval
    since, from which :meth:`GravityEkf.attitude_covariances` gives the covariance now.
    """

    orientation: tuple[float, float, float, float]
    gyro_bias: tuple[float, float, float]
    P: NDArray[np.float64]
    sums: TransitionSums


class AttitudeEstimator:
    """Causal attitude estimator fed one IMU sample at a time (see module docstring)."""

    def __init__(self, params: EstimatorParameters | None = None) -> None:
        self._configure(params if params is not None else EstimatorParameters())
        self._filter = GravityEkf(self.params)
        self._shocks = ShockEpisodes(self._shock, self.params.shock_max_velocity)
        self._monitor = GrossErrorMonitor(self.params)
        self.reset()
        self.counts: dict[str, int] = {o.value: 0 for o in CORE_OUTCOMES}
        self.realignments = 0  # gross-error recoveries (see .realign)

    def set_parameters(self, params: EstimatorParameters) -> None:
        """Switch to ``params`` keeping the state (orientation, bias, covariance, filters).

        The new values apply from the next sample; a change of ``world_frame`` only changes
        how the orientation is reported (the state is ENU inside). Noise densities and
        thresholds take effect at the next correction.
        """
        switched_on = params.use_ekf and not self.params.use_ekf
        self._configure(params)
        self._filter.set_parameters(params)
        self._shocks.configure(self._shock, params.shock_max_velocity)
        self._monitor.configure(params)
        if switched_on and self.initialised:  # the gravity low-pass was idle: restart it level
            self._low_pass = level_low_pass(self._g)

    def _configure(self, params: EstimatorParameters) -> None:
        """Derived constants of the hot path (from the validated parameters)."""
        self.params = p = params
        self._frame = world_frame(p.world_frame)
        self._ekf = p.use_ekf
        self._exponential = p.integrator == "exponential"
        self._min_a2 = p.min_accel * p.min_accel
        self._max_a2 = p.max_accel * p.max_accel
        self._max_w2 = p.max_rate * p.max_rate
        self._max_dt = p.max_dt
        self._jump = p.time_jump_threshold
        self._latency = p.gyro_latency
        self._init_time = p.init_time
        self._shock = p.shock_threshold * p.gravity
        self._g = p.gravity
        self._correction_interval = 1.0 / p.correction_rate
        self._inv_tau_stage = 2.0 / p.accel_lowpass_tau if p.accel_lowpass_tau > 0 else 1e300

    # ----------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to uninitialised (identity, zero bias, prior covariance); counts are kept."""
        self.initialised = False
        self.at_rest = False
        self.gating_active = False
        self._stamp = 0.0
        self._q = self._out = _IDENTITY
        self._latency_rotation = _IDENTITY
        self._bias = (0.0, 0.0, 0.0)
        self._filter.reset()
        self._restart_low_pass(0.0)

    def _restart_low_pass(self, magnitude: float) -> None:
        """Gravity low-pass (level, ``magnitude`` m/s²), shock-episode and gross-error
        trackers and the interval sums back to their start (on reset and re-alignment)."""
        self._low_pass = level_low_pass(magnitude)
        self._samples_since_init = 1.0
        self._since_init = 0.0
        self._monitor.restart()
        self._shocks.restart()
        self._clear_interval()

    def _clear_interval(self) -> None:
        self._transition: TransitionSums = NO_TRANSITION
        self._motion: MotionSums = NO_MOTION

    def _initialise(self, stamp: float, ax: float, ay: float, az: float, keep_bias: bool,
                    keep_heading: bool = False) -> None:
        """Align roll/pitch from one accelerometer sample; start the filters.

        Yaw is 0 on a first start or reset; after a forward gap or a gross-error re-alignment
        (``keep_heading``) the previous heading is kept, ``q = q_z(ψ_prev) ⊗ q_tilt``, so the
        heading never jumps (it is unobservable in 6D and only the gyro carries it).
        """
        tilt = tilt_quaternion(ax, ay, az)
        if keep_heading and self.initialised:
            half_yaw = 0.5 * yaw(*self._q)
            cz, sz = math.cos(half_yaw), math.sin(half_yaw)
            tw, tx, ty, tz = tilt
            tilt = (cz * tw - sz * tz, cz * tx - sz * ty, cz * ty + sz * tx, cz * tz + sz * tw)
        self.initialised = True
        self._stamp = stamp
        self._q = self._out = tilt
        self._latency_rotation = _IDENTITY
        if not keep_bias:
            self._bias = (0.0, 0.0, 0.0)
        self._filter.initialise(keep_bias)
        self._restart_low_pass(math.sqrt(ax * ax + ay * ay + az * az))
        self.at_rest = False
        self.gating_active = False

    @property
    def stamp(self) -> float:
        """Stamp (s) of the last sample that reached the state (0 before the first)."""
        return self._stamp

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """Orientation (w, x, y, z), sensor → world (the ``world_frame`` parameter)."""
        return self._frame.orientation(*self._out)

    @property
    def gyro_bias(self) -> tuple[float, float, float]:
        """Estimated gyro bias (rad/s, sensor frame), subtracted from the measured rate."""
        return self._bias

    def covariance(self) -> NDArray[np.float64]:
        """3×3 covariance (rad²) of the orientation error in the world frame, now."""
        return self._frame.covariance(self._filter.attitude_covariance(self._transition))

    @property
    def frame(self) -> WorldFrame:
        """The output world frame (:data:`.frames.WORLD_FRAMES` entry of ``world_frame``)."""
        return self._frame

    def covariances_of(self, snapshots: list[Snapshot | None]) -> NDArray[np.float64]:
        """``(N, 3, 3)`` ENU orientation covariances (rad²) of earlier :meth:`snapshot` s
        (NaN for None), vectorised."""
        return self._filter.attitude_covariances(
            [None if s is None else (s.P, s.sums) for s in snapshots])

    def snapshot(self) -> Snapshot | None:
        """The state needed to report this sample later (None before initialisation)."""
        if not self.initialised:
            return None
        return Snapshot(self._out, self._bias, self._filter.P, self._transition)

    # ----------------------------------------------------------------------------- update
    def update(self, stamp: float, gx: float, gy: float, gz: float,
               ax: float, ay: float, az: float) -> Outcome:
        """Feed one sample: stamp (s), body rate (rad/s), specific force (m/s²)."""
        counts = self.counts
        check = stamp + gx + gy + gz + ax + ay + az
        if check - check != 0.0 and not all(
                math.isfinite(v) for v in (stamp, gx, gy, gz, ax, ay, az)):
            counts["non_finite"] += 1
            return Outcome.NON_FINITE
        if stamp == 0.0:
            counts["zero_stamp"] += 1
            return Outcome.ZERO_STAMP
        a2 = ax * ax + ay * ay + az * az
        if a2 < self._min_a2:
            counts["accel_zero"] += 1
            return Outcome.ACCEL_ZERO
        if a2 > self._max_a2:
            counts["accel_range"] += 1
            return Outcome.ACCEL_RANGE
        w2 = gx * gx + gy * gy + gz * gz
        if w2 > self._max_w2:
            counts["rate_range"] += 1
            return Outcome.RATE_RANGE
        if not self.initialised:
            self._initialise(stamp, ax, ay, az, keep_bias=False)
            counts["initialised"] += 1
            return _INITIALISED
        dt = stamp - self._stamp
        if dt <= 0.0:
            if dt < -self._jump:
                self.reset()
                self._initialise(stamp, ax, ay, az, keep_bias=False)
                counts["reset"] += 1
                return _RESET
            counts["stale_stamp"] += 1
            return Outcome.STALE_STAMP
        if dt > self._max_dt:
            self._initialise(stamp, ax, ay, az, keep_bias=True, keep_heading=True)
            counts["gap"] += 1
            return _GAP
        self._stamp = stamp

        # ---- gyro propagation: q ← q ⊗ exp(½ ω Δt) (or eq 1.9), scalar maths inlined
        bx, by, bz = self._bias
        wx = gx - bx
        wy = gy - by
        wz = gz - bz
        qw, qx, qy, qz = self._q
        n2 = wx * wx + wy * wy + wz * wz
        n = math.sqrt(n2)
        if self._exponential:
            if n2 > 1e-24:
                h = 0.5 * n * dt
                c = math.cos(h)
                s = math.sin(h) / n
            else:
                c = 1.0
                s = 0.5 * dt
        else:
            c = 1.0
            s = 0.5 * dt
        ex = s * wx
        ey = s * wy
        ez = s * wz
        rw = qw * c - qx * ex - qy * ey - qz * ez
        rx = qw * ex + qx * c + qy * ez - qz * ey
        ry = qw * ey - qx * ez + qy * c + qz * ex
        rz = qw * ez + qx * ey - qy * ex + qz * c
        inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        qw = rw * inv
        qx = rx * inv
        qy = ry * inv
        qz = rz * inv
        self._q = (qw, qx, qy, qz)
        # ---- output predicted by the gyro latency: q ⊗ exp(½ ω τ_lat) (state untouched)
        if self._latency > 0.0:
            if n2 > 1e-24:
                h = 0.5 * n * self._latency
                c = math.cos(h)
                s = math.sin(h) / n
            else:
                c = 1.0
                s = 0.5 * self._latency
            ex = s * wx
            ey = s * wy
            ez = s * wz
            self._latency_rotation = (c, ex, ey, ez)
            self._out = (qw * c - qx * ex - qy * ey - qz * ez, qw * ex + qx * c + qy * ez - qz * ey,
                         qw * ey - qx * ez + qy * c + qz * ex, qw * ez + qx * ey - qy * ex + qz * c)
        else:
            self._out = self._q

        # ---- covariance-transition sums: T and Σ q_i q_j Δt (M = Σ R(q) Δt)
        span, sxx, syy, szz, sxy, sxz, syz, swx, swy, swz = self._transition
        dx = qx * dt
        dy = qy * dt
        dz = qz * dt
        span += dt
        self._transition = sums = _new(TransitionSums, (
            span, sxx + qx * dx, syy + qy * dy, szz + qz * dz, sxy + qx * dy, sxz + qx * dz,
            syz + qy * dz, swx + qw * dx, swy + qw * dy, swz + qw * dz))
        self._since_init += dt
        if not self._ekf:
            if span >= self._correction_interval:
                self._filter.propagate(sums)
                self._transition = NO_TRANSITION
            counts["used"] += 1
            return _USED

        # ---- accelerometer into the world frame: a_w = a + w t + u × t, t = 2 u × a
        tx = 2.0 * (qy * az - qz * ay)
        ty = 2.0 * (qz * ax - qx * az)
        tz = 2.0 * (qx * ay - qy * ax)
        awx = ax + qw * tx + qy * tz - qz * ty
        awy = ay + qw * ty + qz * tx - qx * tz
        awz = az + qw * tz + qx * ty - qy * tx
        # ---- motion statistics of the interval (rest detection, gating, gross errors)
        m = self._motion
        self._motion = _new(MotionSums, (
            m.count + 1, m.gyro_x + gx, m.gyro_y + gy, m.gyro_z + gz, m.gyro_square + w2,
            m.accel_x + ax, m.accel_y + ay, m.accel_z + az, m.accel_square + a2))

        # ---- two-stage low-pass in the world frame (running mean right after init)
        l1x, l1y, l1z, l2x, l2y, l2z = self._low_pass
        k = dt * self._inv_tau_stage
        averaging = False
        if self._since_init < self._init_time:
            count = self._samples_since_init + 1.0
            self._samples_since_init = count
            if 1.0 / count > k:
                k = 1.0 / count
                averaging = True
        if k > 1.0:
            k = 1.0
        l1x += k * (awx - l1x)
        l1y += k * (awy - l1y)
        l1z += k * (awz - l1z)
        if averaging:
            l2x, l2y, l2z = l1x, l1y, l1z
        else:
            l2x += k * (l1x - l2x)
            l2y += k * (l1y - l2y)
            l2z += k * (l1z - l2z)

        self._low_pass = _new(LowPass, (l1x, l1y, l1z, l2x, l2y, l2z))

        # ---- shock and sustained-acceleration episodes (.shock)
        shocks = self._shocks
        dev = math.sqrt(a2) - self._g
        shock = dev > self._shock or dev < -self._shock
        if shock or shocks.in_episode:
            shocks.step(shock, awx, awy, awz, dt, k, averaging, l2x, l2y, l2z)
        if shocks.rejected is not None:
            shocks.decay(k, averaging)

        if span >= self._correction_interval:
            initialising = self._since_init < self._init_time
            diverged = self._monitor.diverged(self._motion, self._q, span, initialising)
            self._correct()
            if diverged:  # the bias that let it diverge is not trusted either
                self._initialise(stamp, ax, ay, az, keep_bias=False, keep_heading=True)
                self.realignments += 1
        counts["used"] += 1
        return _USED

    def _correct(self) -> None:
        """Kalman predict + gravity (+ rest) update over the finished interval; apply it."""
        f = self._filter
        low_pass = self._low_pass
        shocks = self._shocks
        correction = f.correct(self._transition, self._motion, shocks.gravity(low_pass),
                               self._bias, hold=shocks.hold, trusted=self._monitor.quasi_static)
        self.at_rest = f.at_rest
        self.gating_active = f.gating_active
        self._clear_interval()
        if correction is None:
            return
        # q ← exp(½δθ) ⊗ q; each low-pass stage is rotated by the error of its content
        rw, rx, ry, rz = multiply(*half_exp(*correction.attitude), *self._q)
        inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        self._q = q = (rw * inv, rx * inv, ry * inv, rz * inv)
        self._out = multiply(*q, *self._latency_rotation)
        r1 = half_exp(*correction.stage1)
        r2 = half_exp(*correction.stage2)
        self._low_pass = LowPass(*rotate(*r1, low_pass.x1, low_pass.y1, low_pass.z1),
                                 *rotate(*r2, low_pass.x2, low_pass.y2, low_pass.z2))
        shocks.rotate(r1, r2)
        self._bias = correction.gyro_bias

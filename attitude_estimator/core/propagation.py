"""The per-sample maths of :class:`~.estimator.AttitudeEstimator`: propagation, gravity
low-pass, correction.

:class:`StatePropagation` holds the state-changing steps; :mod:`.estimator` adds the public
API and decides which samples reach them (input checks, stamp sequencing). Both work on the
same instance (``AttitudeEstimator`` derives from ``StatePropagation``), so the hot path pays
no extra indirection. Conventions and the maths are in :mod:`.estimator`'s docstring.
"""

from __future__ import annotations

import math

from attitude_estimator.core.interval import (
    NO_MOTION,
    NO_TRANSITION,
    LowPass,
    MotionSums,
    TransitionSums,
    level_low_pass,
)
from attitude_estimator.core.scalar import half_exp, multiply, rotate, tilt_quaternion, yaw

_IDENTITY = (1.0, 0.0, 0.0, 0.0)
_new = tuple.__new__
"""``_new(NamedTupleType, (values...))`` builds a named tuple without the Python-level
``__new__`` of :class:`typing.NamedTuple`: 0.14 µs instead of 0.29 µs for ten fields, and the
hot path builds three per sample."""


class StatePropagation:
    """State-changing steps of the estimator (attributes are set by ``AttitudeEstimator``)."""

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

    def _initialise(self, stamp: float, gx: float, gy: float, gz: float, ax: float, ay: float,
                    az: float, keep_bias: bool, keep_heading: bool = False) -> None:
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
        self._previous_rate = (gx, gy, gz)
        self._previous_slope: tuple[float, float, float, float] | None = None  # Δω/h, h
        self._q = self._out = tilt
        self._latency_rotation = _IDENTITY
        if not keep_bias:
            self._bias = (0.0, 0.0, 0.0)
        self._filter.initialise(keep_bias)
        self._restart_low_pass(math.sqrt(ax * ax + ay * ay + az * az))
        self.at_rest = False
        self.gating_active = False
        self._restart_heading()

    def _step(self, stamp: float, dt: float, gx: float, gy: float, gz: float, ax: float,
              ay: float, az: float, a2: float, w2: float, accel_ok: bool) -> None:
        """Advance the state by one in-sequence sample (``dt`` s since the last one)."""
        self._stamp = stamp
        if self._mean_of_ends:  # the step integrates the interval's mean rate
            px, py, pz = self._previous_rate
            self._previous_rate = (gx, gy, gz)
            rx_, ry_, rz_ = 0.5 * (px + gx), 0.5 * (py + gy), 0.5 * (pz + gz)  # trapezoid
            if self._parabolic:
                # parabola through ω_k−2, ω_k−1, ω_k: its mean over (t_k−1, t_k] is the
                # trapezoid minus h² ω''/12 with ω'' = 2 (d_k − d_k−1) / (h + h_k−1),
                # d = Δω / h (removes the trapezoid's (ωΔt)²/12 error at low rates); only
                # while the steps are regular (within ±25 %)
                inv_h = 1.0 / dt
                dx, dy, dz = (gx - px) * inv_h, (gy - py) * inv_h, (gz - pz) * inv_h
                slope = self._previous_slope
                if slope is not None and 0.8 * slope[3] < dt < 1.25 * slope[3]:
                    c = dt * dt / (6.0 * (dt + slope[3]))
                    rx_ -= c * (dx - slope[0])
                    ry_ -= c * (dy - slope[1])
                    rz_ -= c * (dz - slope[2])
                self._previous_slope = (dx, dy, dz, dt)
        else:  # the sample is the interval's mean rate; kept as the last rate known
            px, py, pz = self._previous_rate
            self._previous_rate = rx_, ry_, rz_ = gx, gy, gz

        # ---- gyro propagation: q ← q ⊗ exp(½ ω Δt) (or eq 1.9), scalar maths inlined
        bx, by, bz = self._bias
        wx = rx_ - bx
        wy = ry_ - by
        wz = rz_ - bz
        if self._coning:
            # the step's rotation vector to second order (Bortz, φ̇ = ω + ½ φ × ω): for a rate
            # linear over the step, ∫ω dt + (Δt²/12) ω_k−1 × ω_k; as a rate, + (Δt/12) (×)
            f = dt * (1.0 / 12.0)
            px -= bx
            py -= by
            pz -= bz
            cx, cy, cz = gx - bx, gy - by, gz - bz
            wx += f * (py * cz - pz * cy)
            wy += f * (pz * cx - px * cz)
            wz += f * (px * cy - py * cx)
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
        # ---- output predicted by the gyro latency: q ⊗ exp(½ (ω_k − b) τ_lat), with this
        # sample's rate (the state is untouched)
        if self._latency > 0.0:
            if self._mean_of_ends or self._coning:  # (w was the step's rate)
                wx = gx - bx
                wy = gy - by
                wz = gz - bz
                n2 = wx * wx + wy * wy + wz * wz
                n = math.sqrt(n2)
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
        if not (self._ekf and accel_ok):  # gyro only (EKF off, or this accelerometer unusable)
            if span >= self._correction_interval and (not self._ekf or self._motion.count == 0):
                self._filter.propagate(sums)  # nothing to correct with: covariance only
                self._transition = NO_TRANSITION
            return  # else the next usable sample closes the interval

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

        # ---- second-order low-pass in the world frame (running mean right after init)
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
        kappa = self._lp_feedback  # s₁ += k (u − s₂ − κ (s₁ − s₂)), s₂ += k (s₁ − s₂)
        l1x += k * (awx - l2x - kappa * (l1x - l2x))
        l1y += k * (awy - l2y - kappa * (l1y - l2y))
        l1z += k * (awz - l2z - kappa * (l1z - l2z))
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
            shocks.step(shock, awx, awy, awz, dt, k, averaging, l2x, l2y, l2z, kappa)
        if shocks.rejected is not None:
            shocks.decay(k, averaging, kappa)

        if span >= self._correction_interval:
            self._close_interval(stamp, gx, gy, gz, ax, ay, az)

    def _close_interval(self, stamp: float, gx: float, gy: float, gz: float, ax: float,
                        ay: float, az: float) -> None:
        """End of a correction interval: gross-error check, then the Kalman correction."""
        initialising = self._since_init < self._init_time
        diverged = self._monitor.diverged(self._motion, self._q, self._transition.span,
                                          initialising)
        q = self._q
        self._correct()
        if self._mag_active:  # 9D (.heading): once a magnetometer sample was matched
            self._correct_heading(q)
        if diverged:  # the bias that let it diverge is not trusted either
            self._initialise(stamp, gx, gy, gz, ax, ay, az, keep_bias=False, keep_heading=True)
            self.realignments += 1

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

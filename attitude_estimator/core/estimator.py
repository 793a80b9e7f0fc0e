"""Causal 6D attitude estimator: gyro integration + error-state EKF on gravity.

State and conventions
---------------------
* ``q`` (w, x, y, z): unit quaternion, sensor → world, internally always ENU (gravity reaction
  along +z); the NED output is ``r ⊗ q`` with ``r = (0, √½, √½, 0)`` the ENU → NED rotation.
* Body rates multiply on the right: ``q_{k+1} = q_k ⊗ exp(½ (ω_k − b) Δt_k)`` (paper eq 1.10),
  or ``normalise(q_k + ½ q_k ⊗ (ω_k − b) Δt_k)`` (eq 1.9, ``integrator="first_order"``).
* Error state ``x = (δθ, δb)``: world-frame attitude error (``q_true = exp(½δθ) ⊗ q``, rad) and
  gyro-bias error (rad/s). Because δθ lives in the world frame, the isotropic gyro noise enters
  as ``Q_θθ = σ_g² T I`` over an interval ``T`` and ``δθ̇ = −R(q) δb``, so the transition over
  a correction interval is ``F = [[I, −M], [0, I]]`` with ``M = Σ_k R(q_k) Δt_k``.

Gravity measurement (VQF's almost-inertial low-pass)
----------------------------------------------------
Each accelerometer sample is rotated into the world frame with the current gyro-propagated
orientation and low-pass filtered there (two cascaded first-order stages, time constant
``accel_lowpass_tau / 2`` each; a running mean during ``init_time`` after (re)initialisation).
Linear accelerations that average out over ``τ`` cancel, while gravity stays put. The filter's
corrections rotate the low-pass states along with ``q`` (as VQF's ``q_acc ⊗ LP(q_gyr ⊗ a)``).
The measurement is the horizontal part of the normalised filtered vector; its content is a
weighted mean of past attitude errors, modelled as ``δθ + Λ δb`` (see :mod:`.ekf`).

Shocks and sustained accelerations: a sample with ``||a| − g| > shock_threshold`` opens an
episode; its shock samples also drive a copy of the low-pass while the velocity change
``v = ∫(a_w − ĝ₀) dt`` is integrated. Motion that averages out (handheld shaking, taps) brings
``v`` back and the samples stay in; if ``|v|`` is still above ``shock_max_velocity`` 0.25 s
after the last shock sample, the episode was a sustained acceleration and the copy's response is
subtracted from the measurement until it has decayed. Corrections are skipped while ``|v|`` is
that large or the interval's mean specific force deviates from ``g`` by more than
``gate_accel_deviation`` (relative), and
soft-gated by the innovation's Mahalanobis distance (:mod:`.ekf`).

Latency: the reported orientation is ``q ⊗ exp(½ (ω − b) τ_lat)``, the state predicted by the
gyro latency ``gyro_latency`` (sensor filter delay; BROAD's IMU lags its optical reference by
2–3 ms in every trial). The internal state and the covariance are not shifted.

Rest detection (:mod:`.ekf`) fuses the gyro mean as a direct bias measurement when the rate and
specific force have been steady for ``rest_min_time``.

Speed
-----
Per-sample work is pure-Python scalar maths (``math`` on floats; numpy on 3-vectors costs more
than the maths). The inlined quaternion algebra here is the estimator's own hot-path copy of
:mod:`attitude_estimator.core.quaternion` (kept in this one module; the tests check it against that
module). The Kalman algebra (filterpy) runs only at ``correction_rate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from attitude_estimator.core.ekf import GravityEkf
from attitude_estimator.core.outcome import Outcome
from attitude_estimator.core.parameters import EstimatorParameters

_SQRT_HALF = math.sqrt(0.5)
_SHOCK_QUIET = 0.25  # s without shock samples before a shock episode is judged
_BATCH_CHUNK = 1 << 16  # samples per chunk of estimate_batch
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


_USED, _INITIALISED, _RESET, _GAP = Outcome.USED, Outcome.INITIALISED, Outcome.RESET, Outcome.GAP


def _enu_to_ned(w, x, y, z):
    """``r ⊗ q`` with ``r = (0, √½, √½, 0)`` (ENU → NED): floats or arrays, component-wise."""
    s = _SQRT_HALF
    return (s * (-x - y), s * (w + z), s * (w - z), s * (y - x))


def _covariance_enu_to_ned(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """World-frame covariance (3×3, or a stack of them) from ENU into NED axes."""
    return _ENU_TO_NED @ cov @ _ENU_TO_NED.T


def _tilt_quaternion(ax: float, ay: float, az: float) -> tuple[float, float, float, float]:
    """Sensor → ENU orientation with yaw 0 whose roll/pitch make ``a`` point up.

    roll = atan2(a_y, a_z), pitch = atan2(−a_x, √(a_y² + a_z²)), q = q_z(0) ⊗ q_y(p) ⊗ q_x(r).
    """
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.sqrt(ay * ay + az * az))
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    return (cr * cp, sr * cp, cr * sp, -sr * sp)


class AttitudeEstimator:
    """Causal attitude estimator fed one IMU sample at a time (see module docstring)."""

    def __init__(self, params: EstimatorParameters | None = None) -> None:
        self._configure(params if params is not None else EstimatorParameters())
        self._filter = GravityEkf(self.params)
        self.counts: dict[str, int] = {o.value: 0 for o in Outcome}
        self.reset()
        self.counts = {o.value: 0 for o in Outcome}
        self.realignments = 0  # gross-error recoveries (see _diverged)

    def set_parameters(self, params: EstimatorParameters) -> bool:
        """Switch to ``params`` keeping the state (orientation, bias, covariance, filters).

        Returns True. The new values apply from the next sample; a change of ``world_frame``
        only changes how the orientation is reported (the state is ENU inside). Noise
        densities and thresholds take effect at the next correction.
        """
        switched_on = params.use_ekf and not self.params.use_ekf
        self._configure(params)
        self._filter.params = params
        self._filter.configure()
        if switched_on and self.initialised:  # the gravity low-pass was idle: restart it level
            self._lp = (0.0, 0.0, self._g, 0.0, 0.0, self._g)
        return True

    def _configure(self, params: EstimatorParameters) -> None:
        """Derived constants of the hot path (from the validated parameters)."""
        self.params = p = params
        self._ekf = p.use_ekf
        self._exponential = p.integrator == "exponential"
        self._min_a2 = p.min_accel * p.min_accel
        self._max_a2 = p.max_accel * p.max_accel
        self._max_w2 = p.max_rate * p.max_rate
        self._max_dt = p.max_dt
        self._jump = p.time_jump_threshold
        self._latency = p.gyro_latency
        self._init_time = p.init_time
        self._cos_realign = math.cos(p.realign_angle)
        self._realign_time = p.realign_time
        self._shock = p.shock_threshold * p.gravity
        self._shock_v2 = p.shock_max_velocity ** 2
        self._settle_v2 = self._shock_v2 / 16.0
        self._g = p.gravity
        self._corr_interval = 1.0 / p.correction_rate
        self._inv_tau_stage = 2.0 / p.accel_lowpass_tau if p.accel_lowpass_tau > 0 else 1e300

    # ----------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to uninitialised (identity, zero bias, prior covariance); counts are kept."""
        self.initialised = False
        self.at_rest = False
        self.gating_active = False
        self._stamp = 0.0
        self._q = self._out = (1.0, 0.0, 0.0, 0.0)
        self._lat = (1.0, 0.0, 0.0, 0.0)
        self._bias = (0.0, 0.0, 0.0)
        self._filter.reset()
        self._restart_low_pass(0.0)

    def _restart_low_pass(self, anorm: float) -> None:
        """Gravity low-pass (level, magnitude ``anorm``), shock-episode and gross-error
        trackers and the interval sums back to their start (on reset and re-alignment)."""
        self._lp = (0.0, 0.0, anorm, 0.0, 0.0, anorm)
        self._lp_n = 1.0
        self._since_init = 0.0
        self._diverged_for = 0.0
        self._quasi_static = False
        self._episode_lp: tuple[float, ...] | None = None
        self._rejected_lp: tuple[float, ...] | None = None
        self._shock_dv = (0.0, 0.0, 0.0)
        self._shock_quiet = 0.0
        self._shock_ref = (0.0, 0.0, 0.0)
        self._shock_hold = False
        self._in_shock = False
        self._clear_interval()

    def _clear_interval(self) -> None:
        # T, then Σ q_i q_j Δt for (xx, yy, zz, xy, xz, yz, wx, wy, wz), then motion sums
        self._acc = (0.0,) * 10
        # n, Σω (3), Σ|ω|², Σa (3), Σ|a|², Σ(|a|-g)²
        self._mot = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _initialise(self, stamp: float, ax: float, ay: float, az: float, keep_bias: bool,
                    keep_heading: bool = False) -> None:
        """Align roll/pitch from one accelerometer sample; start the filters.

        Yaw is 0 on a first start or reset; after a forward gap or a gross-error re-alignment
        (``keep_heading``) the previous heading is kept, ``q = q_z(ψ_prev) ⊗ q_tilt``, so the
        heading never jumps (it is unobservable in 6D and only the gyro carries it).
        """
        tilt = _tilt_quaternion(ax, ay, az)
        if keep_heading and self.initialised:
            w, x, y, z = self._q
            half_yaw = 0.5 * math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            cz, sz = math.cos(half_yaw), math.sin(half_yaw)
            tw, tx, ty, tz = tilt
            tilt = (cz * tw - sz * tz, cz * tx - sz * ty, cz * ty + sz * tx, cz * tz + sz * tw)
        self.initialised = True
        self._stamp = stamp
        self._q = self._out = tilt
        self._lat = (1.0, 0.0, 0.0, 0.0)
        if not keep_bias:
            self._bias = (0.0, 0.0, 0.0)
        self._filter.initialise(keep_bias)
        self._restart_low_pass(math.sqrt(ax * ax + ay * ay + az * az))
        self.at_rest = False
        self.gating_active = False

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """Orientation (w, x, y, z), sensor → world (ENU, or NED if selected)."""
        if self.params.world_frame == "ned":
            return _enu_to_ned(*self._out)
        return self._out

    @property
    def gyro_bias(self) -> tuple[float, float, float]:
        """Estimated gyro bias (rad/s, sensor frame), subtracted from the measured rate."""
        return self._bias

    def covariance(self) -> NDArray[np.float64]:
        """3×3 covariance (rad²) of the orientation error in the world frame, now."""
        cov = self._filter.attitude_covariance(self._acc)
        if self.params.world_frame == "ned":
            return _covariance_enu_to_ned(cov)
        return cov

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

        # ---- gyro propagation (inlined scalar quaternion maths, see module docstring)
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
            self._lat = (c, ex, ey, ez)
            self._out = (qw * c - qx * ex - qy * ey - qz * ez, qw * ex + qx * c + qy * ez - qz * ey,
                         qw * ey - qx * ez + qy * c + qz * ex, qw * ez + qx * ey - qy * ex + qz * c)
        else:
            self._out = self._q

        # ---- covariance-transition accumulators: T and Σ q_i q_j Δt (M = Σ R(q) Δt)
        span, sxx, syy, szz, sxy, sxz, syz, swx, swy, swz = self._acc
        dx = qx * dt
        dy = qy * dt
        dz = qz * dt
        span += dt
        sxx += qx * dx
        syy += qy * dy
        szz += qz * dz
        sxy += qx * dy
        sxz += qx * dz
        syz += qy * dz
        swx += qw * dx
        swy += qw * dy
        swz += qw * dz
        self._acc = (span, sxx, syy, szz, sxy, sxz, syz, swx, swy, swz)
        self._since_init += dt
        if not self._ekf:
            if span >= self._corr_interval:
                self._filter.propagate(self._acc)
                self._acc = (0.0,) * 10
            counts["used"] += 1
            return _USED

        # ---- accelerometer into the world frame: a_w = a + w t + u × t, t = 2 u × a
        tx = 2.0 * (qy * az - qz * ay)
        ty = 2.0 * (qz * ax - qx * az)
        tz = 2.0 * (qx * ay - qy * ax)
        awx = ax + qw * tx + qy * tz - qz * ty
        awy = ay + qw * ty + qz * tx - qx * tz
        awz = az + qw * tz + qx * ty - qy * tx
        # ---- motion statistics of the interval (rest detection, gating)
        m_n, m_gx, m_gy, m_gz, m_g2, m_ax, m_ay, m_az, m_a2, m_d2 = self._mot
        dev = math.sqrt(a2) - self._g
        self._mot = (m_n + 1, m_gx + gx, m_gy + gy, m_gz + gz, m_g2 + w2,
                     m_ax + ax, m_ay + ay, m_az + az, m_a2 + a2, m_d2 + dev * dev)

        # ---- two-stage low-pass in the world frame (running mean right after init)
        l1x, l1y, l1z, l2x, l2y, l2z = self._lp
        k = dt * self._inv_tau_stage
        averaging = False
        if self._since_init < self._init_time:
            n = self._lp_n + 1.0
            self._lp_n = n
            if 1.0 / n > k:
                k = 1.0 / n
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
        self._lp = (l1x, l1y, l1z, l2x, l2y, l2z)

        # ---- shock rejection: a sample with ||a| − g| > shock_threshold opens an episode. Its
        # shock samples also drive a copy of the low-pass (the episode's response) while the
        # velocity change v = ∫(a_w − ĝ) dt is tracked over all samples. Motion that averages
        # out brings v back (|v| < ¼ shock_max_velocity): the episode closes, its samples stay
        # in. Still |v| > shock_max_velocity after _SHOCK_QUIET s without shock samples: a
        # sustained acceleration, its response joins the rejected one (subtracted from the
        # measurement until it has decayed like the low-pass). Corrections wait while
        # |v| > shock_max_velocity. Episodes in between close and keep their samples.
        shock = dev > self._shock or dev < -self._shock
        if shock or self._in_shock:
            if not self._in_shock:
                self._in_shock = True
                self._shock_dv = (0.0, 0.0, 0.0)
                self._shock_quiet = 0.0
                self._shock_ref = (l2x, l2y, l2z)  # gravity before the episode
            rx, ry, rz = self._shock_ref
            ex = awx - rx
            ey = awy - ry
            ez = awz - rz
            vx, vy, vz = self._shock_dv
            vx += ex * dt
            vy += ey * dt
            vz += ez * dt
            self._shock_dv = (vx, vy, vz)
            v2 = vx * vx + vy * vy + vz * vz
            if shock:
                self._episode_lp = _low_pass2(self._episode_lp, k, averaging, ex, ey, ez)
                self._shock_quiet = 0.0
            else:
                self._episode_lp = _low_pass2(self._episode_lp, k, averaging, 0.0, 0.0, 0.0)
                self._shock_quiet += dt
                if v2 < self._settle_v2:
                    self._in_shock = False
                    self._episode_lp = None
                elif self._shock_quiet >= _SHOCK_QUIET:
                    if v2 >= self._shock_v2:
                        old = self._rejected_lp
                        new = self._episode_lp
                        self._rejected_lp = new if old is None else tuple(
                            u + w for u, w in zip(old, new, strict=True))
                    self._in_shock = False
                    self._episode_lp = None
            self._shock_hold = self._in_shock and v2 >= self._shock_v2
        if self._rejected_lp is not None:
            d = self._rejected_lp = _low_pass2(self._rejected_lp, k, averaging, 0.0, 0.0, 0.0)
            if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[3] * d[3] + d[4] * d[4]
                    + d[5] * d[5]) < 1e-8:
                self._rejected_lp = None

        if span >= self._corr_interval:
            diverged = self._diverged(span)
            self._correct()
            if diverged:  # the bias that let it diverge is not trusted either
                self._initialise(stamp, ax, ay, az, keep_bias=False, keep_heading=True)
                self.realignments += 1
        counts["used"] += 1
        return _USED

    def _diverged(self, span: float) -> bool:
        """Gross-error check on the finished interval: True once the sensor has been
        quasi-static for ``realign_time`` (one interval during ``init_time``) while its mean
        specific force, rotated into the world frame, disagrees with the estimated vertical by
        more than ``realign_angle``.

        Quasi-static: mean rate below ``rest_rate_threshold`` plus the largest bias the filter
        may hold (the bias itself may be what went wrong), ``||ā| − g|`` and the specific-force
        spread below ``rest_accel_threshold``. Then ``ā`` is gravity, and a large disagreement
        means the estimate is wrong (started upside down and turned over, or garbage in), where
        the linearised EKF pulls back slowly or, at 180°, not at all. Flight does not get
        there: a sustained horizontal acceleration large enough to tilt ``ā`` by
        ``realign_angle`` makes ``|ā|`` exceed ``g`` by far more than the threshold.
        """
        n, sgx, sgy, sgz, _, sax, say, saz, sa2, _ = self._mot
        p = self.params
        inv = 1.0 / n
        gx, gy, gz = sgx * inv, sgy * inv, sgz * inv
        ax, ay, az = sax * inv, say * inv, saz * inv
        a2 = ax * ax + ay * ay + az * az
        anorm = math.sqrt(a2)
        spread = sa2 * inv - a2
        rate_limit = p.rest_rate_threshold + math.sqrt(3.0) * p.gyro_bias_max
        self._quasi_static = not (gx * gx + gy * gy + gz * gz > rate_limit * rate_limit
                                  or abs(anorm - self._g) > p.rest_accel_threshold
                                  or spread > p.rest_accel_threshold ** 2)
        if not self._quasi_static:
            self._diverged_for = 0.0
            return False
        # world z of R(q) ā (third row of the rotation matrix)
        qw, qx, qy, qz = self._q
        up = (2.0 * (qx * qz - qw * qy) * ax + 2.0 * (qy * qz + qw * qx) * ay
              + (1.0 - 2.0 * (qx * qx + qy * qy)) * az)
        if up >= self._cos_realign * anorm:
            self._diverged_for = 0.0
            return False
        self._diverged_for += span
        # during init_time nothing has been learnt yet: one quasi-static interval that
        # contradicts the alignment (a bad first sample) is enough to align again
        return self._diverged_for >= self._realign_time or self._since_init < self._init_time

    def _correct(self) -> None:
        """Kalman predict + gravity (+ rest) update over the finished interval; apply it."""
        f = self._filter
        l1x, l1y, l1z, l2x, l2y, l2z = self._lp
        gravity = (l2x, l2y, l2z)
        d = self._rejected_lp
        if d is not None:  # without the samples of rejected episodes
            gravity = (l2x - d[3], l2y - d[4], l2z - d[5])
        dtheta, dbias = f.correct(self._acc, self._mot, gravity, self._bias,
                                  hold=self._shock_hold, trusted=self._quasi_static)
        self.at_rest = f.at_rest
        self.gating_active = f.gating_active
        self._clear_interval()
        if dtheta is None:
            return
        # q ← exp(½δθ) ⊗ q; each low-pass stage is rotated by the error of its content
        rotation, rot1, rot2 = dtheta
        cw, cx, cy, cz = _half_exp(*rotation)
        qw, qx, qy, qz = self._q
        rw = cw * qw - cx * qx - cy * qy - cz * qz
        rx = cw * qx + cx * qw + cy * qz - cz * qy
        ry = cw * qy - cx * qz + cy * qw + cz * qx
        rz = cw * qz + cx * qy - cy * qx + cz * qw
        inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        self._q = qw, qx, qy, qz = (rw * inv, rx * inv, ry * inv, rz * inv)
        c, ex, ey, ez = self._lat
        self._out = (qw * c - qx * ex - qy * ey - qz * ez, qw * ex + qx * c + qy * ez - qz * ey,
                     qw * ey - qx * ez + qy * c + qz * ex, qw * ez + qx * ey - qy * ex + qz * c)
        r1 = _half_exp(*rot1)
        r2 = _half_exp(*rot2)
        self._lp = (*_rotate(*r1, l1x, l1y, l1z), *_rotate(*r2, l2x, l2y, l2z))
        if d is not None:
            self._rejected_lp = (*_rotate(*r1, *d[:3]), *_rotate(*r2, *d[3:]))
        e = self._episode_lp
        if e is not None:
            self._episode_lp = (*_rotate(*r1, *e[:3]), *_rotate(*r2, *e[3:]))
        self._bias = dbias


def _low_pass2(state: tuple[float, ...] | None, k: float, averaging: bool,
               x: float, y: float, z: float) -> tuple[float, ...]:
    """One step of the two-stage low-pass (stage 2 copies stage 1 while averaging)."""
    a, b, c, d, e, f = state if state is not None else (0.0,) * 6
    a += k * (x - a)
    b += k * (y - b)
    c += k * (z - c)
    if averaging:
        return (a, b, c, a, b, c)
    return (a, b, c, d + k * (a - d), e + k * (b - e), f + k * (c - f))


def _half_exp(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """``exp(½ v)`` for a rotation vector ``v`` (rad): the unit quaternion rotating by ``|v|``."""
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * n) / n
    return (math.cos(0.5 * n), s * x, s * y, s * z)


def _rotate(w: float, x: float, y: float, z: float,
            vx: float, vy: float, vz: float) -> tuple[float, float, float]:
    """``q v q*`` for a unit quaternion, scalar maths."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


@dataclass
class BatchResult:
    """Output of :func:`estimate_batch` (one row per input sample)."""

    quaternions: NDArray[np.float64]  # (N, 4) w, x, y, z; NaN before the first accepted sample
    covariances: NDArray[np.float64]  # (N, 3, 3) rad², world frame
    outcomes: list[Outcome]
    gyro_biases: NDArray[np.float64]  # (N, 3) rad/s


def estimate_batch(stamps: ArrayLike, gyro: ArrayLike, accel: ArrayLike,
                   params: EstimatorParameters | None = None) -> BatchResult:
    """Run :class:`AttitudeEstimator` over a recording, sample by sample (same code path).

    ``stamps`` (N,) s, ``gyro`` (N, 3) rad/s, ``accel`` (N, 3) m/s². Rejected samples repeat the
    previous estimate (NaN before the first accepted one).
    """
    t = np.asarray(stamps, dtype=float).reshape(-1)
    g = np.asarray(gyro, dtype=float).reshape(-1, 3)
    a = np.asarray(accel, dtype=float).reshape(-1, 3)
    if not len(t) == len(g) == len(a):
        raise ValueError(f"length mismatch: stamps {len(t)}, gyro {len(g)}, accel {len(a)}")
    est = AttitudeEstimator(params)
    n = len(t)
    q = np.empty((n, 4))
    cov = np.empty((n, 3, 3))
    biases = np.empty((n, 3))
    outcomes: list[Outcome] = []
    nan4 = (math.nan,) * 4
    nan3 = (math.nan,) * 3
    update = est.update
    filt = est._filter
    # Chunks bound the memory of the per-sample Python objects on long recordings.
    for start in range(0, n, _BATCH_CHUNK):
        stop = min(n, start + _BATCH_CHUNK)
        quats: list[tuple[float, ...]] = []
        bias: list[tuple[float, ...]] = []
        snaps: list[tuple | None] = []
        for ti, (gx, gy, gz), (ax, ay, az) in zip(t[start:stop].tolist(), g[start:stop].tolist(),
                                                  a[start:stop].tolist(), strict=True):
            outcomes.append(update(ti, gx, gy, gz, ax, ay, az))
            if est.initialised:
                quats.append(est._out)
                bias.append(est._bias)
                snaps.append((filt.P, est._acc))
            else:
                quats.append(nan4)
                bias.append(nan3)
                snaps.append(None)
        q[start:stop] = quats
        biases[start:stop] = bias
        cov[start:stop] = filt.attitude_covariances(snaps)
    if est.params.world_frame == "ned":
        q = np.stack(_enu_to_ned(*q.T), axis=-1)
        cov = _covariance_enu_to_ned(cov)
    return BatchResult(q, cov, outcomes, biases)

"""9D heading: magnetometer samples matched to the state, one heading update per interval.

:class:`HeadingFusion` is a mixin of :class:`~.estimator.AttitudeEstimator`, like
:class:`~.propagation.StatePropagation`: it works on the same instance. Conventions as in
:mod:`.estimator` (``q`` sensor → ENU, world-frame error ``δθ``); the field-only parts
(disturbance detector, latency regression, status) are in :mod:`.magnetometer`.

Per magnetometer sample (:meth:`HeadingFusion.update_magnetometer`, scalar maths)
------------------------------------------------------------------------------
1. Checks of the sample alone, each with a :class:`~.outcome.MagOutcome` reason; hard-iron
   offset subtracted. A sample that passes waits in a queue (``mag_queued``, kept in stamp
   order) until the first IMU sample stamped later than ``t_mag + mag_hold`` comes to
   :meth:`update`, and is judged there, before that IMU sample's step
   (:meth:`HeadingFusion._release_magnetometer`). Its
   place among the IMU samples therefore follows from the stamps alone, not from when it was
   handed over: a node that receives it up to ``mag_hold`` late (two subscriptions, another
   driver) or early computes exactly what the offline batch computes. A sample stamped ahead
   of the IMU stream waits until the stream gets there; at most :data:`MAX_QUEUED` wait, and
   beyond that the one stamped latest is judged at once (``mag_ahead`` unless the IMU caught
   up).
2. Matching by stamp: ``d = t_mag − t_state`` (``≥ −mag_hold`` for a sample that waited).
   Within the window ``W = max(mag_max_offset, τ̂)`` (``τ̂`` the observed IMU interval) the
   sample is used, else it is ``mag_stale`` (behind) or ``mag_ahead``.
3. World-frame field at the sample's true time ``t_mag − L`` (``L`` the magnetometer latency):
   ``q(t_s + e) = q ⊗ exp(½ ω e)`` with ``e = d − L`` and ``ω`` the last bias-corrected rate, so
   ``m_w = R(q) Rot(ω e) m`` (Rodrigues, exact for a constant rate).
4. Latency regression (``mag_latency_estimate``, ≤ 100 Hz) on ``m_w + L u``, ``u = R(q)ω × m_w``.
5. Disturbance detector on ``|m_w|`` and the dip; a trusted sample is added to the interval's
   sum ``m̄`` and the time ``T`` it covers.

Per correction interval (:meth:`HeadingFusion._correct_heading`, after the gravity update)
----------------------------------------------------------------------------------------
``m̄`` was rotated with ``q`` before the gravity correction ``c``; it is turned by ``c``. The
measurement is the azimuth error ``z = wrap(atan2(m̄_x, m̄_y) − α₀)`` (``α₀ = declination``).
A true field ``m̄ + δθ × m̄`` must have azimuth ``α₀``; to first order
``z = hᵀx + v``, ``h = (h_x, h_y, 1, 0, 0, 0)``, ``(h_x, h_y) = −m̄_z (m̄_x, m̄_y) / |m̄_h|²``
(a tilt error perpendicular to the field shifts the azimuth by ``tan(dip)``), noise
``r = mag_heading_noise² / T``. :meth:`.ekf.GravityEkf.update_heading` fuses it with the gain
restricted to δθ_z, and the correction ``ψ`` is applied as a rotation about world z: ``q ←
R_z(ψ) ⊗ q``, the gravity low-pass stages and shock responses turned with it, and the
covariance's reset Jacobian ``P ← G P Gᵀ``, ``G = diag(R_z(ψ), I)``
(:meth:`.ekf.GravityEkf.rotate_heading`).

Why the magnetometer never tilts: (1) ``R(R_z q)ᵀ e_z = R(q)ᵀ R_zᵀ e_z = R(q)ᵀ e_z``, the
tilt is exactly unchanged; (2) ``K_b = 0``, the bias is not touched; (3) only row/column z of
``P`` change, and the tilt/bias block only turns with the frame under ``G``; (4) that block never
reads row/column z later (:mod:`.ekf`), and the 6D filter is equivariant under world-z
rotations of all its world-frame states. Only second-order effects remain (the gravity
update's own δθ_z is composed with its tilt part).

The prior ``σ_ψ = π`` makes the first fusion (gain ≈ 1) the heading alignment; after a
re-initialisation ``P_zz`` is ``π²`` again and the next fusion re-aligns. Once aligned, the
heading variance also grows by ``heading_rotation_noise² · |Δψ|`` per interval (``Δψ`` the turn
about the vertical: gyro scale-factor and misalignment errors). Without magnetometer samples
none of this runs: the 6D results are bit for bit those without this module.
"""

from __future__ import annotations

import math
from bisect import insort
from collections import deque

from attitude_estimator.core.interval import LowPass
from attitude_estimator.core.magnetometer import (
    DisturbanceDetector,
    LatencyEstimator,
    MagnetometerStatus,
    MagState,
    expected_azimuth,
    wrap_angle,
)
from attitude_estimator.core.outcome import MAG_CORE_OUTCOMES, MagOutcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.core.scalar import multiply, rotate

MAX_SAMPLE_SPAN = 0.25
"""s: the longest time one magnetometer sample stands for in ``T`` (a gap counts no more)."""
MAX_QUEUED = 64
"""Samples that may wait at once; beyond, the one stamped latest is judged at once (a stopped
IMU stream, or stamps far in the future)."""
MIN_HORIZONTAL = 1e-4
"""``|m̄_h|² / |m̄|²`` below which the field is too vertical for a heading (magnetic poles)."""
_NO_FIELD = (0.0, 0.0, 0.0, 0.0)
_USED, _LEARNING, _DISTURBED = MagOutcome.USED, MagOutcome.LEARNING, MagOutcome.DISTURBED


class HeadingFusion:
    """Magnetometer heading of the estimator (attributes of ``AttitudeEstimator`` used)."""

    # ------------------------------------------------------------------ set-up (hooks)
    def _start_heading(self) -> None:
        """Counters and the field-only parts (from ``__init__``, before ``reset``)."""
        self.mag_counts: dict[str, int] = {o.value: 0 for o in MAG_CORE_OUTCOMES}
        self.mag_fusions = 0  # heading updates of the EKF
        self._mag_queue: deque[tuple[float, float, float, float, int]] = deque()
        self._mag_calls = 0  # update_magnetometer calls: the sequence number of a sample
        self.mag_log: list[tuple[int, MagOutcome]] | None = None
        """When a list: ``(sequence number, outcome)`` of every sample as it is decided
        (:func:`~.batch.estimate_batch` uses it for ``mag_outcomes``)."""
        self._mag_detector = DisturbanceDetector(self.params)
        self._mag_latency = LatencyEstimator(self.params)
        self._configure_heading(self.params)

    def _configure_heading(self, p: EstimatorParameters) -> None:
        """Derived constants (on construction and ``set_parameters``)."""
        self._mag_on = p.use_mag and p.use_ekf
        self._mag_bias = (p.mag_bias_x, p.mag_bias_y, p.mag_bias_z)
        self._mag_min2 = p.mag_min_field * p.mag_min_field
        self._mag_max2 = p.mag_max_field * p.mag_max_field
        self._mag_window = p.mag_max_offset
        self._mag_hold = p.mag_hold
        self._mag_azimuth = expected_azimuth(p)
        self._mag_r = p.mag_heading_noise ** 2
        self._mag_gate = p.mag_innovation_gate
        self._rotation_noise2 = p.heading_rotation_noise ** 2
        self._mag_timeout = p.mag_timeout
        self._mag_detector.configure(p)
        self._mag_latency.configure(p)

    def _reset_heading(self) -> None:
        """Nothing learnt, no sample seen (from ``reset``; counters are kept)."""
        self._mag_detector.reset()
        self._mag_latency.reset()
        self._mag_active = False  # a sample was matched since the reset: corrections look
        self._mag_innovation = math.nan
        self._mag_seen: float | None = None  # state stamp at the last sample received
        self._mag_matched: float | None = None  # state stamp at the last sample matched
        self._mag_last: MagOutcome | None = None
        self._mag_queue.clear()  # stamps of before a reset never match again
        self._restart_heading()

    def _restart_heading(self) -> None:
        """A new interval sum and an unknown heading (on (re)initialisation: ``P_zz = π²``)."""
        self._mag_sum = _NO_FIELD
        self._heading_known = False
        self._heading_reference = self._q  # q after the last heading step (rotation noise)

    # ------------------------------------------------------------------ per sample
    def update_magnetometer(self, stamp: float, mx: float, my: float, mz: float) -> MagOutcome:
        """Feed one magnetometer sample: stamp (s), field (T, sensor frame, uncalibrated).

        Checked at once (a rejection is returned and counted); a sample that passes is
        ``mag_queued`` and judged at the IMU sample that passes ``stamp + mag_hold`` (module
        docstring): matched by stamp, taken to the world frame at its own time and judged by
        the disturbance detector; a trusted one becomes part of the heading measurement at the
        next correction. Never waits and never touches the IMU path: without calls to this
        method the estimator is the 6D one, bit for bit.
        """
        self._mag_seen = self._stamp
        sequence = self._mag_calls
        self._mag_calls = sequence + 1
        if not self._mag_on:
            return self._mag_decided(MagOutcome.DISABLED, sequence)
        check = stamp + mx + my + mz
        if check - check != 0.0 and not all(math.isfinite(v) for v in (stamp, mx, my, mz)):
            return self._mag_decided(MagOutcome.NON_FINITE, sequence)
        if stamp <= 0.0:
            return self._mag_decided(MagOutcome.ZERO_STAMP if stamp == 0.0
                                     else MagOutcome.INVALID_STAMP, sequence)
        if mx == 0.0 and my == 0.0 and mz == 0.0:
            return self._mag_decided(MagOutcome.ZERO, sequence)
        bx, by, bz = self._mag_bias
        mx -= bx
        my -= by
        mz -= bz
        n2 = mx * mx + my * my + mz * mz
        if not self._mag_min2 <= n2 <= self._mag_max2:
            return self._mag_decided(MagOutcome.RANGE, sequence)
        queue = self._mag_queue  # in stamp order: each waits for its own stamp only
        entry = (stamp, mx, my, mz, sequence)
        if not queue or stamp >= queue[-1][0]:
            queue.append(entry)  # the usual case: in order
        else:
            insort(queue, entry)
        if len(queue) > MAX_QUEUED:  # the one farthest ahead is judged now (mag_ahead)
            self._judge_magnetometer(*queue.pop())
        return MagOutcome.QUEUED

    def _release_magnetometer(self, stamp: float) -> None:
        """Judge the queued samples stamped before ``stamp − mag_hold`` (``stamp`` the IMU
        sample about to be used; from :meth:`update`, before its step)."""
        queue = self._mag_queue
        due = stamp - self._mag_hold
        while queue and queue[0][0] < due:
            self._judge_magnetometer(*queue.popleft())

    def _judge_magnetometer(self, stamp: float, mx: float, my: float, mz: float,
                            sequence: int) -> None:
        """Match one calibrated sample that passed the checks to the state now."""
        if not self.initialised:
            self._mag_decided(MagOutcome.NO_ESTIMATE, sequence)
            return
        d = stamp - self._stamp
        window = self._mag_window
        interval = self._gate.interval
        if interval is not None and interval > window:
            window = interval
        if d > window:
            self._mag_decided(MagOutcome.AHEAD, sequence)
            return
        if d < -window:
            self._mag_decided(MagOutcome.STALE, sequence)
            return
        outcome = self._match_field(stamp, d, mx, my, mz)
        self._mag_decided(outcome, sequence)

    def _mag_decided(self, outcome: MagOutcome, sequence: int) -> MagOutcome:
        """Count the decided ``outcome`` of sample ``sequence`` (and log it); returns it."""
        self.mag_counts[outcome.value] += 1
        self._mag_last = outcome
        if self.mag_log is not None:
            self.mag_log.append((sequence, outcome))
        return outcome

    def _interval_rate(self) -> tuple[float, float, float]:
        """The mean raw rate (rad/s) of the correction interval so far
        (``gyro_sampling="interval_mean"``: each sample is already a mean over its own step), or
        right after a correction the last sample's."""
        m = self._motion
        if m.count:
            inv = 1.0 / m.count
            return (m.gyro_x * inv, m.gyro_y * inv, m.gyro_z * inv)
        return self._previous_rate

    def _match_field(self, stamp: float, d: float, mx: float, my: float,
                     mz: float) -> MagOutcome:
        """World-frame field of one calibrated, matched sample → detector → interval sum."""
        if self._mean_of_ends:  # the body rate at the state's stamp: the last sample's
            gx, gy, gz = self._previous_rate
        else:  # interval means: the interval's mean so far
            gx, gy, gz = self._interval_rate()
        bx, by, bz = self._bias
        wx = gx - bx
        wy = gy - by
        wz = gz - bz
        w2 = wx * wx + wy * wy + wz * wz
        latency = self._mag_latency.latency
        e = d - latency  # the sample's true time, relative to the state
        if e != 0.0 and w2 > 1e-24:  # Rot(ω e) m by Rodrigues (constant rate)
            w = math.sqrt(w2)
            c = math.cos(w * e)
            s = math.sin(w * e) / w
            k = (1.0 - c) / w2 * (wx * mx + wy * my + wz * mz)
            cx = wy * mz - wz * my
            cy = wz * mx - wx * mz
            cz = wx * my - wy * mx
            mx, my, mz = (c * mx + s * cx + k * wx, c * my + s * cy + k * wy,
                          c * mz + s * cz + k * wz)
        q = self._q
        ex, ey, ez = rotate(*q, mx, my, mz)  # the field in the world frame
        detector = self._mag_detector
        estimator = self._mag_latency
        if estimator.enabled and detector.trusted and stamp >= estimator.next_stamp:
            ox, oy, oz = rotate(*q, wx, wy, wz)  # ω in the world frame
            ux = oy * ez - oz * ey
            uy = oz * ex - ox * ez
            uz = ox * ey - oy * ex
            estimator.step(stamp, ex + latency * ux, ey + latency * uy, ez + latency * uz,
                           ux, uy, uz)
        n = math.sqrt(ex * ex + ey * ey + ez * ez)
        s = -ez / n if n > 0.0 else 0.0
        dip = math.asin(s if -1.0 <= s <= 1.0 else math.copysign(1.0, s))
        dt = detector.step(stamp, n, dip, w2)
        self._mag_matched = self._stamp
        self._mag_active = True
        if not detector.trusted:
            return _DISTURBED if detector.learnt else _LEARNING
        sx, sy, sz, span = self._mag_sum
        self._mag_sum = (sx + ex, sy + ey, sz + ez,
                         span + (dt if dt < MAX_SAMPLE_SPAN else MAX_SAMPLE_SPAN))
        return _USED

    # ------------------------------------------------------------------ per correction
    def _correct_heading(self, q_before: tuple[float, float, float, float]) -> None:
        """After the gravity correction of an interval (``q_before``: ``q`` before it): turn
        the field sum by that correction, grow the heading variance by the turn, fuse."""
        q = self._q
        sx, sy, sz, span = self._mag_sum
        self._mag_sum = _NO_FIELD
        if span > 0.0 and q is not q_before:  # c = q ⊗ q_before*
            bw, bx, by, bz = q_before
            sx, sy, sz = rotate(*multiply(*q, bw, -bx, -by, -bz), sx, sy, sz)
        if self._heading_known and self._rotation_noise2 > 0.0:
            rw, rx, ry, rz = self._heading_reference
            dw, _, _, dz = multiply(*q, rw, -rx, -ry, -rz)  # world-frame turn since then
            turn = 2.0 * math.atan2(abs(dz), abs(dw))  # its twist about the vertical (rad)
            self._filter.add_heading_variance(self._rotation_noise2 * turn)
        if span > 0.0 and self._mag_on:
            self._fuse_heading(sx, sy, sz, span)
        self._heading_reference = self._q

    def _fuse_heading(self, sx: float, sy: float, sz: float, span: float) -> None:
        """One heading update from the world-frame field sum ``m̄`` covering ``span`` s."""
        h2 = sx * sx + sy * sy
        if h2 <= MIN_HORIZONTAL * (h2 + sz * sz):
            return
        z = wrap_angle(math.atan2(sx, sy) - self._mag_azimuth)
        psi, _ = self._filter.update_heading(z, -sz * sx / h2, -sz * sy / h2,
                                             self._mag_r / span, self._mag_gate)
        self._mag_innovation = z
        self.mag_fusions += 1
        self._heading_known = True
        self._rotate_heading(psi)

    def _rotate_heading(self, psi: float) -> None:
        """Turn the estimate by ``psi`` (rad) about world z: ``q ← R_z(ψ) ⊗ q``, every
        world-frame state with it, and the covariance by the reset Jacobian."""
        ch, sh = math.cos(0.5 * psi), math.sin(0.5 * psi)
        qw, qx, qy, qz = self._q
        rw, rx, ry, rz = ch * qw - sh * qz, ch * qx - sh * qy, ch * qy + sh * qx, ch * qz + sh * qw
        inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        self._q = q = (rw * inv, rx * inv, ry * inv, rz * inv)
        self._out = multiply(*q, *self._latency_rotation)
        c, s = math.cos(psi), math.sin(psi)
        lp = self._low_pass
        self._low_pass = LowPass(c * lp.x1 - s * lp.y1, s * lp.x1 + c * lp.y1, lp.z1,
                                 c * lp.x2 - s * lp.y2, s * lp.x2 + c * lp.y2, lp.z2)
        about_z = (ch, 0.0, 0.0, sh)
        self._shocks.rotate(about_z, about_z)
        self._filter.rotate_heading(c, s)

    # ------------------------------------------------------------------ status
    def magnetometer_status(self) -> MagnetometerStatus:
        """What the magnetometer is doing now, for diagnostics (:class:`.MagnetometerStatus`).

        ``state`` (:class:`.MagState`): ``off`` (``use_mag`` false); ``missing`` (no sample
        for ``mag_timeout`` of IMU time: the estimate is 6D, the heading drifts with the
        gyro); ``used`` / ``disturbed`` / ``learning`` (the detector's verdict on the last
        matched sample); ``stale`` (samples arrive but none matched for ``mag_timeout``,
        their stamps are off) or ``invalid`` (they fail the checks).
        """
        detector = self._mag_detector
        now = self._stamp
        timeout = self._mag_timeout
        if not self._mag_on:
            state = MagState.OFF
        elif self._mag_seen is None or now - self._mag_seen > timeout:
            state = MagState.MISSING
        elif not self.initialised or self._mag_last is MagOutcome.NO_ESTIMATE:
            state = MagState.LEARNING
        elif self._mag_matched is not None and now - self._mag_matched <= timeout:
            state = (MagState.USED if detector.trusted else
                     MagState.DISTURBED if detector.learnt else MagState.LEARNING)
        elif self._mag_last in (MagOutcome.STALE, MagOutcome.AHEAD):
            state = MagState.STALE
        else:
            state = MagState.INVALID
        learnt = detector.learnt
        return MagnetometerStatus(
            state, detector.norm, detector.dip,
            detector.reference_norm if learnt else math.nan,
            detector.reference_dip if learnt else math.nan,
            self._mag_latency.latency, self.mag_fusions, self._mag_innovation,
            dict(self.mag_counts))

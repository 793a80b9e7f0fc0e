"""9D heading: magnetometer samples matched to the state, one heading update per interval.

:class:`HeadingFusion` is a part of :class:`~.estimator.AttitudeEstimator` that owns the
magnetometer's state (queue, learnt field, latency, the interval's field sum); the estimator
hands it the state it needs (:class:`StateNow`) and applies the heading corrections it returns.
Conventions as in :mod:`.estimator` (``q`` sensor → ENU, world-frame error ``δθ``); the
field-only parts (disturbance detector, latency regression, status) are in
:mod:`.magnetometer`.

Per magnetometer sample (:meth:`HeadingFusion.receive`, scalar maths)
--------------------------------------------------------------------
1. Checks of the sample alone, each with a :class:`~.outcome.MagOutcome` reason; hard-iron
   offset subtracted. A sample that passes waits in a queue (``mag_queued``, kept in stamp
   order) until the first IMU sample stamped later than ``t_mag + mag_hold`` comes to
   :meth:`update`, and is judged there, before that IMU sample's step
   (:meth:`HeadingFusion.release`). Its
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

Per correction interval (:meth:`HeadingFusion.correct`, after the gravity update)
-------------------------------------------------------------------------------
``m̄`` was rotated with ``q`` before the gravity correction ``c``; it is turned by ``c``. The
measurement is the azimuth error ``z = wrap(atan2(m̄_x, m̄_y) − α₀)`` (``α₀ = declination``).
A true field ``m̄ + δθ × m̄`` must have azimuth ``α₀``; to first order
``z = hᵀx + v``, ``h = (h_x, h_y, 1, 0, 0, 0)``, ``(h_x, h_y) = −m̄_z (m̄_x, m̄_y) / |m̄_h|²``
(a tilt error perpendicular to the field shifts the azimuth by ``tan(dip)``), noise
``r = mag_heading_noise² / T``. :meth:`.ekf.GravityEkf.update_heading` fuses it with the gain
restricted to δθ_z, and the estimator applies the correction ``ψ`` as a rotation about world
z: ``q ← R_z(ψ) ⊗ q``, the gravity low-pass stages and shock responses turned with it, and the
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
from typing import NamedTuple

from attitude_estimator.core.ekf import GravityEkf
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
from attitude_estimator.core.scalar import Quaternion, Vector, multiply, rotate

MAX_SAMPLE_SPAN = 0.25
"""s: the longest time one magnetometer sample stands for in ``T`` (a gap counts no more)."""
MAX_QUEUED = 64
"""Samples that may wait at once; beyond, the one stamped latest is judged at once (a stopped
IMU stream, or stamps far in the future)."""
MIN_HORIZONTAL = 1e-4
"""``|m̄_h|² / |m̄|²`` below which the field is too vertical for a heading (magnetic poles)."""
_NO_FIELD = (0.0, 0.0, 0.0, 0.0)
_USED, _LEARNING, _DISTURBED = MagOutcome.USED, MagOutcome.LEARNING, MagOutcome.DISTURBED

Queued = tuple[float, float, float, float, int]
"""A sample waiting for the IMU stream: stamp (s), calibrated field (T), sequence number."""


class StateNow(NamedTuple):
    """The estimator's state that a magnetometer sample is matched against.

    ``initialised``; ``stamp`` (s) of the state; ``q`` sensor → ENU; ``bias`` (rad/s);
    ``rate`` the raw body rate at the state's stamp (rad/s; for interval means, the mean of the
    correction interval so far); ``interval`` the observed IMU sample interval (s) or None.
    """

    initialised: bool
    stamp: float
    q: Quaternion
    bias: Vector
    rate: Vector
    interval: float | None


class HeadingFusion:
    """The magnetometer heading of the estimator (module docstring).

    ``oldest`` is the stamp of the first queued sample (``inf`` with none) and ``hold`` is
    ``mag_hold``: an IMU sample stamped after ``oldest + hold`` releases it (:meth:`release`).
    ``active`` once a sample was matched since the reset: the corrections look at the
    heading. ``reference`` is ``q`` after the last heading step (the turn since then grows the
    heading variance).
    """

    def __init__(self, params: EstimatorParameters) -> None:
        self.counts: dict[str, int] = {o.value: 0 for o in MAG_CORE_OUTCOMES}
        self.fusions = 0  # heading updates of the EKF
        self._queue: deque[Queued] = deque()
        self.oldest = math.inf
        self._calls = 0  # samples received: the sequence number of the next one
        self.log: list[tuple[int, MagOutcome]] | None = None
        """When a list: ``(sequence number, outcome)`` of every sample as it is decided
        (:func:`~.batch.estimate_batch` uses it for ``mag_outcomes``)."""
        self._detector = DisturbanceDetector(params)
        self._latency = LatencyEstimator(params)
        self.configure(params)

    def configure(self, p: EstimatorParameters) -> None:
        """Derived constants (on construction and ``set_parameters``)."""
        self.on = p.use_mag and p.use_ekf
        self._bias = (p.mag_bias_x, p.mag_bias_y, p.mag_bias_z)
        self._min2 = p.mag_min_field * p.mag_min_field
        self._max2 = p.mag_max_field * p.mag_max_field
        self._window = p.mag_max_offset
        self.hold = p.mag_hold
        self._azimuth = expected_azimuth(p)
        self._r = p.mag_heading_noise ** 2
        self._gate = p.mag_innovation_gate
        self._rotation_noise2 = p.heading_rotation_noise ** 2
        self._timeout = p.mag_timeout
        self._mean_of_ends = p.gyro_sampling == "instantaneous"
        self._detector.configure(p)
        self._latency.configure(p)

    def reset(self, q: Quaternion) -> None:
        """Nothing learnt, no sample seen (an estimator reset; counters are kept)."""
        self._detector.reset()
        self._latency.reset()
        self.active = False
        self._innovation = math.nan
        self._seen: float | None = None  # state stamp at the last sample received
        self._matched: float | None = None  # state stamp at the last sample matched
        self._last: MagOutcome | None = None
        self._queue.clear()  # stamps of before a reset never match again
        self.oldest = math.inf
        self.restart(q)

    def restart(self, q: Quaternion) -> None:
        """A new interval sum and an unknown heading (on (re)initialisation at ``q``:
        ``P_zz = π²``)."""
        self._sum = _NO_FIELD
        self._known = False
        self.reference = q

    # ------------------------------------------------------------------ per sample
    def receive(self, stamp: float, mx: float, my: float, mz: float,
                now: StateNow) -> MagOutcome:
        """One magnetometer sample: stamp (s), field (T, sensor frame, uncalibrated).

        Checked at once (a rejection is returned and counted); a sample that passes is queued
        (``mag_queued``) until the IMU stream passes ``stamp + mag_hold`` (:meth:`release`).
        """
        self._seen = now.stamp
        sequence = self._calls
        self._calls = sequence + 1
        rejected = self._check(stamp, mx, my, mz)
        if rejected is not None:
            return self._decided(rejected, sequence)
        bx, by, bz = self._bias
        queue = self._queue  # in stamp order: each waits for its own stamp only
        entry = (stamp, mx - bx, my - by, mz - bz, sequence)
        if not queue or stamp >= queue[-1][0]:
            queue.append(entry)  # the usual case: in order
        else:
            insort(queue, entry)
        if len(queue) > MAX_QUEUED:  # the one farthest ahead is judged now (mag_ahead)
            self._judge(*queue.pop(), now)
        self.oldest = queue[0][0]
        return MagOutcome.QUEUED

    def _check(self, stamp: float, mx: float, my: float, mz: float) -> MagOutcome | None:
        """The reason to reject a sample on its own, or None."""
        if not self.on:
            return MagOutcome.DISABLED
        check = stamp + mx + my + mz
        if check - check != 0.0 and not all(math.isfinite(v) for v in (stamp, mx, my, mz)):
            return MagOutcome.NON_FINITE
        if stamp <= 0.0:
            return MagOutcome.ZERO_STAMP if stamp == 0.0 else MagOutcome.INVALID_STAMP
        if mx == 0.0 and my == 0.0 and mz == 0.0:
            return MagOutcome.ZERO
        bx, by, bz = self._bias
        mx -= bx
        my -= by
        mz -= bz
        if not self._min2 <= mx * mx + my * my + mz * mz <= self._max2:
            return MagOutcome.RANGE
        return None

    def release(self, stamp: float, now: StateNow) -> None:
        """Judge the queued samples stamped before ``stamp − mag_hold`` against ``now``
        (``stamp`` the IMU sample about to be used; called before its step)."""
        queue = self._queue
        due = stamp - self.hold
        while queue and queue[0][0] < due:
            self._judge(*queue.popleft(), now)
        self.oldest = queue[0][0] if queue else math.inf

    def _judge(self, stamp: float, mx: float, my: float, mz: float, sequence: int,
               now: StateNow) -> None:
        """Match one calibrated sample that passed the checks to the state ``now``."""
        if not now.initialised:
            self._decided(MagOutcome.NO_ESTIMATE, sequence)
            return
        d = stamp - now.stamp
        window = self._window
        interval = now.interval
        if interval is not None and interval > window:
            window = interval
        if d > window:
            self._decided(MagOutcome.AHEAD, sequence)
            return
        if d < -window:
            self._decided(MagOutcome.STALE, sequence)
            return
        self._decided(self._match(stamp, d, mx, my, mz, now), sequence)

    def _decided(self, outcome: MagOutcome, sequence: int) -> MagOutcome:
        """Count the decided ``outcome`` of sample ``sequence`` (and log it); returns it."""
        self.counts[outcome.value] += 1
        self._last = outcome
        if self.log is not None:
            self.log.append((sequence, outcome))
        return outcome

    def _match(self, stamp: float, d: float, mx: float, my: float, mz: float,
               now: StateNow) -> MagOutcome:
        """World-frame field of one calibrated sample ``d`` s after the state → latency
        regression → detector → interval sum."""
        gx, gy, gz = now.rate
        bx, by, bz = now.bias
        wx = gx - bx
        wy = gy - by
        wz = gz - bz
        w2 = wx * wx + wy * wy + wz * wz
        latency = self._latency.latency
        e = d - latency  # the sample's true time, relative to the state
        if e != 0.0 and w2 > 1e-24:  # Rot(ω e) m by Rodrigues (constant rate)
            mx, my, mz = _turned(mx, my, mz, wx, wy, wz, w2, e)
        q = now.q
        ex, ey, ez = rotate(*q, mx, my, mz)  # the field in the world frame
        detector = self._detector
        estimator = self._latency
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
        self._matched = now.stamp
        self.active = True
        if not detector.trusted:
            return _DISTURBED if detector.learnt else _LEARNING
        sx, sy, sz, span = self._sum
        self._sum = (sx + ex, sy + ey, sz + ez,
                     span + (dt if dt < MAX_SAMPLE_SPAN else MAX_SAMPLE_SPAN))
        return _USED

    # ------------------------------------------------------------------ per correction
    def correct(self, q_before: Quaternion, q: Quaternion, ekf: GravityEkf) -> float | None:
        """After the gravity correction of an interval turned ``q_before`` into ``q``: turn the
        field sum by that correction, grow the heading variance by the turn since
        :attr:`reference`, fuse. Returns the heading correction ψ (rad about world z) for the
        estimator to apply, or None. (The estimator then sets :attr:`reference`.)"""
        sx, sy, sz, span = self._sum
        self._sum = _NO_FIELD
        if span > 0.0 and q is not q_before:  # c = q ⊗ q_before*
            bw, bx, by, bz = q_before
            sx, sy, sz = rotate(*multiply(*q, bw, -bx, -by, -bz), sx, sy, sz)
        if self._known and self._rotation_noise2 > 0.0:
            rw, rx, ry, rz = self.reference
            dw, _, _, dz = multiply(*q, rw, -rx, -ry, -rz)  # world-frame turn since then
            turn = 2.0 * math.atan2(abs(dz), abs(dw))  # its twist about the vertical (rad)
            ekf.add_heading_variance(self._rotation_noise2 * turn)
        if span > 0.0 and self.on:
            return self._fuse(sx, sy, sz, span, ekf)
        return None

    def _fuse(self, sx: float, sy: float, sz: float, span: float,
              ekf: GravityEkf) -> float | None:
        """One heading update from the world-frame field sum ``m̄`` covering ``span`` s; the
        correction ψ (rad), or None when the field is too vertical."""
        h2 = sx * sx + sy * sy
        if h2 <= MIN_HORIZONTAL * (h2 + sz * sz):
            return None
        z = wrap_angle(math.atan2(sx, sy) - self._azimuth)
        psi, _ = ekf.update_heading(z, -sz * sx / h2, -sz * sy / h2, self._r / span,
                                    self._gate)
        self._innovation = z
        self.fusions += 1
        self._known = True
        return psi

    # ------------------------------------------------------------------ status
    def status(self, now: float, initialised: bool) -> MagnetometerStatus:
        """What the magnetometer is doing at the state stamp ``now`` (s), for diagnostics.

        ``state`` (:class:`.MagState`): ``off`` (``use_mag`` false); ``missing`` (no sample
        for ``mag_timeout`` of IMU time: the estimate is 6D, the heading drifts with the
        gyro); ``used`` / ``disturbed`` / ``learning`` (the detector's verdict on the last
        matched sample); ``stale`` (samples arrive but none matched for ``mag_timeout``,
        their stamps are off) or ``invalid`` (they fail the checks).
        """
        detector = self._detector
        learnt = detector.learnt
        return MagnetometerStatus(
            self._state(now, initialised), detector.norm, detector.dip,
            detector.reference_norm if learnt else math.nan,
            detector.reference_dip if learnt else math.nan,
            self._latency.latency, self.fusions, self._innovation, dict(self.counts))

    def _state(self, now: float, initialised: bool) -> MagState:
        detector = self._detector
        timeout = self._timeout
        if not self.on:
            return MagState.OFF
        if self._seen is None or now - self._seen > timeout:
            return MagState.MISSING
        if not initialised or self._last is MagOutcome.NO_ESTIMATE:
            return MagState.LEARNING
        if self._matched is not None and now - self._matched <= timeout:
            return (MagState.USED if detector.trusted else
                    MagState.DISTURBED if detector.learnt else MagState.LEARNING)
        if self._last in (MagOutcome.STALE, MagOutcome.AHEAD):
            return MagState.STALE
        return MagState.INVALID

    @property
    def queued(self) -> int:
        """Samples waiting for the IMU stream."""
        return len(self._queue)


def _turned(mx: float, my: float, mz: float, wx: float, wy: float, wz: float, w2: float,
            e: float) -> Vector:
    """``Rot(ω e) m``: the field ``m`` turned by the body rate ``ω`` (rad/s, ``w2 = |ω|²``)
    over ``e`` s (Rodrigues; exact for a constant rate)."""
    w = math.sqrt(w2)
    c = math.cos(w * e)
    s = math.sin(w * e) / w
    k = (1.0 - c) / w2 * (wx * mx + wy * my + wz * mz)
    cx = wy * mz - wz * my
    cy = wz * mx - wx * mz
    cz = wx * my - wy * mx
    return (c * mx + s * cx + k * wx, c * my + s * cy + k * wy, c * mz + s * cz + k * wz)

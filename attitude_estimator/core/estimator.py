"""Causal 6D attitude estimator: gyro integration + error-state EKF on gravity (the hot path).

State and conventions
---------------------
* ``q`` (w, x, y, z): unit quaternion, sensor → world, internally always ENU (gravity reaction
  along +z); the output world frame is one entry of :mod:`.frames` (``r ⊗ q``).
* Body rates multiply on the right: ``q_{k+1} = q_k ⊗ exp(½ (ω_k − b) Δt_k)`` (paper eq 1.10),
  or ``normalise(q_k + ½ q_k ⊗ (ω_k − b) Δt_k)`` (eq 1.9, ``integrator="first_order"``).
  There ``ω_k`` stands for the step's rate: the mean of the instantaneous rate over the step
  (trapezoid plus the curvature term, ``gyro_interpolation``) or the sample itself
  (``gyro_sampling = interval_mean``); with ``gyro_coning`` the step's rotation vector also
  gets the second-order (coning) term ``(Δt_k²/12) (ω_{k−1} − b) × (ω_k − b)`` of the samples.
* Error state ``x = (δθ, δb)``: world-frame attitude error (``q_true = exp(½δθ) ⊗ q``, rad) and
  gyro-bias error (rad/s). Because δθ lives in the world frame, the isotropic gyro noise enters
  as ``Q_θθ = σ_g² T I`` over an interval ``T`` and ``δθ̇ = −R(q) δb``, so the transition over
  a correction interval is ``F = [[I, −M], [0, I]]`` with ``M = Σ_k R(q_k) Δt_k``, summed per
  sample in :class:`.interval.TransitionSums`.

Gravity measurement (VQF's almost-inertial low-pass)
----------------------------------------------------
Each accelerometer sample is rotated into the world frame with the current gyro-propagated
orientation and low-pass filtered there (:mod:`.gravity`: second order, Butterworth by
default, DC delay ``accel_lowpass_tau``; a running mean during ``init_time`` after
(re)initialisation). Linear accelerations that average out over ``τ`` cancel, while gravity
stays put. The filter's corrections rotate the low-pass states along with ``q`` (as VQF's
``q_acc ⊗ LP(q_gyr ⊗ a)``). The measurement is the horizontal part of the normalised filtered
vector; its content is a weighted mean of past attitude errors, modelled as ``δθ + Λ δb`` (see
:mod:`.ekf`). Shocks and sustained accelerations are taken out of it (:mod:`.gravity`);
corrections are
skipped while one is under way or the interval's mean specific force deviates from ``g`` by
more than ``gate_accel_deviation`` (relative), and soft-gated by the innovation's Mahalanobis
distance (:mod:`.ekf`). Rest detection (:mod:`.rest`) fuses the gyro mean as a direct bias
measurement; :mod:`.realign` recovers from gross errors.

Latency: the reported orientation is ``q ⊗ exp(½ (ω − b) τ_lat)``, the state predicted by the
gyro latency ``gyro_latency`` (sensor filter delay; BROAD's IMU lags its optical reference by
2–3 ms in every trial). The internal state and the covariance are not shifted.

Magnetometer (9D heading): :meth:`AttitudeEstimator.update_magnetometer` matches field samples
to the state by stamp; trusted ones give one heading-only EKF update per correction interval,
applied as a rotation about world z (never roll/pitch or the bias). See :mod:`.heading`.

The parts
---------
:meth:`AttitudeEstimator.update` judges the sample and its stamp, then :meth:`~AttitudeEstimator.
_step` runs the algorithm, calling parts that own their state: :class:`.stamps.StampGate`
(stamp sequencing), :class:`.propagation.StepRate` (the step's rate), the integrator of
:mod:`.propagation` (eq 1.10), :class:`.propagation.OutputPrediction` (the latency),
:class:`.gravity.GravityLowPass` (the gravity low-pass and its shock episodes),
:class:`.ekf.GravityEkf` (the Kalman filter and its :class:`.rest.RestDetector`),
:class:`.realign.GrossErrorMonitor` and :class:`.heading.HeadingFusion`. The estimate itself
(``q``, the bias, the stamp) is the estimator's; the parts return corrections and it applies
them to every world-frame state together.

Per-sample work is pure-Python scalar maths (``math`` on floats; numpy on 3-vectors costs more
than the maths). The Kalman algebra (filterpy) runs only at ``correction_rate``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from attitude_estimator.core.ekf import GravityEkf
from attitude_estimator.core.frames import WorldFrame, world_frame
from attitude_estimator.core.gravity import GravityLowPass
from attitude_estimator.core.heading import HeadingFusion, StateNow
from attitude_estimator.core.interval import (
    NO_MOTION,
    NO_TRANSITION,
    MotionSums,
    TransitionSums,
    add_motion,
    add_step,
)
from attitude_estimator.core.magnetometer import MagnetometerStatus
from attitude_estimator.core.outcome import CORE_OUTCOMES, MagOutcome, Outcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.core.propagation import INTEGRATORS, OutputPrediction, StepRate
from attitude_estimator.core.realign import GrossErrorMonitor
from attitude_estimator.core.scalar import (
    IDENTITY,
    Quaternion,
    Vector,
    half_exp,
    multiply,
    normalised,
    rotate,
    tilt_quaternion,
    turn_about_vertical,
    yaw,
)
from attitude_estimator.core.stamps import CONFIRMED, HOLD, StampGate

_USED, _INITIALISED, _RESET, _GAP = Outcome.USED, Outcome.INITIALISED, Outcome.RESET, Outcome.GAP
_SATURATED, _GYRO_ONLY = Outcome.GYRO_SATURATED, Outcome.GYRO_ONLY
IMPLAUSIBLE_RATE = 10.0
"""× ``max_rate``: a rate norm beyond this is garbage, not a saturated sensor (rejected)."""

Held = tuple[float, float, float, float, float, float, float, bool]
"""A sample whose stamp is out of sequence: stamp, rate, specific force, accelerometer usable."""


class Snapshot(NamedTuple):
    """What one accepted sample left behind, enough to report it later (batch API).

    ``orientation`` (w, x, y, z) sensor → ENU as reported (latency-predicted); ``gyro_bias``
    rad/s; ``P`` the EKF covariance (6×6) at the last correction and ``sums`` the interval
    since, from which :meth:`GravityEkf.attitude_covariances` gives the covariance now.
    """

    orientation: Quaternion
    gyro_bias: Vector
    P: NDArray[np.float64]
    sums: TransitionSums


class AttitudeEstimator:
    """Causal attitude estimator fed one IMU sample at a time (see module docstring); magnetometer
    samples through :meth:`update_magnetometer` (:mod:`.heading`)."""

    def __init__(self, params: EstimatorParameters | None = None) -> None:
        p = params if params is not None else EstimatorParameters()
        self._gate = StampGate(p)
        self._rate = StepRate(p)
        self._output = OutputPrediction(p)
        self._gravity = GravityLowPass(p)
        self._filter = GravityEkf(p)
        self._monitor = GrossErrorMonitor(p)
        self._heading = HeadingFusion(p)
        self._configure(p)
        self.reset()
        self.stamp_outliers = 0  # held stamps that the next sample showed to be outliers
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
        for part in (self._gate, self._rate, self._output, self._gravity, self._monitor,
                     self._heading):
            part.configure(params)
        self._filter.set_parameters(params)
        if switched_on and self.initialised:  # the gravity low-pass was idle: restart it level
            self._gravity.relevel(params.gravity)

    def _configure(self, params: EstimatorParameters) -> None:
        """The estimator's own constants (from the validated parameters)."""
        self.params = p = params
        self._frame = world_frame(p.world_frame).turned(p.yaw_offset)
        self._ekf = p.use_ekf
        self._integrate = INTEGRATORS[p.integrator]
        self._min_a2 = p.min_accel * p.min_accel
        self._max_a2 = p.max_accel * p.max_accel
        self._max_w2 = p.max_rate * p.max_rate
        self._implausible_w2 = (IMPLAUSIBLE_RATE * p.max_rate) ** 2
        self._init_time = p.init_time
        self._correction_interval = 1.0 / p.correction_rate

    # ----------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to uninitialised (identity, zero bias, prior covariance); counts are kept."""
        self.initialised = False
        self.at_rest = False
        self.gating_active = False
        self._stamp = 0.0
        self._held: Held | None = None  # the sample whose stamp is out of sequence
        self._gate.restart()
        self._rate.restart(0.0, 0.0, 0.0)
        self._q = self._out = IDENTITY
        self._output.restart()
        self._bias = (0.0, 0.0, 0.0)
        self._filter.reset()
        self._restart_filters(0.0)
        self._heading.reset(self._q)

    def _restart_filters(self, magnitude: float) -> None:
        """Gravity low-pass (level, ``magnitude`` m/s²), shock-episode and gross-error
        trackers and the interval sums back to their start (on reset and re-alignment)."""
        self._gravity.restart(magnitude)
        self._since_init = 0.0
        self._monitor.restart()
        self._clear_interval()

    def _clear_interval(self) -> None:
        self._transition: TransitionSums = NO_TRANSITION
        self._motion: MotionSums = NO_MOTION

    @property
    def stamp(self) -> float:
        """Stamp (s) of the last sample that reached the state (0 before the first)."""
        return self._stamp

    @property
    def quaternion(self) -> Quaternion:
        """Orientation (w, x, y, z), sensor → world (the ``world_frame`` parameter)."""
        return self._frame.orientation(*self._out)

    @property
    def gyro_bias(self) -> Vector:
        """Estimated gyro bias (rad/s, sensor frame), subtracted from the measured rate."""
        return self._bias

    def covariance(self) -> NDArray[np.float64]:
        """3×3 covariance (rad²) of the orientation error in the world frame, now."""
        return self._frame.covariance(self._filter.attitude_covariance(self._transition))

    @property
    def frame(self) -> WorldFrame:
        """The output world frame (:data:`.frames.WORLD_FRAMES` entry of ``world_frame``,
        turned by ``yaw_offset``)."""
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
        """Feed one sample: stamp (s), body rate (rad/s), specific force (m/s²).

        First the magnetometer samples this stamp passes are judged (9D, :mod:`.heading`).
        Then the sample: non-finite values, a zero or negative stamp and an implausible rate
        reject it; a rate over ``max_rate`` is integrated as measured and flagged
        (:attr:`Outcome.GYRO_SATURATED`); a specific force that is zero or over ``max_accel``
        (free fall, an impact) still propagates with the gyro (:attr:`Outcome.GYRO_ONLY`).
        Then its stamp (:mod:`.stamps`: in sequence, stale, or held until the next sample
        tells an outlier from a jump). Then one step of the algorithm (:meth:`_step`).
        """
        heading = self._heading
        if heading.oldest < stamp - heading.hold:
            heading.release(stamp, self._now())
        # ---- judge the sample
        w2 = gx * gx + gy * gy + gz * gz
        check = stamp + gx + gy + gz + ax + ay + az
        outcome = _USED
        if check - check != 0.0 or stamp <= 0.0 or w2 > self._max_w2:
            outcome = self._judge_sample(stamp, gx, gy, gz, ax, ay, az, w2)
            if outcome is not _USED and outcome is not _SATURATED:
                return self._count(outcome)
        a2 = ax * ax + ay * ay + az * az
        accel_ok = self._min_a2 <= a2 <= self._max_a2
        if not self.initialised:
            return self._count(self._start(stamp, gx, gy, gz, ax, ay, az, a2, accel_ok))
        # ---- judge the stamp
        dt = stamp - self._stamp
        if self._held is not None or not 0.0 < dt <= self._gate.window:
            verdict = self._sequence(stamp, gx, gy, gz, ax, ay, az, accel_ok)
            if verdict is not None:
                return self._count(verdict)
            dt = stamp - self._stamp
        self._gate.stepped(dt)
        # ---- one step of the algorithm
        self._step(stamp, dt, gx, gy, gz, ax, ay, az, a2, w2, accel_ok)
        if outcome is _USED and accel_ok:
            self.counts["used"] += 1
            return _USED
        return self._count(outcome if accel_ok else _GYRO_ONLY)

    def _step(self, stamp: float, dt: float, gx: float, gy: float, gz: float, ax: float,
              ay: float, az: float, a2: float, w2: float, accel_ok: bool) -> None:
        """The algorithm, for one in-sequence sample ``dt`` s after the last (rad/s, m/s²;
        ``a2``, ``w2`` the squared norms)."""
        self._stamp = stamp
        bx, by, bz = self._bias
        # ---- step the rate, integrate it: q ← q ⊗ exp(½ (ω − b) Δt) (eq 1.10)
        wx, wy, wz = self._rate.step(dt, gx, gy, gz, bx, by, bz)
        self._q = q = self._integrate(self._q, wx, wy, wz, dt)
        # ---- predict the output by the gyro latency: q ⊗ exp(½ (ω_k − b) τ_lat)
        self._out = self._output.predict(q, gx - bx, gy - by, gz - bz)
        # ---- the EKF transition over the interval, M = Σ R(q) Δt
        self._transition = transition = add_step(self._transition, q, dt)
        self._since_init += dt
        if not (self._ekf and accel_ok):
            self._coast(transition)
            return
        # ---- low-pass gravity in the world frame; the interval's motion statistics
        qw, qx, qy, qz = q
        awx, awy, awz = rotate(qw, qx, qy, qz, ax, ay, az)
        self._motion = add_motion(self._motion, gx, gy, gz, w2, ax, ay, az, a2)
        self._gravity.step(awx, awy, awz, a2, dt, self._since_init < self._init_time)
        # ---- once per correction interval: correct (EKF), fuse the heading
        if transition.span >= self._correction_interval:
            self._close_interval(stamp, gx, gy, gz, ax, ay, az)

    def _coast(self, transition: TransitionSums) -> None:
        """A gyro-only sample (EKF off, or this accelerometer unusable): once the interval is
        over and nothing can correct it, propagate the covariance only; else the next usable
        sample closes the interval."""
        if transition.span >= self._correction_interval and (not self._ekf
                                                              or self._motion.samples == 0):
            self._filter.propagate(transition)
            self._transition = NO_TRANSITION

    def _close_interval(self, stamp: float, gx: float, gy: float, gz: float, ax: float,
                        ay: float, az: float) -> None:
        """End of a correction interval: gross-error check, the gravity correction, the
        heading fusion, and a re-alignment from this sample if the tilt diverged."""
        initialising = self._since_init < self._init_time
        diverged = self._monitor.diverged(self._motion, self._q, self._transition.span,
                                          initialising)
        q_before = self._q
        self._correct_gravity()
        heading = self._heading
        if heading.active:  # 9D: once a magnetometer sample was matched
            psi = heading.correct(q_before, self._q, self._filter)
            if psi is not None:
                self._turn_heading(psi)
            heading.reference = self._q
        if diverged:  # the bias that let it diverge is not trusted either
            self._initialise(stamp, gx, gy, gz, ax, ay, az, keep_bias=False, keep_heading=True)
            self.realignments += 1

    def _correct_gravity(self) -> None:
        """Kalman predict + gravity (+ rest) update over the finished interval; apply it:
        ``q ← exp(½δθ) ⊗ q``, each low-pass stage rotated by the error of its content."""
        gravity = self._gravity
        correction = self._filter.correct(self._transition, self._motion, gravity.measurement(),
                                          self._bias, hold=gravity.hold,
                                          trusted=self._monitor.quasi_static)
        self.at_rest = self._filter.at_rest
        self.gating_active = self._filter.gating_active
        self._clear_interval()
        if correction is None:
            return
        self._q = q = normalised(*multiply(*half_exp(*correction.attitude), *self._q))
        self._out = self._output.again(q)
        gravity.rotate(half_exp(*correction.stage1), half_exp(*correction.stage2))
        self._bias = correction.gyro_bias

    def _turn_heading(self, psi: float) -> None:
        """Turn the estimate by ``psi`` (rad) about world z: ``q ← R_z(ψ) ⊗ q``, every
        world-frame state with it, and the covariance by the reset Jacobian."""
        ch, sh = math.cos(0.5 * psi), math.sin(0.5 * psi)
        self._q = q = normalised(*turn_about_vertical(ch, sh, *self._q))
        self._out = self._output.again(q)
        c, s = math.cos(psi), math.sin(psi)
        self._gravity.turn(c, s, (ch, 0.0, 0.0, sh))
        self._filter.rotate_heading(c, s)

    # ----------------------------------------------------------------------------- judging
    def _count(self, outcome: Outcome) -> Outcome:
        self.counts[outcome.value] += 1
        return outcome

    def _judge_sample(self, stamp: float, gx: float, gy: float, gz: float, ax: float,
                      ay: float, az: float, w2: float) -> Outcome:
        """A sample that may be unusable (non-finite, stamp ≤ 0, rate over ``max_rate``): the
        reason to reject it, else :attr:`Outcome.GYRO_SATURATED` or :attr:`Outcome.USED`."""
        if not all(math.isfinite(v) for v in (stamp, gx, gy, gz, ax, ay, az)):
            return Outcome.NON_FINITE
        if stamp <= 0.0:
            return Outcome.ZERO_STAMP if stamp == 0.0 else Outcome.INVALID_STAMP
        if w2 > self._max_w2:
            return Outcome.RATE_RANGE if w2 > self._implausible_w2 else _SATURATED
        return _USED

    def _start(self, stamp: float, gx: float, gy: float, gz: float, ax: float, ay: float,
               az: float, a2: float, accel_ok: bool) -> Outcome:
        """The first usable sample initialises the state (roll/pitch from the accelerometer)."""
        if not accel_ok:
            return Outcome.ACCEL_ZERO if a2 < self._min_a2 else Outcome.ACCEL_RANGE
        self._initialise(stamp, gx, gy, gz, ax, ay, az, keep_bias=False)
        return _INITIALISED

    def _sequence(self, stamp: float, gx: float, gy: float, gz: float, ax: float, ay: float,
                  az: float, accel_ok: bool) -> Outcome | None:
        """A sample after a held one, or out of sequence itself: resolve the held one (an
        outlier, or a jump the stream really made), then judge this stamp. Returns the
        outcome of this sample, or None when it steps normally."""
        gate = self._gate
        held = self._held
        if held is not None:
            self._held = None
            if gate.resolve(stamp - self._stamp, stamp - held[0]) is CONFIRMED:
                jumped = self._apply_jump(held, stamp, gx, gy, gz, ax, ay, az, accel_ok)
                if jumped is not None:
                    return jumped
            else:
                self.stamp_outliers += 1
        dt = stamp - self._stamp
        if 0.0 < dt <= gate.window:
            return None
        if gate.judge(dt) is HOLD:
            self._held = (stamp, gx, gy, gz, ax, ay, az, accel_ok)
            return Outcome.HELD
        return Outcome.STALE_STAMP

    def _apply_jump(self, held: Held, stamp: float, gx: float, gy: float, gz: float,
                    ax: float, ay: float, az: float, accel_ok: bool) -> Outcome | None:
        """The sample after a held one continues from it: the stream really jumped.

        Backward (bag loop, restart) → reset; forward past :meth:`StampGate.gap` → gap (tilt
        re-aligned, bias and heading kept), both from this sample's accelerometer (the held
        one's if this one's is unusable), returning the outcome of this sample; when neither
        accelerometer is usable (zero, over range) nothing can re-align the tilt, so this
        sample is held in turn (:attr:`Outcome.HELD`, the state untouched) and a following one
        decides. A shorter forward jump (a short loss, the rate dropped) steps across the held
        sample and returns None: this sample then steps normally from it.
        """
        h_stamp, hgx, hgy, hgz, hax, hay, haz, h_ok = held
        gate = self._gate
        jump = h_stamp - self._stamp
        if 0.0 <= jump <= gate.gap():
            self._step(h_stamp, jump, hgx, hgy, hgz, hax, hay, haz,
                       hax * hax + hay * hay + haz * haz, hgx * hgx + hgy * hgy + hgz * hgz, h_ok)
            gate.reseed(stamp - h_stamp)
            return None
        if not accel_ok and not h_ok:  # re-aligning needs one usable accelerometer
            self._held = (stamp, gx, gy, gz, ax, ay, az, accel_ok)
            return Outcome.HELD
        if jump < 0.0:
            self.reset()
        gate.reseed(stamp - h_stamp)
        outcome = _RESET if jump < 0.0 else _GAP
        if accel_ok or not h_ok:
            self._initialise(stamp, gx, gy, gz, ax, ay, az, keep_bias=jump > 0.0,
                             keep_heading=True)
            return outcome
        self._initialise(h_stamp, hgx, hgy, hgz, hax, hay, haz, keep_bias=jump > 0.0,
                         keep_heading=True)
        self._step(stamp, stamp - h_stamp, gx, gy, gz, ax, ay, az,
                   ax * ax + ay * ay + az * az, gx * gx + gy * gy + gz * gz, False)
        return outcome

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
            tilt = turn_about_vertical(math.cos(half_yaw), math.sin(half_yaw), *tilt)
        self.initialised = True
        self._stamp = stamp
        self._rate.restart(gx, gy, gz)
        self._q = self._out = tilt
        self._output.restart()
        if not keep_bias:
            self._bias = (0.0, 0.0, 0.0)
        self._filter.initialise(keep_bias)
        self._restart_filters(math.sqrt(ax * ax + ay * ay + az * az))
        self.at_rest = False
        self.gating_active = False
        self._heading.restart(self._q)

    # ----------------------------------------------------------------------------- 9D
    def update_magnetometer(self, stamp: float, mx: float, my: float, mz: float) -> MagOutcome:
        """Feed one magnetometer sample: stamp (s), field (T, sensor frame, uncalibrated).

        Checked at once (a rejection is returned and counted); a sample that passes is
        ``mag_queued`` and judged at the IMU sample that passes ``stamp + mag_hold``
        (:mod:`.heading`): matched by stamp, taken to the world frame at its own time and
        judged by the disturbance detector; a trusted one becomes part of the heading
        measurement at the next correction. Never waits and never touches the IMU path:
        without calls to this method the estimator is the 6D one, bit for bit.
        """
        return self._heading.receive(stamp, mx, my, mz, self._now())

    def _now(self) -> StateNow:
        """The state a magnetometer sample is matched against (:class:`.heading.StateNow`)."""
        rate = self._rate.last
        if not self._rate.mean_of_ends:  # interval means: the interval's mean so far
            m = self._motion
            if m.samples:
                inv = 1.0 / m.samples
                rate = (m.gyro_x * inv, m.gyro_y * inv, m.gyro_z * inv)
        return StateNow(self.initialised, self._stamp, self._q, self._bias, rate,
                        self._gate.interval)

    def magnetometer_status(self) -> MagnetometerStatus:
        """What the magnetometer is doing now, for diagnostics (:class:`.MagnetometerStatus`;
        :meth:`.heading.HeadingFusion.status`)."""
        return self._heading.status(self._stamp, self.initialised)

    @property
    def mag_counts(self) -> dict[str, int]:
        """:class:`~.outcome.MagOutcome` counters of the decided magnetometer samples."""
        return self._heading.counts

    @property
    def mag_fusions(self) -> int:
        """Heading updates of the EKF so far."""
        return self._heading.fusions

    @property
    def mag_log(self) -> list[tuple[int, MagOutcome]] | None:
        """When a list: ``(sequence number, outcome)`` of every magnetometer sample as it is
        decided (:func:`~.batch.estimate_batch` sets it for ``mag_outcomes``)."""
        return self._heading.log

    @mag_log.setter
    def mag_log(self, log: list[tuple[int, MagOutcome]] | None) -> None:
        self._heading.log = log

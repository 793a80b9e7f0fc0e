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
orientation and low-pass filtered there (second order with two vector states, Butterworth by
default, DC delay ``accel_lowpass_tau``: :func:`.parameters.low_pass_constants`; a running mean
during ``init_time`` after (re)initialisation).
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

Magnetometer (9D heading): :meth:`AttitudeEstimator.update_magnetometer` matches field samples
to the state by stamp; trusted ones give one heading-only EKF update per correction interval,
applied as a rotation about world z (never roll/pitch or the bias). See :mod:`.heading`.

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
from attitude_estimator.core.heading import HeadingFusion
from attitude_estimator.core.interval import TransitionSums, level_low_pass
from attitude_estimator.core.outcome import CORE_OUTCOMES, Outcome
from attitude_estimator.core.parameters import EstimatorParameters, low_pass_constants
from attitude_estimator.core.propagation import StatePropagation
from attitude_estimator.core.realign import GrossErrorMonitor
from attitude_estimator.core.shock import ShockEpisodes
from attitude_estimator.core.stamps import CONFIRMED, HOLD, StampGate

_USED, _INITIALISED, _RESET, _GAP = Outcome.USED, Outcome.INITIALISED, Outcome.RESET, Outcome.GAP
_IDENTITY = (1.0, 0.0, 0.0, 0.0)
IMPLAUSIBLE_RATE = 10.0
"""× ``max_rate``: a rate norm beyond this is garbage, not a saturated sensor (rejected)."""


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


class AttitudeEstimator(StatePropagation, HeadingFusion):
    """Causal attitude estimator fed one IMU sample at a time (see module docstring); magnetometer
    samples through :meth:`update_magnetometer` (:mod:`.heading`)."""

    def __init__(self, params: EstimatorParameters | None = None) -> None:
        self._configure(params if params is not None else EstimatorParameters())
        self._filter = GravityEkf(self.params)
        self._shocks = ShockEpisodes(self._shock, self.params.shock_max_velocity)
        self._monitor = GrossErrorMonitor(self.params)
        self._gate = StampGate(self.params)
        self._start_heading()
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
        self._filter.set_parameters(params)
        self._shocks.configure(self._shock, params.shock_max_velocity)
        self._monitor.configure(params)
        self._gate.configure(params)
        self._configure_heading(params)
        if switched_on and self.initialised:  # the gravity low-pass was idle: restart it level
            self._low_pass = level_low_pass(self._g)

    def _configure(self, params: EstimatorParameters) -> None:
        """Derived constants of the hot path (from the validated parameters)."""
        self.params = p = params
        self._frame = world_frame(p.world_frame).turned(p.yaw_offset)
        self._ekf = p.use_ekf
        self._exponential = p.integrator == "exponential"
        self._min_a2 = p.min_accel * p.min_accel
        self._max_a2 = p.max_accel * p.max_accel
        self._max_w2 = p.max_rate * p.max_rate
        self._implausible_w2 = (IMPLAUSIBLE_RATE * p.max_rate) ** 2
        self._mean_of_ends = p.gyro_sampling == "instantaneous"
        self._parabolic = p.gyro_interpolation == "parabolic"
        self._coning = p.gyro_coning
        self._latency = p.gyro_latency
        self._init_time = p.init_time
        self._shock = p.shock_threshold * p.gravity
        self._g = p.gravity
        self._correction_interval = 1.0 / p.correction_rate
        stage_tau, self._lp_feedback = low_pass_constants(p)
        self._inv_tau_stage = 1.0 / stage_tau if stage_tau > 0 else 1e300

    # ----------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to uninitialised (identity, zero bias, prior covariance); counts are kept."""
        self.initialised = False
        self.at_rest = False
        self.gating_active = False
        self._stamp = 0.0
        self._held: tuple | None = None  # the sample whose stamp is out of sequence
        self._previous_rate = (0.0, 0.0, 0.0)
        self._previous_slope: tuple[float, float, float, float] | None = None
        self._gate.restart()
        self._q = self._out = _IDENTITY
        self._latency_rotation = _IDENTITY
        self._bias = (0.0, 0.0, 0.0)
        self._filter.reset()
        self._restart_low_pass(0.0)
        self._reset_heading()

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

        Input checks first (non-finite, zero or negative stamp, implausible rate); then the
        stamp's sequence (:mod:`.stamps`: in sequence, stale, or held until the next sample
        tells an outlier from a jump); then one step. A specific force that is zero or over
        ``max_accel`` (free fall, an impact) still propagates with the gyro
        (:attr:`Outcome.GYRO_ONLY`); a rate over ``max_rate`` is integrated as measured and
        flagged (:attr:`Outcome.GYRO_SATURATED`).
        """
        queue = self._mag_queue  # magnetometer samples this one passes (.heading)
        if queue and queue[0][0] < stamp - self._mag_hold:
            self._release_magnetometer(stamp)
        counts = self.counts
        check = stamp + gx + gy + gz + ax + ay + az
        if check - check != 0.0 and not all(
                math.isfinite(v) for v in (stamp, gx, gy, gz, ax, ay, az)):
            counts["non_finite"] += 1
            return Outcome.NON_FINITE
        if stamp <= 0.0:
            reason = Outcome.ZERO_STAMP if stamp == 0.0 else Outcome.INVALID_STAMP
            counts[reason.value] += 1
            return reason
        w2 = gx * gx + gy * gy + gz * gz
        if w2 > self._max_w2:
            if w2 > self._implausible_w2:
                counts["rate_range"] += 1
                return Outcome.RATE_RANGE
            outcome = Outcome.GYRO_SATURATED
        else:
            outcome = _USED
        a2 = ax * ax + ay * ay + az * az
        accel_ok = self._min_a2 <= a2 <= self._max_a2
        if not self.initialised:
            if not accel_ok:
                reason = Outcome.ACCEL_ZERO if a2 < self._min_a2 else Outcome.ACCEL_RANGE
                counts[reason.value] += 1
                return reason
            self._initialise(stamp, gx, gy, gz, ax, ay, az, keep_bias=False)
            counts["initialised"] += 1
            return _INITIALISED
        gate = self._gate
        held = self._held
        if held is not None:
            self._held = None
            verdict = gate.resolve(stamp - self._stamp, stamp - held[0])
            if verdict is CONFIRMED:
                jumped = self._apply_jump(held, stamp, gx, gy, gz, ax, ay, az, accel_ok)
                if jumped is not None:
                    counts[jumped.value] += 1
                    return jumped
            else:
                self.stamp_outliers += 1
        dt = stamp - self._stamp
        if not 0.0 < dt <= gate.window:  # out of sequence (the common case skips the call)
            verdict = gate.judge(dt)
            if verdict is HOLD:
                self._held = (stamp, gx, gy, gz, ax, ay, az, accel_ok)
                counts["held"] += 1
                return Outcome.HELD
            counts["stale_stamp"] += 1
            return Outcome.STALE_STAMP
        gate.stepped(dt)
        self._step(stamp, dt, gx, gy, gz, ax, ay, az, a2, w2, accel_ok)
        if outcome is _USED and accel_ok:
            counts["used"] += 1
            return _USED
        if not accel_ok:
            outcome = Outcome.GYRO_ONLY
        counts[outcome.value] += 1
        return outcome

    def _apply_jump(self, held: tuple, stamp: float, gx: float, gy: float, gz: float,
                    ax: float, ay: float, az: float, accel_ok: bool) -> Outcome | None:
        """The sample after a held one continues from it: the stream really jumped.

        Backward (bag loop, restart) → reset; forward past :meth:`StampGate.gap` → gap (tilt
        re-aligned, bias and heading kept), both from this sample's accelerometer (the held
        one's if this one's is unusable), returning the outcome of this sample; when neither
        accelerometer is usable (zero, over range) nothing can re-align the tilt, so this
        sample is held in turn (:attr:`Outcome.HELD`, the state untouched) and a following one
        decides. A shorter
        forward jump (a short loss, the rate dropped) steps across the held sample and returns
        None: this sample then steps normally from it.
        """
        h_stamp, hgx, hgy, hgz, hax, hay, haz, h_ok = held
        gate = self._gate
        jump = h_stamp - self._stamp
        if jump < 0.0 or jump > gate.gap():
            if not accel_ok and not h_ok:  # re-aligning needs one usable accelerometer
                self._held = (stamp, gx, gy, gz, ax, ay, az, accel_ok)
                return Outcome.HELD
            if jump < 0.0:
                self.reset()
            gate.reseed(stamp - h_stamp)
            if accel_ok or not h_ok:
                self._initialise(stamp, gx, gy, gz, ax, ay, az, keep_bias=jump > 0.0,
                                 keep_heading=True)
                return _RESET if jump < 0.0 else _GAP
            self._initialise(h_stamp, hgx, hgy, hgz, hax, hay, haz, keep_bias=jump > 0.0,
                             keep_heading=True)
            self._step(stamp, stamp - h_stamp, gx, gy, gz, ax, ay, az,
                       ax * ax + ay * ay + az * az, gx * gx + gy * gy + gz * gz, False)
            return _RESET if jump < 0.0 else _GAP
        self._step(h_stamp, jump, hgx, hgy, hgz, hax, hay, haz, hax * hax + hay * hay + haz * haz,
                   hgx * hgx + hgy * hgy + hgz * hgz, h_ok)
        gate.reseed(stamp - h_stamp)
        return None

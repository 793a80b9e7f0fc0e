"""The gravity measurement: VQF's almost-inertial low-pass, with shocks taken out of it.

Low-pass
--------
Each usable accelerometer sample, rotated into the world frame with the gyro-propagated
orientation (``a_w = R(q) a``, m/s²), drives a second-order low-pass with two vector states
(:class:`LowPass`, :func:`low_pass_step`; Butterworth by default, DC delay
``accel_lowpass_tau``, :func:`.parameters.low_pass_constants`). Linear accelerations that
average out over ``τ`` cancel while gravity stays put. During ``init_time`` after
(re)initialisation the low-pass is a running mean of all samples so far, until its own gain
takes over. The filter's corrections rotate both stages along with ``q`` (as VQF's
``q_acc ⊗ LP(q_gyr ⊗ a)``): :meth:`GravityLowPass.rotate`, :meth:`GravityLowPass.turn`.

Shock and sustained-acceleration episodes (:class:`ShockEpisodes`)
-------------------------------------------------------------------
A sample whose specific-force norm deviates from ``g`` by more than ``shock_threshold`` opens
an episode. While it lasts, the velocity change ``v = ∫ (a_w − ĝ₀) dt`` (world frame, m/s,
``ĝ₀`` = the low-passed gravity before the episode) is integrated over every sample, and the
episode's shock samples (their deviation ``a_w − ĝ₀``) also drive a copy of the gravity
low-pass, the episode's *response*.

* Motion that averages out (handheld shaking, taps, vibration) brings ``v`` back: once
  ``|v| < ¼ shock_max_velocity`` the episode closes and its samples stay in the low-pass.
* If ``|v|`` is still above ``shock_max_velocity`` :data:`QUIET_TIME` s after the last shock
  sample, the episode was a sustained acceleration: its response joins the *rejected* one,
  which is subtracted from the gravity measurement and decays like the low-pass itself.
* Corrections wait (``hold``) while an open episode has ``|v| ≥ shock_max_velocity``.

Episodes in between close and keep their samples. Both responses are rotated with the
corrections exactly like the low-pass stages.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from attitude_estimator.core.parameters import EstimatorParameters, low_pass_constants
from attitude_estimator.core.scalar import Quaternion, Vector, rotate

QUIET_TIME = 0.25
"""s without shock samples before an open episode is judged."""
DECAYED = 1e-8
"""(m/s²)²: a rejected response whose squared size falls below this is dropped."""

_new = tuple.__new__
"""``_new(NamedTupleType, (values...))`` builds a named tuple without the Python-level
``__new__`` of :class:`typing.NamedTuple`: 0.14 µs instead of 0.29 µs for six fields, on the
per-sample path."""


class LowPass(NamedTuple):
    """The two vector states of the second-order world-frame low-pass (m/s²).

    Stage 1 ``(x1, y1, z1)`` is driven by the input and stage 2's feedback, stage 2
    ``(x2, y2, z2)`` filters stage 1 and is the output (two cascaded first-order stages when
    the feedback κ is 1). See :func:`low_pass_step`.
    """

    x1: float
    y1: float
    z1: float
    x2: float
    y2: float
    z2: float


ZERO_LOW_PASS = LowPass(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def level_low_pass(magnitude: float) -> LowPass:
    """Both stages at ``(0, 0, magnitude)``: the start of the gravity low-pass (level)."""
    return LowPass(0.0, 0.0, magnitude, 0.0, 0.0, magnitude)


def low_pass_step(state: LowPass | None, k: float, averaging: bool,
                  x: float, y: float, z: float, feedback: float) -> LowPass:
    """One step ``s₁ += k (u − s₂ − κ (s₁ − s₂))``, ``s₂ += k (s₁ − s₂)`` of the low-pass.

    ``k = Δt / τ_stage`` (clipped to 1), ``κ = feedback = 2ζ − 1``: ``κ = 1`` is two cascaded
    first-order stages (ζ = 1), ``κ = √2 − 1`` the Butterworth response (see
    :func:`attitude_estimator.core.parameters.low_pass_constants`). While ``averaging``
    (running mean after initialisation) stage 2 copies stage 1. ``None`` starts from zero.
    """
    a, b, c, d, e, f = state if state is not None else ZERO_LOW_PASS
    a += k * (x - d - feedback * (a - d))
    b += k * (y - e - feedback * (b - e))
    c += k * (z - f - feedback * (c - f))
    if averaging:
        return _new(LowPass, (a, b, c, a, b, c))
    return _new(LowPass, (a, b, c, d + k * (a - d), e + k * (b - e), f + k * (c - f)))


def rotate_low_pass(state: LowPass, stage1: Quaternion, stage2: Quaternion) -> LowPass:
    """Each stage of ``state`` rotated by its own unit quaternion."""
    return LowPass(*rotate(*stage1, state.x1, state.y1, state.z1),
                   *rotate(*stage2, state.x2, state.y2, state.z2))


class ShockEpisodes:
    """Episode tracker of the gravity low-pass (see module docstring)."""

    def __init__(self, threshold: float, max_velocity: float) -> None:
        self.configure(threshold, max_velocity)
        self.restart()

    def configure(self, threshold: float, max_velocity: float) -> None:
        """``threshold`` = ``||a| − g|`` (m/s²) opening an episode; ``max_velocity`` (m/s)."""
        self.threshold = threshold
        self._sustained_v2 = max_velocity ** 2
        self._settled_v2 = self._sustained_v2 / 16.0

    def restart(self) -> None:
        """No episode open, nothing rejected (on reset and re-alignment)."""
        self.in_episode = False
        self.hold = False
        self.episode: LowPass | None = None
        self.rejected: LowPass | None = None
        self._velocity = (0.0, 0.0, 0.0)
        self._quiet = 0.0
        self._reference = (0.0, 0.0, 0.0)

    def step(self, shock: bool, awx: float, awy: float, awz: float, dt: float, k: float,
             averaging: bool, gx: float, gy: float, gz: float, feedback: float) -> None:
        """One sample while ``shock`` or an episode is open: world-frame specific force
        ``a_w`` (m/s²), ``dt`` (s), the low-pass gain ``k`` / ``averaging`` / ``feedback`` κ of
        this sample (:func:`low_pass_step`) and the low-passed gravity ``(gx, gy, gz)`` after
        it (the episode reference when it opens)."""
        if not self.in_episode:
            self.in_episode = True
            self._velocity = (0.0, 0.0, 0.0)
            self._quiet = 0.0
            self._reference = (gx, gy, gz)  # gravity before the episode
        rx, ry, rz = self._reference
        ex = awx - rx
        ey = awy - ry
        ez = awz - rz
        vx, vy, vz = self._velocity
        vx += ex * dt
        vy += ey * dt
        vz += ez * dt
        self._velocity = (vx, vy, vz)
        v2 = vx * vx + vy * vy + vz * vz
        if shock:
            self.episode = low_pass_step(self.episode, k, averaging, ex, ey, ez, feedback)
            self._quiet = 0.0
        else:
            self.episode = low_pass_step(self.episode, k, averaging, 0.0, 0.0, 0.0, feedback)
            self._quiet += dt
            if v2 < self._settled_v2:
                self.in_episode = False
                self.episode = None
            elif self._quiet >= QUIET_TIME:
                self._judge_episode(v2)
        self.hold = self.in_episode and v2 >= self._sustained_v2

    def _judge_episode(self, v2: float) -> None:
        """Close the episode :data:`QUIET_TIME` after its last shock sample: its response is
        rejected if the velocity change ``v2 = |v|²`` (m²/s²) marks a sustained
        acceleration."""
        old = self.rejected
        new = self.episode
        if v2 >= self._sustained_v2 and new is not None:
            self.rejected = new if old is None else LowPass(
                *(u + w for u, w in zip(old, new, strict=True)))
        self.in_episode = False
        self.episode = None

    def decay(self, k: float, averaging: bool, feedback: float) -> None:
        """Let the rejected response decay like the low-pass (same ``k``, ``averaging`` and
        ``feedback`` κ; call while it exists)."""
        d = self.rejected = low_pass_step(self.rejected, k, averaging, 0.0, 0.0, 0.0, feedback)
        if (d.x1 * d.x1 + d.y1 * d.y1 + d.z1 * d.z1 + d.x2 * d.x2 + d.y2 * d.y2
                + d.z2 * d.z2) < DECAYED:
            self.rejected = None

    def gravity(self, gravity: LowPass) -> Vector:
        """The gravity measurement: the low-pass output without the rejected response."""
        d = self.rejected
        if d is None:
            return (gravity.x2, gravity.y2, gravity.z2)
        return (gravity.x2 - d.x2, gravity.y2 - d.y2, gravity.z2 - d.z2)

    def rotate(self, stage1: Quaternion, stage2: Quaternion) -> None:
        """Rotate both responses' stages by the correction quaternions of the low-pass."""
        if self.rejected is not None:
            self.rejected = rotate_low_pass(self.rejected, stage1, stage2)
        if self.episode is not None:
            self.episode = rotate_low_pass(self.episode, stage1, stage2)


class GravityLowPass:
    """The low-passed world-frame specific force and its shock episodes (module docstring).

    ``state`` is the :class:`LowPass`; :meth:`measurement` the gravity the EKF fuses and
    ``hold`` whether it must wait (a sustained acceleration under way).
    """

    def __init__(self, params: EstimatorParameters) -> None:
        self.shocks = ShockEpisodes(0.0, 0.0)
        self.configure(params)
        self.restart(0.0)

    def configure(self, params: EstimatorParameters) -> None:
        """Time constant, damping and shock thresholds from validated parameters."""
        stage_tau, self._feedback = low_pass_constants(params)
        self._inv_tau_stage = 1.0 / stage_tau if stage_tau > 0 else 1e300
        self._gravity = params.gravity
        self._shock = params.shock_threshold * params.gravity
        self.shocks.configure(self._shock, params.shock_max_velocity)

    def restart(self, magnitude: float) -> None:
        """Level at ``magnitude`` (m/s²), running mean restarted, no episode (on reset and
        re-alignment)."""
        self.state = level_low_pass(magnitude)
        self._samples_since_init = 1.0
        self.shocks.restart()

    def relevel(self, magnitude: float) -> None:
        """Both stages back to level at ``magnitude`` (m/s²), nothing else restarted (the EKF
        was switched on while the low-pass stood idle)."""
        self.state = level_low_pass(magnitude)

    @property
    def hold(self) -> bool:
        """True while a sustained acceleration is under way: corrections wait."""
        return self.shocks.hold

    def step(self, awx: float, awy: float, awz: float, a2: float, dt: float,
             initialising: bool) -> None:
        """One usable sample: ``a_w`` (m/s², world frame), ``a2 = |a|²`` (m²/s⁴), ``dt`` (s)
        since the last sample; ``initialising`` while within ``init_time`` of
        (re)initialisation (the running mean)."""
        k = dt * self._inv_tau_stage
        averaging = False
        if initialising:
            count = self._samples_since_init + 1.0
            self._samples_since_init = count
            if 1.0 / count > k:
                k = 1.0 / count
                averaging = True
        if k > 1.0:
            k = 1.0
        feedback = self._feedback
        self.state = state = low_pass_step(self.state, k, averaging, awx, awy, awz, feedback)
        shocks = self.shocks
        deviation = math.sqrt(a2) - self._gravity
        shock = deviation > self._shock or deviation < -self._shock
        if shock or shocks.in_episode:
            shocks.step(shock, awx, awy, awz, dt, k, averaging, state.x2, state.y2, state.z2,
                        feedback)
        if shocks.rejected is not None:
            shocks.decay(k, averaging, feedback)

    def measurement(self) -> Vector:
        """The gravity the EKF fuses (m/s², world frame): the output without rejected
        shocks."""
        return self.shocks.gravity(self.state)

    def rotate(self, stage1: Quaternion, stage2: Quaternion) -> None:
        """A correction: each stage (and each shock response's) by its own rotation."""
        self.state = rotate_low_pass(self.state, stage1, stage2)
        self.shocks.rotate(stage1, stage2)

    def turn(self, c: float, s: float, about_z: Quaternion) -> None:
        """A heading correction by ψ about world z (``c, s = cos ψ, sin ψ``; ``about_z`` its
        quaternion)."""
        lp = self.state
        self.state = LowPass(c * lp.x1 - s * lp.y1, s * lp.x1 + c * lp.y1, lp.z1,
                             c * lp.x2 - s * lp.y2, s * lp.x2 + c * lp.y2, lp.z2)
        self.shocks.rotate(about_z, about_z)


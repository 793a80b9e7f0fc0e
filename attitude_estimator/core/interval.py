"""Named state of the estimator's hot path: per-interval sums and the gravity low-pass.

These are immutable named tuples: built once per sample from local floats (as cheap as a plain
tuple), read by name everywhere else. "Interval" is one correction interval of the EKF
(``1 / correction_rate``, 40 ms by default): the gyro is integrated at the IMU rate within it
and the Kalman filter runs once at its end.
"""

from __future__ import annotations

from typing import NamedTuple


class TransitionSums(NamedTuple):
    """Sums over the interval that give the EKF transition ``M = Σ_k R(q_k) Δt_k`` (3×3).

    For a unit quaternion ``R(q)`` is linear in the products ``q_i q_j``, so
    ``span = T = Σ Δt_k`` (s) and ``ij = Σ q_i q_j Δt_k`` (s) are enough
    (:func:`attitude_estimator.core.ekf.transition_matrix`).
    """

    span: float
    xx: float
    yy: float
    zz: float
    xy: float
    xz: float
    yz: float
    wx: float
    wy: float
    wz: float


NO_TRANSITION = TransitionSums(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
"""The sums of an empty interval (``M = 0``)."""


class MotionSums(NamedTuple):
    """Raw sensor statistics of the interval (rest detection, gating, gross-error check).

    ``count`` samples; ``gyro_*`` = Σ ω (rad/s) and ``gyro_square`` = Σ |ω|² (rad²/s²),
    ``accel_*`` = Σ a (m/s²) and ``accel_square`` = Σ |a|² (m²/s⁴), sensor frame.
    """

    count: int
    gyro_x: float
    gyro_y: float
    gyro_z: float
    gyro_square: float
    accel_x: float
    accel_y: float
    accel_z: float
    accel_square: float


NO_MOTION = MotionSums(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
"""The statistics of an empty interval."""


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
        return LowPass(a, b, c, a, b, c)
    return LowPass(a, b, c, d + k * (a - d), e + k * (b - e), f + k * (c - f))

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
    """The two cascaded first-order stages of a world-frame vector low-pass (m/s²).

    Stage 1 ``(x1, y1, z1)`` filters the input, stage 2 ``(x2, y2, z2)`` filters stage 1;
    stage 2 is the output. See :func:`low_pass_step`.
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
                  x: float, y: float, z: float) -> LowPass:
    """One step ``s₁ += k (u − s₁)``, ``s₂ += k (s₁ − s₂)`` of the two-stage low-pass.

    ``k = Δt / τ_stage`` (clipped to 1); while ``averaging`` (running mean after
    initialisation) stage 2 copies stage 1. ``None`` starts from zero.
    """
    a, b, c, d, e, f = state if state is not None else ZERO_LOW_PASS
    a += k * (x - a)
    b += k * (y - b)
    c += k * (z - c)
    if averaging:
        return LowPass(a, b, c, a, b, c)
    return LowPass(a, b, c, d + k * (a - d), e + k * (b - e), f + k * (c - f))

"""What the estimator sums over one correction interval, as immutable named tuples.

"Interval" is one correction interval of the EKF (``1 / correction_rate``, 40 ms by default):
the gyro is integrated at the IMU rate within it and the Kalman filter runs once at its end.
The sums are built once per sample from local floats (:func:`add_step`, :func:`add_motion`:
as cheap as a plain tuple) and read by name everywhere else.
"""

from __future__ import annotations

from typing import NamedTuple

from attitude_estimator.core.scalar import Quaternion

_new = tuple.__new__
"""``_new(NamedTupleType, (values...))`` builds a named tuple without the Python-level
``__new__`` of :class:`typing.NamedTuple` (half the cost, on the per-sample path)."""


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


def add_step(sums: TransitionSums, q: Quaternion, dt: float) -> TransitionSums:
    """``sums`` with one more step of ``dt`` s that ended at the orientation ``q``."""
    span, sxx, syy, szz, sxy, sxz, syz, swx, swy, swz = sums
    qw, qx, qy, qz = q
    dx = qx * dt
    dy = qy * dt
    dz = qz * dt
    return _new(TransitionSums, (
        span + dt, sxx + qx * dx, syy + qy * dy, szz + qz * dz, sxy + qx * dy, sxz + qx * dz,
        syz + qy * dz, swx + qw * dx, swy + qw * dy, swz + qw * dz))


class MotionSums(NamedTuple):
    """Raw sensor statistics of the interval (rest detection, gating, gross-error check).

    ``samples`` summed; ``gyro_*`` = Σ ω (rad/s) and ``gyro_square`` = Σ |ω|² (rad²/s²),
    ``accel_*`` = Σ a (m/s²) and ``accel_square`` = Σ |a|² (m²/s⁴), sensor frame.
    """

    samples: int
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


def add_motion(m: MotionSums, gx: float, gy: float, gz: float, w2: float,
               ax: float, ay: float, az: float, a2: float) -> MotionSums:
    """``m`` with one more sample: rate ``g`` (rad/s) and its ``|g|²``, specific force ``a``
    (m/s²) and its ``|a|²``."""
    return _new(MotionSums, (
        m.samples + 1, m.gyro_x + gx, m.gyro_y + gy, m.gyro_z + gz, m.gyro_square + w2,
        m.accel_x + ax, m.accel_y + ay, m.accel_z + az, m.accel_square + a2))

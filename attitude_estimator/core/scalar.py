"""Scalar (plain-float) quaternion helpers for the hot path, (w, x, y, z) order.

The per-sample code works on Python floats: numpy on 3- and 4-vectors costs more than the
maths. These are the hot path's copies of :mod:`attitude_estimator.core.quaternion`
(``test/test_estimator.py`` checks them against it).
"""

from __future__ import annotations

import math

Quaternion = tuple[float, float, float, float]
"""(w, x, y, z)."""
Vector = tuple[float, float, float]
IDENTITY: Quaternion = (1.0, 0.0, 0.0, 0.0)


def half_exp(x: float, y: float, z: float) -> Quaternion:
    """``exp(½ v)`` for a rotation vector ``v`` (rad): the unit quaternion rotating by ``|v|``."""
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * n) / n
    return (math.cos(0.5 * n), s * x, s * y, s * z)


def rotate(w: float, x: float, y: float, z: float,
           vx: float, vy: float, vz: float) -> Vector:
    """``q v q*`` for a unit quaternion: ``v + w t + u × t`` with ``t = 2 u × v``."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def multiply(aw: float, ax: float, ay: float, az: float,
             bw: float, bx: float, by: float, bz: float) -> Quaternion:
    """Hamilton product ``a ⊗ b``."""
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def normalised(w: float, x: float, y: float, z: float) -> Quaternion:
    """``q / |q|``."""
    inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return (w * inv, x * inv, y * inv, z * inv)


def turn_about_vertical(c: float, s: float, w: float, x: float, y: float, z: float
                        ) -> Quaternion:
    """``(c, 0, 0, s) ⊗ q``: ``q`` turned about world z by ψ, with ``c, s = cos ½ψ, sin ½ψ``
    (the product with the zero terms left out)."""
    return (c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w)


def tilt_quaternion(ax: float, ay: float, az: float) -> Quaternion:
    """Sensor → ENU orientation with yaw 0 whose roll/pitch make ``a`` point up.

    roll = atan2(a_y, a_z), pitch = atan2(−a_x, √(a_y² + a_z²)), q = q_z(0) ⊗ q_y(p) ⊗ q_x(r).
    """
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.sqrt(ay * ay + az * az))
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    return (cr * cp, sr * cp, cr * sp, -sr * sp)


def yaw(w: float, x: float, y: float, z: float) -> float:
    """Heading ψ (rad) of a sensor → world quaternion (ZYX Euler yaw)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

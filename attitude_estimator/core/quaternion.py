"""Quaternion algebra of the paper, on numpy arrays in (w, x, y, z) order.

ROS-free (numpy only). Every function accepts one quaternion ``(4,)`` or a batch ``(..., 4)``
(vectors ``(3,)`` / ``(..., 3)``) and broadcasts over the leading axes.

Convention (stated once for the whole package)
------------------------------------------------
A unit quaternion ``q`` here is the rotation **sensor → world**, as ROS reports it (REP-145):
``v_world = q ⊗ v_sensor ⊗ q*``. Body (sensor-frame) angular rates ``ω`` therefore act on the
**right**: ``q̇ = ½ q ⊗ ω`` and ``q_{k+1} = q_k ⊗ exp(½ ω Δt)``. The paper writes its eq. 1.10 as
``exp(½ ω Δt) ⊗ q_k`` because its ``q`` maps inertial to body, i.e. it is our ``q*``: conjugating
our update gives ``q*_{k+1} = exp(−½ ω Δt) ⊗ q*_k``, the paper's left-multiplied form (its sign
of ``ω`` follows its frame convention). Same integrator; ``test_quaternion.py`` proves it.

Equations (numbers from the paper)
----------------------------------
* (1.2) Hamilton product ``p ⊗ q = (p_w q_w − p·q,  p_w q + q_w p + p × q)``.
* (1.3) norm ``|q| = √(w² + x² + y² + z²)``, conjugate ``q* = (w, −x, −y, −z)``,
  inverse ``q⁻¹ = q* / |q|²``.
* (1.4) rotation ``v' = q ⊗ (0, v) ⊗ q*``.
* (1.5) axis–angle ``q = exp(θ/2 · û) = (cos θ/2, û sin θ/2)``; ``log`` is its inverse.
* (1.9) first-order integration ``q_{k+1} = q_k + ½ q_k ⊗ (0, ω) Δt`` (renormalised here).
* (1.10) exponential integration ``q_{k+1} = q_k ⊗ exp(½ ω Δt)`` (exact for constant ``ω``).

Bad input (wrong shape, NaN/Inf, a zero quaternion to normalise or invert) raises ``ValueError``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

IDENTITY: Array = np.array([1.0, 0.0, 0.0, 0.0])
"""The identity rotation (w, x, y, z)."""

_TINY = 1e-300  # below this a norm counts as zero
_SMALL_ANGLE = 1e-4  # |v| below this uses Taylor series for sin(|v|)/|v|


def _as_array(value: ArrayLike, last: int, name: str) -> Array:
    """Float64 array whose last axis has length ``last``; finite, else ``ValueError``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: not numeric ({error})") from None
    if array.ndim == 0 or array.shape[-1] != last:
        raise ValueError(f"{name}: expected shape (..., {last}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or Inf")
    return array


def _quat(q: ArrayLike, name: str = "quaternion") -> Array:
    return _as_array(q, 4, name)


def _vec(v: ArrayLike, name: str = "vector") -> Array:
    return _as_array(v, 3, name)


def add(p: ArrayLike, q: ArrayLike) -> Array:
    """Component-wise sum ``p + q`` (the ring's addition; not a rotation)."""
    return _quat(p, "p") + _quat(q, "q")


def multiply(p: ArrayLike, q: ArrayLike) -> Array:
    """Hamilton product ``p ⊗ q`` (eq. 1.2): apply ``q`` first, then ``p``."""
    p, q = _quat(p, "p"), _quat(q, "q")
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def conjugate(q: ArrayLike) -> Array:
    """``q* = (w, −x, −y, −z)``; for a unit quaternion, the inverse rotation."""
    return _quat(q) * np.array([1.0, -1.0, -1.0, -1.0])


def norm(q: ArrayLike) -> Array | float:
    """Euclidean norm ``|q|`` (eq. 1.3); ``|p ⊗ q| = |p| |q|``."""
    result = np.linalg.norm(_quat(q), axis=-1)
    return float(result) if result.ndim == 0 else result


def _nonzero_norm(q: Array, what: str) -> Array:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _TINY):
        raise ValueError(f"cannot {what} a zero quaternion")
    return n


def normalise(q: ArrayLike) -> Array:
    """``q / |q|``. The sign is kept (``q`` and ``−q`` are the same rotation), so that a
    sequence of integrated quaternions stays continuous."""
    q = _quat(q)
    return q / _nonzero_norm(q, "normalise")


def inverse(q: ArrayLike) -> Array:
    """``q⁻¹ = q* / |q|²``, so that ``q ⊗ q⁻¹ = 1``."""
    q = _quat(q)
    n = _nonzero_norm(q, "invert")
    return conjugate(q) / n**2


def _pure(v: Array) -> Array:
    """Embed a 3-vector as the pure quaternion ``(0, v)``."""
    return np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)


def rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate ``v`` by the unit quaternion ``q``: ``v' = q ⊗ (0, v) ⊗ q*`` (eq. 1.4).

    With ``q`` sensor → world this maps a sensor-frame vector into the world frame.
    """
    q = normalise(q)
    v = _vec(v)
    return multiply(multiply(q, _pure(v)), conjugate(q))[..., 1:]


def _sinc_half(angle: Array) -> Array:
    """``sin(angle) / angle``, exact to double precision also for ``angle → 0``."""
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    return np.where(small, 1.0 - angle**2 / 6.0 + angle**4 / 120.0, np.sin(safe) / safe)


def exp(v: ArrayLike) -> Array:
    """Exponential of the pure quaternion ``(0, v)``: ``(cos|v|, v sin|v|/|v|)``, unit.

    ``exp(θ/2 · û)`` is the rotation by ``θ`` about ``û`` (eq. 1.5). Safe for ``|v| → 0``.
    """
    v = _vec(v)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([np.cos(angle), v * _sinc_half(angle)], axis=-1)


def log(q: ArrayLike) -> Array:
    """Logarithm of a unit quaternion: the 3-vector ``v`` with ``exp(v) = q``, ``|v| ≤ π``.

    For ``q`` and ``−q`` (the same rotation) this returns different vectors; use
    :func:`to_rotation_vector` for the shortest rotation.
    """
    q = normalise(q)
    w = q[..., :1]
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1, keepdims=True)  # = sin|v|
    angle = np.arctan2(s, w)  # = |v| ∈ [0, π]
    # v = xyz · |v| / sin|v|; for small s with w > 0 use atan(s/w)/s ≈ (1 − s²/(3w²)) / w.
    # q = −1 (s = 0, w < 0) is a rotation by 2π: return |v| = π about x.
    series = (s < _SMALL_ANGLE) & (w > 0.0)
    exact = ~series & (s > 0.0)
    factor = np.where(
        series,
        (1.0 - s**2 / (3.0 * np.where(series, w, 1.0) ** 2)) / np.where(series, w, 1.0),
        angle / np.where(exact, s, 1.0),
    )
    v = xyz * factor
    minus_one = (s[..., 0] == 0.0) & (w[..., 0] < 0.0)
    return np.where(minus_one[..., None], [np.pi, 0.0, 0.0], v)


def from_rotation_vector(rotation_vector: ArrayLike) -> Array:
    """Rotation vector ``θ û`` (rad) → unit quaternion ``exp(θ/2 · û)``."""
    return exp(0.5 * _vec(rotation_vector, "rotation_vector"))


def to_rotation_vector(q: ArrayLike) -> Array:
    """Unit quaternion → rotation vector ``θ û`` (rad) of the shortest rotation, ``θ ∈ [0, π]``."""
    q = normalise(q)
    q = np.where(q[..., :1] < 0.0, -q, q)
    return 2.0 * log(q)


def from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Rotation by ``angle`` (rad) about ``axis`` (any non-zero length): ``exp(θ/2 · û)``."""
    axis = _vec(axis, "axis")
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n < _TINY):
        raise ValueError("axis must be non-zero")
    angle = np.asarray(angle, dtype=np.float64)
    if not np.all(np.isfinite(angle)):
        raise ValueError("angle contains NaN or Inf")
    return from_rotation_vector(axis / n * angle[..., None])


def to_axis_angle(q: ArrayLike) -> tuple[Array, Array | float]:
    """Unit quaternion → ``(unit axis, angle ∈ [0, π])``; axis (1, 0, 0) for the identity."""
    rv = to_rotation_vector(q)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    axis = np.where(angle > 1e-12, rv / np.where(angle > 1e-12, angle, 1.0), [1.0, 0.0, 0.0])
    angle = angle[..., 0]
    return axis, float(angle) if angle.ndim == 0 else angle


def to_matrix(q: ArrayLike) -> Array:
    """Unit quaternion → rotation matrix ``R`` with ``R v = q ⊗ v ⊗ q*``; shape ``(..., 3, 3)``."""
    w, x, y, z = np.moveaxis(normalise(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(matrix: ArrayLike) -> Array:
    """Rotation matrix → unit quaternion with ``w ≥ 0`` (Shepperd's method, stable everywhere).

    Raises ``ValueError`` unless ``matrix`` is (..., 3, 3), finite and orthonormal with det +1
    (tolerance 1e-6).
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f"matrix: expected shape (..., 3, 3), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("matrix: contains NaN or Inf")
    eye = np.broadcast_to(np.eye(3), m.shape)
    if not np.allclose(m @ np.swapaxes(m, -1, -2), eye, atol=1e-6) or np.any(
        np.linalg.det(m) < 0
    ):
        raise ValueError("matrix: not a rotation (orthonormal, det +1)")
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    candidates = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, m[..., 2, 1] - m[..., 1, 2],
                      m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22,
                      m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                      1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                      m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )  # row i is 4·q_i·q (up to scale); pick the row with the largest diagonal term
    diag = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                     1 - m00 - m11 + m22], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def to_euler(q: ArrayLike) -> tuple[Array | float, Array | float, Array | float]:
    """Unit quaternion → ``(roll, pitch, yaw)`` in rad, intrinsic Z-Y'-X'' (yaw, then pitch,
    then roll: ``q = q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll)``), pitch ∈ [−π/2, π/2]."""
    w, x, y, z = np.moveaxis(normalise(q), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    if np.ndim(roll) == 0:
        return float(roll), float(pitch), float(yaw)
    return roll, pitch, yaw


def from_euler(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> Array:
    """``(roll, pitch, yaw)`` in rad → ``q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll)``.

    The inverse of :func:`to_euler`.
    """
    roll, pitch, yaw = (np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw))
    if not all(np.all(np.isfinite(a)) for a in (roll, pitch, yaw)):
        raise ValueError("euler angles contain NaN or Inf")
    zeros = np.zeros(np.broadcast(roll, pitch, yaw).shape)
    qx = from_rotation_vector(np.stack([roll + zeros, zeros, zeros], -1))
    qy = from_rotation_vector(np.stack([zeros, pitch + zeros, zeros], -1))
    qz = from_rotation_vector(np.stack([zeros, zeros, yaw + zeros], -1))
    return multiply(qz, multiply(qy, qx))


def _check_dt(dt: ArrayLike) -> Array:
    dt = np.asarray(dt, dtype=np.float64)
    if not np.all(np.isfinite(dt)) or np.any(dt < 0.0):
        raise ValueError("dt must be finite and ≥ 0")
    return dt


def integrate_exponential(q: ArrayLike, omega: ArrayLike, dt: ArrayLike) -> Array:
    """One step of eq. 1.10 in the ROS convention: ``q ⊗ exp(½ ω Δt)``.

    ``omega`` is the body rate (rad/s, sensor frame), ``dt`` in s. Exact for constant ``ω``;
    the result is renormalised so rounding never accumulates.
    """
    dt = _check_dt(dt)
    return normalise(multiply(normalise(q), exp(0.5 * _vec(omega, "omega") * dt[..., None])))


def integrate_first_order(q: ArrayLike, omega: ArrayLike, dt: ArrayLike) -> Array:
    """One step of eq. 1.9: ``q + ½ q ⊗ (0, ω) Δt``, renormalised. Local error O(Δt²)."""
    dt = _check_dt(dt)
    q = normalise(q)
    step = multiply(q, _pure(_vec(omega, "omega")))
    return normalise(q + 0.5 * step * dt[..., None])


def _integrate_batch(q0: ArrayLike, omegas: ArrayLike, dts: ArrayLike, exponential: bool) -> Array:
    q = normalise(q0)
    if q.shape != (4,):
        raise ValueError(f"q0: expected shape (4,), got {q.shape}")
    omegas = _vec(omegas, "omegas")
    dts = _check_dt(dts)
    if omegas.ndim != 2 or dts.shape != (omegas.shape[0],):
        raise ValueError(f"omegas (N, 3) and dts (N,) required, got {omegas.shape}, {dts.shape}")
    # The step quaternions are independent of the state: compute them vectorised, then chain.
    if exponential:
        steps = exp(0.5 * omegas * dts[:, None])
    else:
        steps = np.concatenate([np.ones((len(dts), 1)), 0.5 * omegas * dts[:, None]], axis=-1)
    out = np.empty((len(dts), 4))
    for k, step in enumerate(steps):
        q = multiply(q, step)
        q = q / np.linalg.norm(q)
        out[k] = q
    return out


def integrate_exponential_batch(q0: ArrayLike, omegas: ArrayLike, dts: ArrayLike) -> Array:
    """Apply :func:`integrate_exponential` for each row: returns ``(N, 4)``, row ``k`` being the
    orientation after step ``k`` (``q_{k+1} = q_k ⊗ exp(½ ω_k Δt_k)``)."""
    return _integrate_batch(q0, omegas, dts, exponential=True)


def integrate_first_order_batch(q0: ArrayLike, omegas: ArrayLike, dts: ArrayLike) -> Array:
    """Apply :func:`integrate_first_order` for each row; ``q + ½ q ⊗ ω Δt = q ⊗ (1, ½ ω Δt)``."""
    return _integrate_batch(q0, omegas, dts, exponential=False)

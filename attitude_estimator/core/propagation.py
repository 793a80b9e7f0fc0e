"""Gyro propagation: the rate of each step, its integration (eq 1.10) and the output prediction.

Three parts of :meth:`~.estimator.AttitudeEstimator.update`, in the order it calls them:

1. :class:`StepRate` turns the samples at the two ends of a step into the bias-corrected rate
   the step integrates, ``ω_k − b``: the mean of the instantaneous rate over the step
   (trapezoid, plus the curvature term with ``gyro_interpolation = parabolic``), or the sample
   itself (``gyro_sampling = interval_mean``); with ``gyro_coning`` also the second-order
   (coning) term of the rotation vector.
2. :func:`integrate_exponential` (eq 1.10, ``q ← q ⊗ exp(½ ω Δt)``) or
   :func:`integrate_first_order` (eq 1.9, ``q ← normalise(q + ½ q ⊗ ω Δt)``).
3. :class:`OutputPrediction` reports ``q ⊗ exp(½ (ω − b) τ_lat)``: the orientation predicted
   by the gyro latency ``τ_lat`` with this sample's rate (the state is not shifted).

Scalar maths on Python floats (numpy on 3- and 4-vectors costs more than the maths).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.core.scalar import IDENTITY, Quaternion, Vector, multiply, normalised

Integrator = Callable[[Quaternion, float, float, float, float], Quaternion]
"""``integrate(q, ω_x, ω_y, ω_z, Δt)``: ``q`` after turning at ``ω`` (rad/s) for ``Δt`` (s)."""

TINY_ROTATION2 = 1e-24
"""(rad/s)²: below this squared rate ``exp(½ωΔt)`` is taken to first order (``sin x / x → 1``)."""


class StepRate:
    """The bias-corrected rate of each step, from the samples at its ends (module docstring).

    ``last`` is the last raw sample (rad/s, sensor frame): the rate at the state's stamp.
    """

    def __init__(self, params: EstimatorParameters) -> None:
        self.configure(params)
        self.restart(0.0, 0.0, 0.0)

    def configure(self, params: EstimatorParameters) -> None:
        """How the IMU samples the rate (``gyro_sampling``, ``gyro_interpolation``,
        ``gyro_coning``)."""
        self.mean_of_ends = params.gyro_sampling == "instantaneous"
        self._parabolic = params.gyro_interpolation == "parabolic"
        self._coning = params.gyro_coning

    def restart(self, gx: float, gy: float, gz: float) -> None:
        """Start from the raw sample ``(gx, gy, gz)`` (rad/s): no curvature known yet."""
        self.last: Vector = (gx, gy, gz)
        self._slope: tuple[float, float, float, float] | None = None  # Δω/h (rad/s²), h (s)

    def step(self, dt: float, gx: float, gy: float, gz: float,
             bx: float, by: float, bz: float) -> Vector:
        """The rate (rad/s, bias ``b`` removed) to integrate over the ``dt`` s that end at the
        raw sample ``(gx, gy, gz)``."""
        px, py, pz = self.last
        self.last = (gx, gy, gz)
        if self.mean_of_ends:  # the interval's mean rate: trapezoid (+ curvature)
            rx, ry, rz = 0.5 * (px + gx), 0.5 * (py + gy), 0.5 * (pz + gz)
            if self._parabolic:
                # parabola through ω_k−2, ω_k−1, ω_k: its mean over (t_k−1, t_k] is the
                # trapezoid minus h² ω''/12 with ω'' = 2 (d_k − d_k−1) / (h + h_k−1),
                # d = Δω / h (removes the trapezoid's (ωΔt)²/12 error at low rates); only
                # while the steps are regular (within ±25 %)
                inv_h = 1.0 / dt
                dx, dy, dz = (gx - px) * inv_h, (gy - py) * inv_h, (gz - pz) * inv_h
                slope = self._slope
                if slope is not None and 0.8 * slope[3] < dt < 1.25 * slope[3]:
                    c = dt * dt / (6.0 * (dt + slope[3]))
                    rx -= c * (dx - slope[0])
                    ry -= c * (dy - slope[1])
                    rz -= c * (dz - slope[2])
                self._slope = (dx, dy, dz, dt)
        else:  # the sample is the interval's mean rate
            rx, ry, rz = gx, gy, gz
        wx = rx - bx
        wy = ry - by
        wz = rz - bz
        if self._coning:
            # the step's rotation vector to second order (Bortz, φ̇ = ω + ½ φ × ω): for a rate
            # linear over the step, ∫ω dt + (Δt²/12) ω_k−1 × ω_k; as a rate, + (Δt/12) (×)
            f = dt * (1.0 / 12.0)
            px -= bx
            py -= by
            pz -= bz
            cx, cy, cz = gx - bx, gy - by, gz - bz
            wx += f * (py * cz - pz * cy)
            wy += f * (pz * cx - px * cz)
            wz += f * (px * cy - py * cx)
        return wx, wy, wz


def integrate_exponential(q: Quaternion, wx: float, wy: float, wz: float,
                          dt: float) -> Quaternion:
    """Eq 1.10: ``q ⊗ exp(½ ω Δt)``, renormalised; ``ω`` rad/s (body frame), ``Δt`` s."""
    n2 = wx * wx + wy * wy + wz * wz
    if n2 > TINY_ROTATION2:
        n = math.sqrt(n2)
        h = 0.5 * n * dt
        c = math.cos(h)
        s = math.sin(h) / n
    else:
        c = 1.0
        s = 0.5 * dt
    qw, qx, qy, qz = q
    rw, rx, ry, rz = multiply(qw, qx, qy, qz, c, s * wx, s * wy, s * wz)
    inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)  # renormalised
    return (rw * inv, rx * inv, ry * inv, rz * inv)


def integrate_first_order(q: Quaternion, wx: float, wy: float, wz: float,
                          dt: float) -> Quaternion:
    """Eq 1.9: ``normalise(q + ½ q ⊗ ω Δt)`` (``q ⊗ (1, ½ ω Δt)``); ``ω`` rad/s, ``Δt`` s."""
    s = 0.5 * dt
    return normalised(*multiply(*q, 1.0, s * wx, s * wy, s * wz))  # (not the default)


INTEGRATORS: dict[str, Integrator] = {
    "exponential": integrate_exponential,
    "first_order": integrate_first_order,
}
"""The ``integrator`` parameter's choices."""


class OutputPrediction:
    """The reported orientation ``q ⊗ exp(½ (ω − b) τ_lat)`` (module docstring).

    ``rotation`` is the last ``exp(½ (ω − b) τ_lat)``; corrections of ``q`` between samples are
    reported with it (:meth:`again`).
    """

    def __init__(self, params: EstimatorParameters) -> None:
        self.configure(params)
        self.restart()

    def configure(self, params: EstimatorParameters) -> None:
        """``gyro_latency`` τ_lat (s)."""
        self._latency = params.gyro_latency

    def restart(self) -> None:
        """No rate seen yet: the output is the state."""
        self.rotation: Quaternion = IDENTITY

    def predict(self, q: Quaternion, wx: float, wy: float, wz: float) -> Quaternion:
        """The output for the state ``q`` and this sample's bias-corrected rate ``ω`` (rad/s)."""
        latency = self._latency
        if latency <= 0.0:
            return q
        n2 = wx * wx + wy * wy + wz * wz
        if n2 > TINY_ROTATION2:
            n = math.sqrt(n2)
            h = 0.5 * n * latency
            c = math.cos(h)
            s = math.sin(h) / n
        else:
            c = 1.0
            s = 0.5 * latency
        ex, ey, ez = s * wx, s * wy, s * wz
        self.rotation = (c, ex, ey, ez)
        qw, qx, qy, qz = q
        return multiply(qw, qx, qy, qz, c, ex, ey, ez)

    def again(self, q: Quaternion) -> Quaternion:
        """The output after ``q`` was corrected: ``q ⊗`` the last prediction's rotation."""
        return multiply(*q, *self.rotation)

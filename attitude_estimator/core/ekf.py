"""Error-state Kalman filter of the attitude estimator (runs at the correction rate).

Error state ``x = (δθ, δb)`` (world-frame attitude error rad, gyro-bias error rad/s), reset to 0
after every correction. Over an interval of ``T`` seconds in which the gyro was integrated at
the IMU rate, the closed-form transition and noise are

    F = [[I, −M], [0, I]],  M = Σ_k R(q_k) Δt_k,
    Q = diag(σ_g² T I + σ_s² θ diag(1, 1, 0), σ_bw² T I)   (isotropic gyro noise is rotation
                                                            invariant),

with ``θ = T √(Σ|ω_k|² / n)`` (rad) the angle turned in the interval (RMS rate of its ``n``
samples): gyro scale-factor and misalignment errors ``σ_s`` (``gyro_rotation_noise``,
rad/√rad) grow with the rotation, so the tilt is trusted less, and corrected harder, while
turning fast than while translating with little rotation. They enter the tilt axes (world x,
y) only: the heading's share is the 9D heading's own ``heading_rotation_noise``
(:mod:`.heading`), so the two are not counted twice.

``M`` comes from the :class:`~.interval.TransitionSums` ``T`` and ``S_ij = Σ q_i q_j Δt`` that
the estimator keeps per sample (for a unit quaternion ``R(q)`` is linear in the products
``q_i q_j``).

Measurements:

* gravity direction: the horizontal components of the normalised, world-frame low-pass filtered
  accelerometer, noise ``σ_dir² / T``. The low-pass content is a weighted mean of past errors,
  ``δθ(t_k) = δθ(t) + (S(t) − S(t_k)) δb`` (``S = ∫R dt``), so the model includes the lag:
  ``ĝ ≈ z + z × (δθ + Λ₂ δb)``, i.e. ``H = [H_θ, H_θ Λ₂]`` with ``H_θ = [[0, −1, 0], [1, 0, 0]]``
  and ``Λ_i = S − LP_i[S]`` kept recursively at the correction rate; after the update each
  low-pass stage is rotated by ``δθ + Λ_i δb``. Skipped when ``||ā| − g|/g`` of the interval's
  mean specific force ``ā`` exceeds ``gate_accel_deviation`` (vibration averages out of ``ā``);
  soft-gated above ``innovation_gate`` (Mahalanobis distance ``d``: noise × ``d²/gate²``);
* gyro bias at rest (:mod:`.rest` decides): the interval's mean rate, ``H = [0, I]``, noise
  ``σ_g²/T + σ_rest²``;
* magnetometer heading (:meth:`GravityEkf.update_heading`, used by :mod:`.heading`): the gain
  is restricted to δθ_z, so only row and column z of ``P`` change. The {δθ_x, δθ_y, δb} block
  never reads them (the gravity and rest measurements have zero z columns in δθ, ``F`` never
  maps δθ_z anywhere, ``Q_θθ`` is isotropic), which is why the magnetometer never tilts.

Kalman algebra: filterpy. Measured on this machine (CPython 3.11, numpy 2.4, 6 states, 2
measurements): ``KalmanFilter.predict() + update()`` ≈ 19 µs, the functional
``filterpy.kalman.predict + update`` ≈ 22 µs, so the class is used for the common path
(predict + gravity update, Joseph-form covariance update) and the functional ``update`` for the
occasional 3-D rest measurement. The covariance is symmetrised after each correction.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from filterpy.kalman import KalmanFilter
from filterpy.kalman import update as kalman_update
from numpy.typing import NDArray

from attitude_estimator.core.interval import MotionSums, TransitionSums
from attitude_estimator.core.parameters import EstimatorParameters, low_pass_constants
from attitude_estimator.core.rest import RestDetector


class Correction(NamedTuple):
    """What one EKF update asks the estimator to apply (rotation vectors in rad, world frame).

    ``attitude`` = δθ for ``q ← exp(½δθ) ⊗ q``; ``stage1`` / ``stage2`` = ``δθ + Λ_i δb`` for
    the two low-pass stages; ``gyro_bias`` = the corrected, clipped bias (rad/s).
    """

    attitude: tuple[float, float, float]
    stage1: tuple[float, float, float]
    stage2: tuple[float, float, float]
    gyro_bias: tuple[float, float, float]


_H_GRAVITY = np.array([[0.0, -1.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
_H_BIAS = np.hstack([np.zeros((3, 3)), np.eye(3)])


def transition_matrix(sums: TransitionSums) -> NDArray[np.float64]:
    """``M = Σ R(q_k) Δt_k`` (3×3, s) from the interval's :class:`TransitionSums`."""
    T, sxx, syy, szz, sxy, sxz, syz, swx, swy, swz = sums
    return np.array([
        [T - 2.0 * (syy + szz), 2.0 * (sxy - swz), 2.0 * (sxz + swy)],
        [2.0 * (sxy + swz), T - 2.0 * (sxx + szz), 2.0 * (syz - swx)],
        [2.0 * (sxz - swy), 2.0 * (syz + swx), T - 2.0 * (sxx + syy)],
    ])


class GravityEkf:
    """Covariance and measurements of the error-state EKF (state ``P``, 6×6)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.params = params
        self.configure()
        self._kf = KalmanFilter(dim_x=6, dim_z=2)
        self._kf.H = _H_GRAVITY.copy()
        self._zero_x = np.zeros((6, 1))
        self.rest = RestDetector(params)
        self.reset()

    def configure(self) -> None:
        """Derived noise constants from ``self.params``."""
        self._qg = self.params.gyro_noise_density ** 2
        self._qb = self.params.gyro_bias_random_walk ** 2
        self._qs = self.params.gyro_rotation_noise ** 2
        self._stage_tau, self._kappa = low_pass_constants(self.params)

    def set_parameters(self, params: EstimatorParameters) -> None:
        """Use ``params`` from the next correction on (state and covariance kept)."""
        self.params = self.rest.params = params
        self.configure()

    def reset(self) -> None:
        """Prior: tilt ``init_tilt_sigma``, heading unknown (σ = π), bias from the parameters."""
        sb = self.params.gyro_bias_initial_sigma
        self.P = np.diag([0.0, 0.0, 0.0, sb * sb, sb * sb, sb * sb])
        self.initialise(keep_bias=True)

    def initialise(self, keep_bias: bool) -> None:
        """Fresh attitude covariance after an accelerometer alignment (bias block kept or not)."""
        p = self.params
        P = np.zeros((6, 6))
        st = p.init_tilt_sigma
        P[0, 0] = P[1, 1] = st * st
        P[2, 2] = math.pi ** 2
        if keep_bias:
            P[3:, 3:] = self.P[3:, 3:]
        else:
            P[3:, 3:] = np.eye(3) * p.gyro_bias_initial_sigma ** 2
        self.P = P
        self.gating_active = False
        self.rest.restart()
        # lag of the low-pass stages: Λ_i = S(t) − LP_i[S](t), S = ∫R dt (see correct())
        self._lag1 = np.zeros((3, 3))
        self._lag2 = np.zeros((3, 3))
        self._n_corr = 0
        self._time = 0.0

    # ------------------------------------------------------------------ propagation
    def _transition(self, sums: TransitionSums, turned: float = 0.0
                    ) -> tuple[NDArray, NDArray, NDArray]:
        """``F``, ``Q`` and ``M`` of one interval that turned by ``turned`` rad (see module
        docstring)."""
        T = sums.span
        F = np.eye(6)
        M = transition_matrix(sums)
        F[:3, 3:] = -M
        qg = self._qg * T
        qt = qg + self._qs * turned  # tilt only: the heading has its own (core/heading.py)
        Q = np.diag([qt, qt, qg] + [self._qb * T] * 3)
        return F, Q, M

    def propagate(self, sums: TransitionSums) -> None:
        """Covariance only (gyro-only mode): ``P ← F P Fᵀ + Q``."""
        F, Q, _ = self._transition(sums)
        self.P = F @ self.P @ F.T + Q

    def attitude_covariance(self, sums: TransitionSums) -> NDArray[np.float64]:
        """World-frame attitude covariance (3×3, rad²) propagated from the last correction over
        the samples summed in ``sums``."""
        P = self.P
        M = transition_matrix(sums)
        Ptb = P[:3, 3:] @ M.T
        return (P[:3, :3] - Ptb - Ptb.T + M @ P[3:, 3:] @ M.T
                + np.eye(3) * (self._qg * sums.span))

    def attitude_covariances(self, snaps: list[tuple[NDArray, TransitionSums] | None]
                             ) -> NDArray[np.float64]:
        """Vectorised :meth:`attitude_covariance` for ``[(P, sums) | None, ...]`` (NaN rows for
        None): ``(N, 3, 3)`` rad²."""
        n = len(snaps)
        out = np.full((n, 3, 3), np.nan)
        idx = [i for i, s in enumerate(snaps) if s is not None]
        if not idx:
            return out
        P = np.array([snaps[i][0] for i in idx])
        a = np.array([snaps[i][1] for i in idx])
        T, sxx, syy, szz, sxy, sxz, syz, swx, swy, swz = a.T
        M = np.empty((len(idx), 3, 3))
        M[:, 0, 0] = T - 2 * (syy + szz)
        M[:, 0, 1] = 2 * (sxy - swz)
        M[:, 0, 2] = 2 * (sxz + swy)
        M[:, 1, 0] = 2 * (sxy + swz)
        M[:, 1, 1] = T - 2 * (sxx + szz)
        M[:, 1, 2] = 2 * (syz - swx)
        M[:, 2, 0] = 2 * (sxz - swy)
        M[:, 2, 1] = 2 * (syz + swx)
        M[:, 2, 2] = T - 2 * (sxx + syy)
        Mt = M.transpose(0, 2, 1)
        Ptb = P[:, :3, 3:] @ Mt
        C = (P[:, :3, :3] - Ptb - Ptb.transpose(0, 2, 1) + M @ P[:, 3:, 3:] @ Mt
             + np.eye(3) * (self._qg * T)[:, None, None])
        out[idx] = C
        return out

    # ------------------------------------------------------------------ correction
    @property
    def at_rest(self) -> bool:
        """The rest detector's verdict at the last correction."""
        return self.rest.at_rest

    def correct(self, sums: TransitionSums, motion: MotionSums,
                gravity_lp: tuple[float, float, float], bias: tuple[float, float, float],
                hold: bool = False, trusted: bool = False) -> Correction | None:
        """Predict over the interval, fuse gravity (and the rest bias); ``hold`` skips gravity,
        ``trusted`` (a quasi-static interval) skips the soft innovation gate.

        Returns the :class:`Correction` to apply, or None if nothing was fused (the covariance
        is still propagated).
        """
        p = self.params
        T = sums.span
        self._time += T
        kf = self._kf
        # angle turned ≈ T × RMS rate of the interval's samples
        turned = T * math.sqrt(motion.gyro_square / motion.count) if motion.count else 0.0
        F, Q, M = self._transition(sums, turned)
        kf.x = self._zero_x.copy()
        kf.P = self.P
        kf.F = F
        kf.Q = Q
        kf.predict()
        fused = False
        # ---- lag of the low-pass: its content is a weighted mean of past attitude errors,
        # δθ(t_k) = δθ(t) + (S(t) − S(t_k)) δb, so LP_i ≈ δθ + Λ_i δb with Λ_i = S − LP_i[S];
        # recursively (correction rate): Λ1 ← (1−k)(Λ1 + M), Λ2 ← (1−k)(Λ2 + M) + k Λ1.
        self._n_corr += 1
        # With the feedback κ of the low-pass (.interval.low_pass_step), S ← S + M, then
        # Λ1 ← Λ1 − k (Λ2 − κ (Λ2 − Λ1)), Λ2 ← Λ2 − k (Λ2 − Λ1) (κ = 1: the two-stage form).
        stage_tau, kappa = self._stage_tau, self._kappa
        k = min(1.0, T / stage_tau) if stage_tau > 0 else 1.0
        averaging = self._time <= p.init_time and 1.0 / self._n_corr > k
        if averaging:
            k = 1.0 / self._n_corr
        lag1 = self._lag1 + M
        lag2 = self._lag2 + M
        lag1 = self._lag1 = lag1 - k * (lag2 - kappa * (lag2 - lag1))
        lag2 = self._lag2 = lag1.copy() if averaging else lag2 - k * (lag2 - lag1)
        rest_rate = self.rest.update(T, motion)
        # ---- gravity direction (skipped when the interval's mean specific force is far from g;
        # the vector mean lets vibration average out)
        inv_n = 1.0 / motion.count
        mean_a = math.sqrt((motion.accel_x * inv_n) ** 2 + (motion.accel_y * inv_n) ** 2
                           + (motion.accel_z * inv_n) ** 2)
        m_dev = abs(mean_a - p.gravity) / p.gravity
        gx, gy, gz = gravity_lp
        gn = math.sqrt(gx * gx + gy * gy + gz * gz)
        self.gating_active = hold or m_dev > p.gate_accel_deviation or gn <= 0.0
        if not self.gating_active:
            zx, zy = gx / gn, gy / gn
            r = p.gravity_direction_noise ** 2 / T
            H = np.empty((2, 6))
            H[:, :3] = _H_GRAVITY[:, :3]
            H[0, 3:] = -lag2[1]
            H[1, 3:] = lag2[0]
            S = H @ kf.P @ H.T
            s00, s01, s11 = S[0, 0] + r, S[0, 1], S[1, 1] + r
            d2 = (s11 * zx * zx - 2.0 * s01 * zx * zy + s00 * zy * zy) / (s00 * s11 - s01 * s01)
            gate2 = p.innovation_gate ** 2
            if d2 > gate2 and not trusted:  # soft gate: inflate the noise so the innovation
                # sits at the gate; not when the interval was quasi-static (then ā is gravity)
                r *= d2 / gate2
            kf.update(np.array([[zx], [zy]]), R=np.eye(2) * r, H=H)
            fused = True
        x = kf.x.reshape(6)
        P = kf.P
        # ---- gyro bias at rest
        if rest_rate is not None:
            r = rest_rate.variance + p.rest_rate_sigma ** 2
            z = np.array([rest_rate.gyro_x - bias[0], rest_rate.gyro_y - bias[1],
                          rest_rate.gyro_z - bias[2]])
            x, P = kalman_update(x, P, z, np.eye(3) * r, _H_BIAS)
            fused = True
        self.P = 0.5 * (P + P.T)
        if not fused:
            return None
        bmax = p.gyro_bias_max
        new_bias = tuple(min(bmax, max(-bmax, b + float(d)))
                         for b, d in zip(bias, x[3:], strict=True))
        dtheta, dbias = x[:3], x[3:]
        c1 = dtheta + lag1 @ dbias
        c2 = dtheta + lag2 @ dbias
        return Correction(tuple(dtheta.tolist()), tuple(c1.tolist()), tuple(c2.tolist()),
                          new_bias)

    # ------------------------------------------------------------------ magnetometer heading
    def update_heading(self, z: float, hx: float, hy: float, r: float,
                       gate: float) -> tuple[float, float]:
        """Heading-only measurement ``z = hᵀ x + v``, ``h = (h_x, h_y, 1, 0, 0, 0)``,
        ``v ~ N(0, r)`` (rad, rad²); returns ``(ψ, d)``: the heading correction (rad, about
        world z) and the innovation's Mahalanobis distance.

        ``z`` is the azimuth error of the world-frame field; ``h_x, h_y`` say how a tilt error
        shifts it (:mod:`.heading`). The gain is restricted to δθ_z: ``K = k e_z`` with
        ``k = (P h)_z / S``, ``S = hᵀ P h + r`` (the optimal gain on that subspace: the trace
        cost separates per row), and the covariance follows the Joseph form
        ``P⁺ = (I − K hᵀ) P (I − K hᵀ)ᵀ + K r Kᵀ``, valid for any gain. ``I − K hᵀ`` differs
        from ``I`` only in row z, so ``P⁺`` differs from ``P`` only in row and column z: the
        tilt and bias estimates and their covariance are untouched. Above ``gate`` σ the noise
        is inflated so that the innovation sits at the gate (soft gate).
        """
        P = self.P
        ph = hx * P[:, 0] + hy * P[:, 1] + P[:, 2]  # P h
        hph = float(hx * ph[0] + hy * ph[1] + ph[2])
        s = hph + r
        d2 = z * z / s
        if d2 > gate * gate:
            s = hph + r * d2 / (gate * gate)
        k = float(ph[2]) / s
        column = P[:, 2] - k * ph
        column[2] = P[2, 2] - 2.0 * k * ph[2] + k * k * s
        P = P.copy()  # a new array: snapshots hold the old one
        P[:, 2] = column
        P[2, :] = column
        self.P = P
        return k * z, math.sqrt(d2)

    def rotate_heading(self, c: float, s: float) -> None:
        """Reset Jacobian of a rotation of the estimate by ψ about world z (``c, s = cos ψ,
        sin ψ``): the world-frame attitude error turns with the frame, ``P ← G P Gᵀ`` with
        ``G = diag(R_z(ψ), I)``, and so do the low-pass lags, ``Λ_i ← R_z Λ_i``."""
        G = np.eye(6)
        G[0, 0] = G[1, 1] = c
        G[0, 1] = -s
        G[1, 0] = s
        self.P = G @ self.P @ G.T
        Rz = G[:3, :3]
        self._lag1 = Rz @ self._lag1
        self._lag2 = Rz @ self._lag2

    def add_heading_variance(self, variance: float) -> None:
        """``P_zz += variance`` (rad²): heading noise that only the magnetometer's use knows of
        (it touches neither the tilt nor the bias block)."""
        P = self.P.copy()
        P[2, 2] += variance
        self.P = P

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

Kalman algebra: filterpy's ``KalmanFilter`` (``predict()``, then ``update()`` for gravity and
for the rest bias, Joseph-form covariance), with its ``inv`` hook set to the closed-form 2×2 /
3×3 :func:`small_inverse`. The covariance is symmetrised after each correction. What is ours
around it is written for CPython's cost model, measured on a 2-core AMD EPYC:
numpy's per-call overhead (1–3 µs) is most of the cost of 6×6 algebra, so arrays are built
from flat lists, constant matrices are module constants, and the scalar bookkeeping stays in
floats. A correction then costs ≈ 60 % of a straightforward version (``bench/tune_core.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from attitude_estimator.core.interval import MotionSums, TransitionSums
from attitude_estimator.core.parameters import EstimatorParameters, low_pass_constants
from attitude_estimator.core.rest import RestDetector, RestMeasurement
from attitude_estimator.core.scalar import Vector

Array = float | NDArray[np.float64]
"""A float, or an array of them (:func:`_transition_entries` serves both)."""


class Correction(NamedTuple):
    """What one EKF update asks the estimator to apply (rotation vectors in rad, world frame).

    ``attitude`` = δθ for ``q ← exp(½δθ) ⊗ q``; ``stage1`` / ``stage2`` = ``δθ + Λ_i δb`` for
    the two low-pass stages; ``gyro_bias`` = the corrected, clipped bias (rad/s).
    """

    attitude: tuple[float, float, float]
    stage1: tuple[float, float, float]
    stage2: tuple[float, float, float]
    gyro_bias: tuple[float, float, float]


_H_BIAS = np.hstack([np.zeros((3, 3)), np.eye(3)])
_IDENTITY6 = np.eye(6)
_ZERO6 = np.zeros((6, 6))
_IDENTITY2 = np.eye(2)
_IDENTITY3 = np.eye(3)


def small_inverse(S: NDArray[np.float64]) -> NDArray[np.float64]:
    """``S⁻¹`` of a 2×2 or 3×3 matrix in closed form (adjugate / determinant), else numpy's.

    Set as filterpy's ``KalmanFilter.inv`` (its documented hook for the inverse): the same
    result as ``numpy.linalg.inv`` to rounding (the innovation covariances here are well
    conditioned: ``S = H P Hᵀ + R`` with ``R ≻ 0``), in 1–2 µs instead of 6 at these sizes,
    where LAPACK's call overhead is most of the cost.
    """
    if S.shape == (2, 2):
        (a, b), (c, d) = S.tolist()
        u = 1.0 / (a * d - b * c)
        return np.array([d * u, -b * u, -c * u, a * u]).reshape(2, 2)
    if S.shape == (3, 3):
        (a, b, c), (d, e, f), (g, h, i) = S.tolist()
        A, B, C = e * i - f * h, f * g - d * i, d * h - e * g  # cofactors of row 0, ...
        u = 1.0 / (a * A + b * B + c * C)
        return np.array([A * u, (c * h - b * i) * u, (b * f - c * e) * u,
                         B * u, (a * i - c * g) * u, (c * d - a * f) * u,
                         C * u, (b * g - a * h) * u, (a * e - b * d) * u]).reshape(3, 3)
    return np.asarray(np.linalg.inv(S), dtype=np.float64)


def _transition_entries(T: Array, sxx: Array, syy: Array, szz: Array, sxy: Array, sxz: Array,
                        syz: Array, swx: Array, swy: Array, swz: Array) -> tuple[Array, ...]:
    """The nine entries of ``M = Σ R(q_k) Δt_k`` (row by row) from the :class:`TransitionSums`
    fields, for floats or for arrays of them alike."""
    return (T - 2.0 * (syy + szz), 2.0 * (sxy - swz), 2.0 * (sxz + swy),
            2.0 * (sxy + swz), T - 2.0 * (sxx + szz), 2.0 * (syz - swx),
            2.0 * (sxz - swy), 2.0 * (syz + swx), T - 2.0 * (sxx + syy))


def transition_matrix(sums: TransitionSums) -> NDArray[np.float64]:
    """``M = Σ R(q_k) Δt_k`` (3×3, s) from the interval's :class:`TransitionSums`."""
    # (a flat list and a reshape: half the cost of nested lists)
    return np.array(_transition_entries(*sums)).reshape(3, 3)


def transition_matrices(sums: NDArray[np.float64]) -> NDArray[np.float64]:
    """``M`` of each row of ``sums`` ((N, 10) :class:`TransitionSums` fields): (N, 3, 3), s."""
    return np.stack(_transition_entries(*sums.T), axis=-1).reshape(-1, 3, 3)


class GravityEkf:
    """Covariance and measurements of the error-state EKF (state ``P``, 6×6)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.params = params
        self.configure()
        self._kf = KalmanFilter(dim_x=6, dim_z=2)
        self._kf.inv = small_inverse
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
        self._lags = np.zeros((2, 3, 3))
        self._n_corr = 0
        self._time = 0.0

    # ------------------------------------------------------------------ propagation
    def _transition(self, sums: TransitionSums, turned: float = 0.0
                    ) -> tuple[NDArray, NDArray, NDArray]:
        """``F``, ``Q`` and ``M`` of one interval that turned by ``turned`` rad (see module
        docstring). New arrays each time (filterpy keeps references to them)."""
        T = sums.span
        M = transition_matrix(sums)
        F = _IDENTITY6.copy()
        F[:3, 3:] = -M
        qg = self._qg * T
        qt = qg + self._qs * turned  # tilt only: the heading has its own (core/heading.py)
        qb = self._qb * T
        Q = _ZERO6.copy()
        Q[0, 0] = Q[1, 1] = qt
        Q[2, 2] = qg
        Q[3, 3] = Q[4, 4] = Q[5, 5] = qb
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
        given = [(i, s) for i, s in enumerate(snaps) if s is not None]
        if not given:
            return out
        idx = [i for i, _ in given]
        P = np.array([s[0] for _, s in given])
        sums = np.array([s[1] for _, s in given])
        T = sums[:, 0]
        M = transition_matrices(sums)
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

    def correct(self, sums: TransitionSums, motion: MotionSums, gravity: Vector, bias: Vector,
                hold: bool = False, trusted: bool = False) -> Correction | None:
        """Predict over the interval, fuse the gravity direction (and the rest bias).

        ``gravity`` is the low-passed world-frame specific force (m/s²), ``bias`` the current
        gyro bias (rad/s); ``hold`` skips gravity, ``trusted`` (a quasi-static interval) skips
        its soft innovation gate. Returns the :class:`Correction` to apply, or None if nothing
        was fused (the covariance is still propagated).
        """
        T = sums.span
        self._time += T
        kf = self._kf
        # angle turned ≈ T × RMS rate of the interval's samples
        turned = T * math.sqrt(motion.gyro_square / motion.samples) if motion.samples else 0.0
        F, Q, M = self._transition(sums, turned)
        kf.x = self._zero_x  # the error state starts at 0 (filterpy never writes x in place)
        kf.P = self.P
        kf.F = F
        kf.Q = Q
        kf.predict()
        lags = self._update_lags(M, T)
        rest_rate = self.rest.update(T, motion)
        gx, gy, gz = gravity
        gn = math.sqrt(gx * gx + gy * gy + gz * gz)
        self.gating_active = hold or self._far_from_gravity(motion) or gn <= 0.0
        fused = False
        if not self.gating_active:
            self._fuse_gravity(gx / gn, gy / gn, lags[1], T, trusted)
            fused = True
        if rest_rate is not None:
            self._fuse_rest(rest_rate, bias)
            fused = True
        x = kf.x.reshape(6)
        P = kf.P + kf.P.T  # symmetrised (a new array: snapshots hold the old one)
        P *= 0.5
        self.P = P
        if not fused:
            return None
        return self._correction(x, lags, bias)

    def _update_lags(self, M: NDArray[np.float64], T: float) -> NDArray[np.float64]:
        """The low-pass lags ``(Λ1, Λ2)`` (2×3×3, s) after an interval of ``T`` s with
        transition ``M``.

        The low-pass content is a weighted mean of past attitude errors,
        ``δθ(t_k) = δθ(t) + (S(t) − S(t_k)) δb``, so ``LP_i ≈ δθ + Λ_i δb`` with
        ``Λ_i = S − LP_i[S]``. Recursively at the correction rate, with the low-pass step of
        :func:`.gravity.low_pass_step` (feedback κ): ``S ← S + M``, i.e. ``Λ_i ← Λ_i + M``, then
        ``Λ1 ← Λ1 − k (Λ2 − κ (Λ2 − Λ1))`` and ``Λ2 ← Λ2 − k (Λ2 − Λ1)`` with the new Λ1
        (κ = 1: two cascaded stages); both at once as ``(Λ1, Λ2) ← A (Λ1 + M, Λ2 + M)``.
        """
        self._n_corr += 1
        stage_tau, kappa = self._stage_tau, self._kappa
        k = min(1.0, T / stage_tau) if stage_tau > 0 else 1.0
        averaging = self._time <= self.params.init_time and 1.0 / self._n_corr > k
        if averaging:
            k = 1.0 / self._n_corr
        a, b = 1.0 - k * kappa, -k * (1.0 - kappa)  # Λ1 = a (Λ1 + M) + b (Λ2 + M)
        mixing = (np.array([a, b, a, b]) if averaging  # stage 2 copies stage 1
                  else np.array([a, b, k * a, 1.0 - k + k * b])).reshape(2, 2)
        self._lags = (mixing @ (self._lags + M).reshape(2, 9)).reshape(2, 3, 3)
        return self._lags

    def _far_from_gravity(self, motion: MotionSums) -> bool:
        """True when the interval's mean specific force ``ā`` deviates from ``g`` by more than
        ``gate_accel_deviation`` (relative): the gravity direction is then skipped (the vector
        mean lets vibration average out)."""
        p = self.params
        inv_n = 1.0 / motion.samples
        mean_a = math.sqrt((motion.accel_x * inv_n) ** 2 + (motion.accel_y * inv_n) ** 2
                           + (motion.accel_z * inv_n) ** 2)
        return abs(mean_a - p.gravity) / p.gravity > p.gate_accel_deviation

    def _fuse_gravity(self, zx: float, zy: float, lag2: NDArray[np.float64], T: float,
                      trusted: bool) -> None:
        """The gravity direction ``(z_x, z_y)`` (horizontal part of the normalised low-pass
        output) with ``H = [H_θ, H_θ Λ₂]``, noise ``σ_dir² / T``, soft-gated above
        ``innovation_gate`` unless the interval was quasi-static (``trusted``: then ā is
        gravity)."""
        p = self.params
        kf = self._kf
        r = p.gravity_direction_noise ** 2 / T
        (l00, l01, l02), (l10, l11, l12) = lag2[:2].tolist()
        H = np.array([0.0, -1.0, 0.0, -l10, -l11, -l12, 1.0, 0.0, 0.0, l00, l01, l02]
                     ).reshape(2, 6)
        (s00, s01), (_, s11) = (H @ kf.P @ H.T).tolist()  # H P Hᵀ (as floats)
        s00 += r
        s11 += r
        d2 = (s11 * zx * zx - 2.0 * s01 * zx * zy + s00 * zy * zy) / (s00 * s11 - s01 * s01)
        gate2 = p.innovation_gate ** 2
        if d2 > gate2 and not trusted:  # soft gate: the innovation sits at the gate
            r *= d2 / gate2
        kf.R = _IDENTITY2 * r  # (as kf.R, not R=: filterpy tests a given R for a scalar)
        kf.update(np.array([zx, zy]).reshape(2, 1), H=H)

    def _fuse_rest(self, rest_rate: RestMeasurement, bias: Vector) -> None:
        """The gyro bias measured at rest: ``H = [0, I]``, noise its variance plus
        ``rest_rate_sigma²``."""
        kf = self._kf
        kf.R = _IDENTITY3 * (rest_rate.variance + self.params.rest_rate_sigma ** 2)
        kf.update(np.array([rest_rate.gyro_x - bias[0], rest_rate.gyro_y - bias[1],
                            rest_rate.gyro_z - bias[2]]).reshape(3, 1), H=_H_BIAS)

    def _correction(self, x: NDArray[np.float64], lags: NDArray[np.float64],
                    bias: Vector) -> Correction:
        """The error state ``x = (δθ, δb)`` as a :class:`Correction` (bias clipped to
        ``gyro_bias_max``; each low-pass stage's rotation ``δθ + Λ_i δb``)."""
        bmax = self.params.gyro_bias_max
        tx, ty, tz, dbx, dby, dbz = x.tolist()
        new_bias = (min(bmax, max(-bmax, bias[0] + dbx)), min(bmax, max(-bmax, bias[1] + dby)),
                    min(bmax, max(-bmax, bias[2] + dbz)))
        stage1, stage2 = (x[:3] + lags @ x[3:]).tolist()  # δθ + Λ_i δb
        return Correction((tx, ty, tz), tuple(stage1), tuple(stage2), new_bias)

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
        self._lags = Rz @ self._lags

    def add_heading_variance(self, variance: float) -> None:
        """``P_zz += variance`` (rad²): heading noise that only the magnetometer's use knows of
        (it touches neither the tilt nor the bias block)."""
        P = self.P.copy()
        P[2, 2] += variance
        self.P = P

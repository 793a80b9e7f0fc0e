"""The core's seams: world-frame table, output prediction, hot-path maths, public snapshot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core import scalar
from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.ekf import small_inverse
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.frames import WORLD_FRAMES, WorldFrame, world_frame
from attitude_estimator.core.outcome import (
    ACCEPTED,
    CORE_OUTCOMES,
    NODE_ONLY,
    REJECTION_REASONS,
    Outcome,
)
from attitude_estimator.core.parameters import STANDARD_GRAVITY, EstimatorParameters

G = STANDARD_GRAVITY
RNG = np.random.default_rng(11)


def _turning_stream(n: int = 1200, rate: float = 400.0):
    """Varying rates about all axes with a constant bias; accelerometer consistent with it."""
    t = 1.0 + np.arange(n) / rate
    omega = np.stack([0.8 * np.sin(1.3 * t), 0.5 * np.cos(0.7 * t), 1.1 * np.sin(0.4 * t)], 1)
    q = quat.integrate_exponential_batch(quat.IDENTITY, omega[1:], np.diff(t))
    q = np.vstack([quat.IDENTITY, q])
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    gyro = omega + np.array([0.01, -0.02, 0.005]) + RNG.normal(0.0, 0.01, omega.shape)
    return t, gyro, accel + RNG.normal(0.0, 0.05, accel.shape)


# ------------------------------------------------------------------------ world frames
def test_every_world_frame_parameter_value_has_one_table_entry() -> None:
    choices = EstimatorParameters.field_metadata()["world_frame"]["choices"]
    assert choices == tuple(WORLD_FRAMES) and {"enu", "ned"} <= set(choices)
    for name, frame in WORLD_FRAMES.items():
        assert frame.name == name
        assert math.isclose(sum(c * c for c in frame.from_enu), 1.0, rel_tol=1e-15)
        np.testing.assert_allclose(frame.matrix, quat.to_matrix(frame.from_enu), atol=1e-15)


def test_unknown_world_frame_raises_instead_of_falling_back() -> None:
    with pytest.raises(ValueError, match="unknown world frame 'nwu'"):
        world_frame("nwu")
    with pytest.raises(ValueError, match="world_frame"):
        EstimatorParameters(world_frame="NED ")


def test_a_new_frame_is_one_entry(monkeypatch: pytest.MonkeyPatch) -> None:
    """NWU (x north, y west, z up) added to the table is what the estimator reports."""
    s = math.sqrt(0.5)
    monkeypatch.setitem(WORLD_FRAMES, "nwu", WorldFrame("nwu", "north-west-up", (s, 0.0, 0.0, -s)))
    params = EstimatorParameters()
    object.__setattr__(params, "world_frame", "nwu")  # the choices were fixed at import
    est = AttitudeEstimator(params)
    est.update(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, G)  # level, sensor x pointing east
    x_axis = quat.rotate(np.array(est.quaternion), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(x_axis, (0.0, -1.0, 0.0), atol=1e-12)  # east = −y (west)


def test_ned_reports_gravity_reaction_down_and_rotates_the_covariance() -> None:
    t, g, a = _turning_stream(800)
    enu = estimate_batch(t, g, a)
    ned = estimate_batch(t, g, a, EstimatorParameters(world_frame="ned"))
    r = WORLD_FRAMES["ned"].from_enu
    np.testing.assert_allclose(ned.quaternions, quat.multiply(r, enu.quaternions), atol=1e-15)
    m = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # N = y, E = x, D = −z
    np.testing.assert_array_equal(ned.covariances, m @ enu.covariances @ m.T)
    up = quat.rotate(ned.quaternions[-1], a[-1])  # specific force at (near) rest
    assert up[2] < -0.9 * G


# ------------------------------------------------------------------------ output prediction
@pytest.mark.parametrize("latency", [0.0025, 0.02])
def test_gyro_latency_reports_the_state_predicted_by_the_bias_corrected_rate(latency) -> None:
    """Output = q ⊗ exp(½ (ω − b) τ) after every sample, corrections included; the state
    itself is the same as without prediction."""
    t, g, a = _turning_stream()
    predicted = AttitudeEstimator(EstimatorParameters(gyro_latency=latency))
    state = AttitudeEstimator(EstimatorParameters(gyro_latency=0.0))
    for k in range(len(t)):
        bias = np.array(state.gyro_bias)  # the bias the rate of this sample is corrected with
        assert predicted.update(t[k], *g[k], *a[k]) is state.update(t[k], *g[k], *a[k])
        assert predicted.gyro_bias == state.gyro_bias
        if k == 0:
            continue
        expected = quat.multiply(np.array(state.quaternion),
                                 quat.exp(0.5 * (g[k] - bias) * latency))
        np.testing.assert_allclose(predicted.quaternion, expected, atol=2e-16, rtol=0)


# ------------------------------------------------------------------------ gyro timing
@pytest.mark.parametrize("rate_hz", [5.0, 48.0, 400.0])
def test_parabolic_interpolation_integrates_a_quadratic_rate_exactly(rate_hz: float) -> None:
    """ω(t) = a + b t + c t² about a fixed axis: after the first two steps (the curvature
    needs three samples) each step adds exactly ∫ω dt; the trapezoid errs by c h³/6."""
    a, b, c = 0.3, 0.8, -0.25
    t = 1.0 + np.arange(int(2.0 * rate_hz) + 1) / rate_hz
    omega = a + b * t + c * t * t
    angle = a * t + b * t ** 2 / 2 + c * t ** 3 / 3  # ∫ω dt
    gyro = np.outer(omega, [0.0, 0.0, 1.0])
    accel = np.tile([0.0, 0.0, G], (len(t), 1))
    errors = {}
    for interpolation in ("parabolic", "linear"):
        p = EstimatorParameters(use_ekf=False, gyro_latency=0.0, gyro_interpolation=interpolation)
        q = estimate_batch(t, gyro, accel, p).quaternions
        yaw = np.unwrap(2.0 * np.arctan2(q[:, 3], q[:, 0]))
        errors[interpolation] = np.abs((yaw - yaw[2]) - (angle - angle[2]))[2:].max()
    assert errors["parabolic"] < 1e-12
    assert errors["linear"] > 0.5 * abs(c) / (6.0 * rate_hz ** 3) * (len(t) - 3)


@pytest.mark.parametrize("rate_hz", [48.0, 100.0, 400.0])
def test_coning_term_removes_the_drift_of_a_coning_motion(rate_hz: float) -> None:
    """Coning: the sensor axis circles at 2 Hz on a 17° cone, q(t) = (cos θ/2, sin θ/2 cos Ωt,
    sin θ/2 sin Ωt, 0). The rate never points along z, yet the attitude must not drift about
    it: without the second-order term each step misses (Δt²/12) ω_k−1 × ω_k and the error
    grows steadily (3.6° in 10 s at 48 Hz); with it, gyro-only integration stays within 5 % of
    that."""
    theta, cone = 0.3, 2.0 * math.pi * 2.0
    t = 1.0 + np.arange(int(10.0 * rate_hz) + 1) / rate_hz
    s = math.sin(theta / 2.0)
    zero = np.zeros_like(t)
    q = np.stack([zero + math.cos(theta / 2.0), s * np.cos(cone * t), s * np.sin(cone * t),
                  zero], 1)
    q_dot = np.stack([zero, -s * cone * np.sin(cone * t), s * cone * np.cos(cone * t), zero], 1)
    gyro = 2.0 * quat.multiply(quat.conjugate(q), q_dot)[:, 1:]  # body rate, q̇ = ½ q ⊗ ω
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    travelled = quat.multiply(q[-1], quat.conjugate(q[0]))
    error = {}
    for coning in (False, True):
        p = EstimatorParameters(use_ekf=False, gyro_latency=0.0, gyro_coning=coning)
        est = estimate_batch(t, gyro, accel, p).quaternions
        e = quat.multiply(travelled, quat.conjugate(quat.multiply(est[-1], quat.conjugate(est[0]))))
        error[coning] = 2.0 * math.acos(min(1.0, abs(float(e[0]))))
    assert error[False] > math.radians(0.04)  # the drift is there to remove (400 Hz: 0.05°)
    assert error[True] < 0.05 * error[False]


# ------------------------------------------------------------------------ hot-path maths
def test_scalar_helpers_equal_the_quaternion_module() -> None:
    for _ in range(200):
        p, q = quat.normalise(RNG.normal(size=4)), quat.normalise(RNG.normal(size=4))
        v = RNG.normal(size=3) * RNG.choice([1e-14, 1e-3, 1.0, 3.0])
        np.testing.assert_allclose(scalar.multiply(*p, *q), quat.multiply(p, q), atol=1e-15)
        np.testing.assert_allclose(scalar.rotate(*p, *v), quat.rotate(p, v), atol=1e-14)
        np.testing.assert_allclose(scalar.half_exp(*v), quat.exp(0.5 * v), atol=1e-15)
        np.testing.assert_allclose(scalar.yaw(*p), quat.to_euler(p)[2], atol=1e-12)
        roll, pitch = RNG.uniform(-1.5, 1.5, 2)
        tilt = quat.from_euler(roll, pitch, 0.0)
        accel = quat.rotate(quat.conjugate(tilt), [0.0, 0.0, G])
        np.testing.assert_allclose(scalar.tilt_quaternion(*accel), tilt, atol=1e-12)


def test_small_inverse_is_the_inverse_of_innovation_covariances() -> None:
    """The closed-form 2×2 / 3×3 inverse filterpy uses (``KalmanFilter.inv``) is numpy's."""
    for n in (2, 3, 4):
        for _ in range(100):
            a = RNG.normal(size=(n, n)) * RNG.choice([1e-6, 1e-3, 1.0])
            S = a @ a.T + np.eye(n) * RNG.choice([1e-12, 1e-6, 1e-3])  # H P Hᵀ + R
            np.testing.assert_allclose(small_inverse(S) @ S, np.eye(n), atol=1e-8)
            np.testing.assert_allclose(small_inverse(S), np.linalg.inv(S), rtol=1e-6,
                                       atol=1e-9 * np.abs(np.linalg.inv(S)).max())


# ------------------------------------------------------------------------ public snapshot
def test_batch_rows_are_the_per_sample_snapshots() -> None:
    t, g, a = _turning_stream(600)
    t[100] = t[99]  # one stale sample repeats the previous row
    res = estimate_batch(t, g, a)
    est = AttitudeEstimator()
    for k in range(len(t)):
        est.update(t[k], *g[k], *a[k])
        snap = est.snapshot()
        assert snap is not None
        assert tuple(res.quaternions[k]) == snap.orientation == est.quaternion
        assert tuple(res.gyro_biases[k]) == snap.gyro_bias
        np.testing.assert_allclose(res.covariances[k], est.covariance(), rtol=1e-12, atol=1e-20)
    assert res.outcomes[100] is Outcome.STALE_STAMP
    np.testing.assert_array_equal(res.quaternions[100], res.quaternions[99])


def test_outcome_is_the_one_list_of_rejection_reasons() -> None:
    assert set(REJECTION_REASONS) == {o.value for o in Outcome} - {o.value for o in ACCEPTED}
    assert {"no_gyro", "malformed", "stale_stamp", "non_finite"} <= set(REJECTION_REASONS)
    assert AttitudeEstimator().counts.keys() == {o.value for o in CORE_OUTCOMES}
    assert set(CORE_OUTCOMES) | NODE_ONLY == set(Outcome)

"""Tests of the ROS-free attitude estimator (attitude_estimator.core.estimator / .ekf)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.paths import DATASETS
from helpers.truth import integrate_exponential

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.outcome import Outcome
from attitude_estimator.core.parameters import STANDARD_GRAVITY, EstimatorParameters
from attitude_estimator.data.broad import load_broad
from attitude_estimator.evaluation.metrics import inclination_error

BROAD = DATASETS / "broad"
G = STANDARD_GRAVITY
RATE = 400.0


def _broad_rmse(name: str, params: EstimatorParameters | None = None) -> tuple[float, object]:
    rec = load_broad(BROAD / f"{name}.hdf5")
    res = estimate_batch(rec.stamps, rec.gyro, rec.accel, params)
    err = np.degrees(inclination_error(res.quaternions, rec.reference))
    ok = rec.movement & np.isfinite(err)
    return float(np.sqrt(np.mean(err[ok] ** 2))), (rec, res)


def _inclination_nees(q_est, cov, q_ref, mask) -> float:
    """Mean of eᵀ P⁻¹ e over ``mask`` for the horizontal (x, y) world-frame error.

    e comes from the swing part of q_est ⊗ q_ref⁻¹ (its twist about the vertical is a heading
    offset that 6D estimation cannot see); expectation 2 for a consistent filter.
    """
    mask = mask & np.all(np.isfinite(q_est), axis=1) & np.all(np.isfinite(q_ref), axis=1)
    e = quat.multiply(q_est[mask], quat.conjugate(q_ref[mask]))
    twist = e * np.array([1.0, 0.0, 0.0, 1.0])
    twist /= np.linalg.norm(twist, axis=1, keepdims=True)
    swing = quat.multiply(e, quat.conjugate(twist))
    swing *= np.sign(swing[:, :1])
    err = -2.0 * swing[:, 1:3]
    p = cov[mask][:, :2, :2]
    return float(np.mean(np.einsum("ni,nij,nj->n", err, np.linalg.inv(p), err)))


def _static(n: int, accel=(0.0, 0.0, G), gyro=(0.0, 0.0, 0.0), seed: int = 0,
            gyro_std: float = 0.002, accel_std: float = 0.05):
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1) / RATE
    g = np.tile(gyro, (n, 1)) + rng.normal(0.0, gyro_std, (n, 3))
    a = np.tile(accel, (n, 1)) + rng.normal(0.0, accel_std, (n, 3))
    return t, g, a


def _tilt_deg(q) -> np.ndarray:
    """Inclination of a sensor → ENU orientation (angle between its z axis and up), degrees."""
    q = np.atleast_2d(q)
    return np.degrees(2.0 * np.arcsin(np.clip(np.hypot(q[:, 1], q[:, 2]), 0.0, 1.0)))


# --------------------------------------------------------------------------- accuracy
@pytest.mark.slow
@pytest.mark.parametrize(("trial", "limit"), [
    ("05_undisturbed_slow_rotation_with_breaks_B", 0.40),  # reaches 0.33° (VQF 0.35°)
    ("07_undisturbed_fast_rotation_B", 0.60),              # reaches 0.49° (VQF 1.02°)
    ("24_disturbed_tapping_A", 0.58),                      # reaches 0.48° (VQF 0.61°)
])
def test_broad_accuracy_regression(trial: str, limit: float) -> None:
    rmse, (_, res) = _broad_rmse(trial)
    assert rmse < limit
    q = res.quaternions[1:]  # sample 0 has stamp 0 → ZERO_STAMP, NaN
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


@pytest.mark.slow
def test_broad_covariance_consistency() -> None:
    _, (rec, res) = _broad_rmse("09_undisturbed_fast_rotation_with_breaks_B")
    nees = _inclination_nees(res.quaternions, res.covariances, rec.reference, rec.movement)
    assert 0.7 < nees < 4.0  # measured 1.4; 2 is ideal
    cov = res.covariances[1:]
    np.testing.assert_allclose(cov, cov.transpose(0, 2, 1), atol=1e-15)
    assert np.all(np.linalg.eigvalsh(cov) > 0.0)


def _synthetic_motion(seed: int, duration: float = 60.0, gyro_density: float = 0.002,
                      accel_density: float = 0.05, bias=(0.01, -0.005, 0.008)):
    """Smooth random rotation without linear acceleration, white sensor noise, constant bias."""
    rng = np.random.default_rng(seed)
    n = int(RATE * duration)
    t = np.arange(1, n + 1) / RATE
    freq = rng.uniform(0.05, 0.5, (3, 3))
    amp = rng.uniform(0.2, 1.0, (3, 3))
    phase = rng.uniform(0.0, 2.0 * np.pi, (3, 3))
    omega = np.stack([sum(amp[i, j] * np.sin(2 * np.pi * freq[i, j] * t + phase[i, j])
                          for j in range(3)) for i in range(3)], axis=1)
    q_true = integrate_exponential(quat.IDENTITY, omega, np.full(n, 1.0 / RATE))
    accel = quat.rotate(quat.conjugate(q_true), np.array([0.0, 0.0, G]))
    gyro = omega + np.asarray(bias) + rng.normal(0.0, gyro_density * math.sqrt(RATE), (n, 3))
    accel = accel + rng.normal(0.0, accel_density * math.sqrt(RATE), (n, 3))
    return t, gyro, accel, q_true


def test_synthetic_covariance_consistency_and_bias() -> None:
    """Parameters matching the simulated sensor ⇒ NEES near 2 and the bias is found in motion."""
    t, g, a, q_true = _synthetic_motion(seed=1)
    p = EstimatorParameters(gyro_latency=0.0, gyro_noise_density=0.002,
                            gravity_direction_noise=0.05 / G, gyro_bias_initial_sigma=0.02,
                            gyro_rotation_noise=0.0)  # the simulated gyro has no scale error
    res = estimate_batch(t, g, a, p)
    later = t > 5.0
    nees = _inclination_nees(res.quaternions, res.covariances, q_true, later)
    assert 1.0 < nees < 5.0  # measured 2.1–3.6 over seeds
    err = _tilt_deg(quat.multiply(q_true, quat.conjugate(res.quaternions)))
    assert np.sqrt(np.mean(err[later] ** 2)) < 0.8  # measured 0.47°
    np.testing.assert_allclose(res.gyro_biases[-1], (0.01, -0.005, 0.008), atol=2e-3)


# --------------------------------------------------------------------------- gyro-only mode
@pytest.mark.parametrize(("integrator", "reference"), [
    ("exponential", quat.integrate_exponential_batch),
    ("first_order", quat.integrate_first_order_batch),
])
@pytest.mark.parametrize("sampling", ["instantaneous", "interval_mean"])
@pytest.mark.parametrize("coning", [False, True])
def test_gyro_only_equals_quaternion_integration(integrator, reference, sampling,
                                                 coning) -> None:
    """Step k integrates the mean of both ends' rates (instantaneous samples) or the rate of
    sample k (interval means) over Δt_k = t_k − t_(k−1), plus the coning term
    (Δt_k/12) ω_(k−1) × ω_k with ``gyro_coning``."""
    t, g, a, _ = _synthetic_motion(seed=2, duration=10.0)
    t = t + np.random.default_rng(3).uniform(-2e-4, 2e-4, len(t))  # uneven steps
    p = EstimatorParameters(use_ekf=False, integrator=integrator, gyro_latency=0.0,
                            gyro_sampling=sampling, gyro_interpolation="linear",
                            gyro_coning=coning)
    res = estimate_batch(t, g, a, p)
    assert res.outcomes[0] is Outcome.INITIALISED
    q0 = res.quaternions[0]
    rates = 0.5 * (g[:-1] + g[1:]) if sampling == "instantaneous" else g[1:]
    if coning:
        rates = rates + (np.diff(t) / 12.0)[:, None] * np.cross(g[:-1], g[1:])
    expected = reference(q0, rates, np.diff(t))
    np.testing.assert_allclose(res.quaternions[1:], expected, atol=1e-12, rtol=0)
    assert res.gyro_biases[-1].tolist() == [0.0, 0.0, 0.0]


def test_first_sample_aligns_roll_pitch_with_zero_yaw() -> None:
    roll, pitch = 0.3, -0.2
    q = quat.from_euler(roll, pitch, 0.0)
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    est = AttitudeEstimator()
    assert est.quaternion == (1.0, 0.0, 0.0, 0.0) and not est.initialised
    assert est.update(1.0, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.INITIALISED
    assert est.initialised
    np.testing.assert_allclose(est.quaternion, q, atol=1e-12)


def test_batch_runs_the_update_path() -> None:
    t, g, a, _ = _synthetic_motion(seed=4, duration=5.0)
    res = estimate_batch(t, g, a)
    est = AttitudeEstimator()
    for k in range(len(t)):
        assert est.update(t[k], *g[k], *a[k]) is res.outcomes[k]
        if k % 97 == 0:
            np.testing.assert_array_equal(est.quaternion, res.quaternions[k])
            np.testing.assert_allclose(est.covariance(), res.covariances[k], rtol=1e-9,
                                       atol=1e-18)
            np.testing.assert_array_equal(est.gyro_bias, res.gyro_biases[k])


# --------------------------------------------------------------------------- EKF behaviour
def test_bias_converges_at_rest() -> None:
    bias = (0.02, -0.015, 0.01)
    t, g, a = _static(int(RATE * 20), gyro=bias)
    est = AttitudeEstimator()
    rest_seen = False
    for k in range(len(t)):
        est.update(t[k], *g[k], *a[k])
        rest_seen |= est.at_rest
    assert rest_seen
    np.testing.assert_allclose(est.gyro_bias, bias, atol=3e-4)
    assert _tilt_deg(est.quaternion)[0] < 0.2


def _side_acceleration(params: EstimatorParameters, duration: float = 0.5,
                       bipolar: bool = False) -> float:
    """Max inclination (deg) when a level, resting IMU gets ±2 g along x for ``duration``."""
    t, g, a = _static(int(RATE * 14))
    a[(t > 6.0) & (t < 6.0 + duration), 0] += 2.0 * G
    if bipolar:  # a tap: pushed, then stopped again (no net velocity change)
        a[(t >= 6.0 + duration) & (t < 6.0 + 2 * duration), 0] -= 2.0 * G
    res = estimate_batch(t, g, a, params)
    return float(_tilt_deg(res.quaternions[t > 5.0]).max())


@pytest.mark.parametrize("duration", [0.5, 2.0])
def test_sustained_2g_side_acceleration_is_rejected(duration: float) -> None:
    default = _side_acceleration(EstimatorParameters(), duration)
    ungated = _side_acceleration(EstimatorParameters(
        shock_max_velocity=1000.0, gate_accel_deviation=20.0, innovation_gate=100.0), duration)
    assert default < 0.3  # measured 0.02°
    assert ungated > 5.0  # without the gates the inclination runs away (measured 15.7°)


def test_tap_averages_out() -> None:
    """A 2 g push-and-stop (20 ms each way) cancels in the world-frame low-pass."""
    still = _side_acceleration(EstimatorParameters(), duration=0.0)
    tap = _side_acceleration(EstimatorParameters(), duration=0.02, bipolar=True)
    raw = _side_acceleration(EstimatorParameters(accel_lowpass_tau=0.05), duration=0.02,
                             bipolar=True)
    assert still < 0.05 and tap < 0.15 < raw  # measured 0.02°, 0.08°, 0.29°


def test_motor_vibration_averages_out() -> None:
    """1 kHz IMU with ±2 g vibration at 150–190 Hz, unknown bias: no gating, converges."""
    rate = 1000.0
    n = int(rate * 15)
    t = np.arange(1, n + 1) / rate
    rng = np.random.default_rng(7)
    tilt = quat.from_euler(0.2, -0.1, 0.0)
    a = quat.rotate(quat.conjugate(tilt), np.array([0.0, 0.0, G])) + 2.0 * G * np.sin(
        2 * np.pi * np.array([150.0, 173.0, 190.0]) * t[:, None] + rng.uniform(0, 6, 3))
    a += rng.normal(0.0, 0.3, (n, 3))
    g = (np.array([0.01, -0.02, 0.005]) + 0.05 * np.sin(2 * np.pi * 150.0 * t[:, None])
         + rng.normal(0.0, 0.01, (n, 3)))
    est = AttitudeEstimator()
    gated = 0
    for k in range(n):
        est.update(t[k], *g[k], *a[k])
        gated += est.gating_active
    assert gated == 0
    err = _tilt_deg(quat.multiply(np.array(est.quaternion), quat.conjugate(tilt)))[0]
    assert err < 0.3  # measured 0.02° (VQF: 1.8°)
    np.testing.assert_allclose(est.gyro_bias[:2], (0.01, -0.02), atol=2e-3)


def test_covariance_shrinks_from_alignment_and_stays_symmetric() -> None:
    t, g, a = _static(int(RATE * 10))
    est = AttitudeEstimator()
    est.update(t[0], *g[0], *a[0])
    first = est.covariance()
    assert first[0, 0] == pytest.approx(EstimatorParameters().init_tilt_sigma ** 2)
    for k in range(1, len(t)):
        est.update(t[k], *g[k], *a[k])
    last = est.covariance()
    assert last[0, 0] < first[0, 0] / 100 and last[1, 1] < first[1, 1] / 100
    assert last[2, 2] >= first[2, 2]  # heading is unobservable: never shrinks
    np.testing.assert_allclose(last, last.T, atol=1e-18)


# --------------------------------------------------------------------------- input validation
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("position", range(7))
def test_non_finite_inputs_never_reach_the_state(bad: float, position: int) -> None:
    est = AttitudeEstimator()
    for k in range(50):
        est.update(0.01 * (k + 1), 0.01, 0.0, 0.0, 0.0, 0.0, G)
    before = (est.quaternion, est.gyro_bias, est.covariance().copy())
    sample = [0.51, 0.01, 0.0, 0.0, 0.0, 0.0, G]
    sample[position] = bad
    assert est.update(*sample) is Outcome.NON_FINITE
    assert est.counts["non_finite"] == 1
    assert (est.quaternion, est.gyro_bias) == before[:2]
    np.testing.assert_array_equal(est.covariance(), before[2])
    assert est.update(0.51, 0.01, 0.0, 0.0, 0.0, 0.0, G) is Outcome.USED
    assert all(math.isfinite(v) for v in est.quaternion)
    assert math.isclose(math.fsum(v * v for v in est.quaternion), 1.0, abs_tol=1e-12)


@pytest.mark.parametrize(("sample", "outcome"), [
    ((0.5, 400.0, 0.0, 0.0, 0.0, 0.0, G), Outcome.RATE_RANGE),  # 10 × max_rate: garbage
    ((0.5, 0.0, 0.0, 400.0, 0.0, 0.0, G), Outcome.RATE_RANGE),
    ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, G), Outcome.ZERO_STAMP),
    ((-0.5, 0.0, 0.0, 0.0, 0.0, 0.0, G), Outcome.INVALID_STAMP),
])
def test_rejections_are_counted_and_leave_the_state(sample, outcome) -> None:
    est = AttitudeEstimator()
    assert est.update(*sample) is outcome  # even the first sample cannot initialise
    assert not est.initialised and est.quaternion == (1.0, 0.0, 0.0, 0.0)
    est.update(0.49, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    before = (est.quaternion, est.gyro_bias, est.stamp)
    assert est.update(*sample) is outcome
    assert (est.quaternion, est.gyro_bias, est.stamp) == before
    assert est.counts[outcome.value] == 2


@pytest.mark.parametrize(("accel", "before_alignment"), [
    ((0.0, 0.0, 0.0), Outcome.ACCEL_ZERO), ((0.0, 0.0, 1e-3), Outcome.ACCEL_ZERO),
    ((0.0, 0.0, 17 * G), Outcome.ACCEL_RANGE), ((1e30, 0.0, 0.0), Outcome.ACCEL_RANGE),
])
def test_unusable_accelerometer_still_propagates_the_gyro(accel, before_alignment) -> None:
    est = AttitudeEstimator(EstimatorParameters(gyro_latency=0.0))
    assert est.update(0.5, 0.0, 0.0, 1.0, *accel) is before_alignment  # nothing to align with
    est.update(0.51, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    assert est.update(0.61, 0.0, 0.0, 1.0, *accel) is Outcome.GYRO_ONLY
    yaw = quat.to_euler(np.array(est.quaternion))[2]
    assert yaw == pytest.approx(0.05, abs=1e-12)  # mean of both ends (0 and 1 rad/s) × 0.1 s
    assert est.counts["gyro_only"] == 1


def test_saturated_gyro_is_integrated_and_flagged() -> None:
    """|ω| over max_rate (a 2000 °/s sensor at its limit on two axes) keeps turning."""
    est = AttitudeEstimator(EstimatorParameters(gyro_latency=0.0, gyro_sampling="interval_mean"))
    est.update(0.5, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    assert est.update(0.501, 0.0, 0.0, 36.0, 0.0, 0.0, G) is Outcome.GYRO_SATURATED
    assert quat.to_euler(np.array(est.quaternion))[2] == pytest.approx(0.036, abs=1e-12)


def test_batch_repeats_the_estimate_over_rejected_samples() -> None:
    t, g, a = _static(200)
    g[0] = np.nan  # nothing accepted yet → NaN row
    g[100] = np.inf
    res = estimate_batch(t, g, a)
    assert res.outcomes[0] is Outcome.NON_FINITE and np.all(np.isnan(res.quaternions[0]))
    assert res.outcomes[1] is Outcome.INITIALISED
    assert res.outcomes[100] is Outcome.NON_FINITE
    np.testing.assert_array_equal(res.quaternions[100], res.quaternions[99])
    assert np.all(np.isfinite(res.quaternions[1:]))


# --------------------------------------------------------------------------- time handling
def _fed(n: int = 200, dt: float = 1.0 / RATE, bias=(0.0, 0.0, 0.0)) -> AttitudeEstimator:
    est = AttitudeEstimator()
    t, g, a = _static(n, gyro=bias)
    for k in range(n):
        est.update(100.0 + t[k], *g[k], *a[k])
    return est


def test_equal_and_slightly_older_stamps_are_stale() -> None:
    est = _fed()
    last = est.stamp
    q = est.quaternion
    assert est.update(last, 0.1, 0.0, 0.0, 0.0, 0.0, G) is Outcome.STALE_STAMP
    assert est.update(last - 0.5, 0.1, 0.0, 0.0, 0.0, 0.0, G) is Outcome.STALE_STAMP
    assert est.quaternion == q and est.stamp == last
    assert est.counts["stale_stamp"] == 2
    assert est.update(last + 0.0025, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.USED


def test_backward_jump_resets_and_reinitialises() -> None:
    est = _fed(n=int(RATE * 4), bias=(0.02, 0.0, 0.0))
    assert abs(est.gyro_bias[0]) > 0.005
    tilt = quat.from_euler(0.2, 0.0, 0.0)
    accel = quat.rotate(quat.conjugate(tilt), np.array([0.0, 0.0, G]))
    back = est.stamp - 1.5
    assert est.update(back, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.HELD  # one sample:
    assert est.update(back + 0.0025, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.RESET  # a jump
    assert est.initialised
    np.testing.assert_allclose(est.quaternion, tilt, atol=1e-12)
    assert est.gyro_bias == (0.0, 0.0, 0.0)
    assert est.counts["reset"] == 1


def test_forward_gap_reinitialises_but_keeps_the_bias() -> None:
    est = _fed(n=int(RATE * 4), bias=(0.02, 0.0, 0.0))
    bias = est.gyro_bias
    tilt = quat.from_euler(0.0, -0.3, 0.0)
    accel = quat.rotate(quat.conjugate(tilt), np.array([0.0, 0.0, G]))
    ahead = est.stamp + 0.2
    assert est.update(ahead, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.HELD
    assert est.update(ahead + 0.0025, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.GAP
    roll, pitch, _ = quat.to_euler(np.array(est.quaternion))  # heading is kept (next test)
    np.testing.assert_allclose((roll, pitch), (0.0, -0.3), atol=1e-12)
    assert est.gyro_bias == bias
    assert est.counts["gap"] == 1
    short = est.stamp + 0.09  # a short jump (< max_dt) is stepped across once confirmed
    assert est.update(short, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.HELD
    assert est.update(short + 0.0025, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.USED
    assert est.counts["gap"] == 1


def test_forward_gap_keeps_the_heading() -> None:
    """After a gap, tilt comes from the accelerometer but the heading carries on (no yaw jump)."""
    est = AttitudeEstimator(EstimatorParameters(gyro_latency=0.0))  # output = state
    t = 1.0
    for _ in range(400):  # 2 s turning at 0.5 rad/s about the vertical, level
        t += 0.005
        est.update(t, 0.0, 0.0, 0.5, 0.0, 0.0, G)
    yaw_before = quat.to_euler(np.array(est.quaternion))[2]
    assert abs(yaw_before) > 0.9
    tilt = quat.from_euler(0.0, -0.3, 0.0)
    accel = quat.rotate(quat.conjugate(tilt), np.array([0.0, 0.0, G]))
    assert est.update(t + 0.5, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.HELD
    assert est.update(t + 0.505, 0.0, 0.0, 0.0, *accel.tolist()) is Outcome.GAP
    roll, pitch, yaw = quat.to_euler(np.array(est.quaternion))
    assert np.isclose(yaw, yaw_before, atol=1e-12)
    assert np.isclose(pitch, -0.3, atol=1e-12) and np.isclose(roll, 0.0, atol=1e-12)


def test_counts_cover_every_outcome_and_reset_clears_state() -> None:
    est = AttitudeEstimator()
    est.update(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    est.update(1.01, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    assert est.counts["initialised"] == 1 and est.counts["used"] == 1
    est.reset()
    assert not est.initialised and est.quaternion == (1.0, 0.0, 0.0, 0.0)
    assert est.update(0.5, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.INITIALISED


# --------------------------------------------------------------------------- world frames
def test_ned_output_is_enu_rotated() -> None:
    t, g, a, _ = _synthetic_motion(seed=5, duration=8.0)
    enu = estimate_batch(t, g, a)
    ned = estimate_batch(t, g, a, EstimatorParameters(world_frame="ned"))
    r = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])  # ENU → NED
    np.testing.assert_allclose(ned.quaternions, quat.multiply(r, enu.quaternions), atol=1e-12)
    rm = quat.to_matrix(r)
    np.testing.assert_allclose(ned.covariances, rm @ enu.covariances @ rm.T, atol=1e-15)
    # at rest the accelerometer (gravity reaction) points up = −z in NED
    tilted = quat.rotate(quat.conjugate(quat.from_euler(0.4, -0.3, 0.0)), np.array([0, 0, G]))
    ts, gs, as_ = _static(int(RATE * 3), accel=tuple(tilted))
    q_ned = estimate_batch(ts, gs, as_, EstimatorParameters(world_frame="ned")).quaternions[-1]
    up = quat.rotate(q_ned, tilted)
    np.testing.assert_allclose(up / G, (0.0, 0.0, -1.0), atol=2e-3)
    est = AttitudeEstimator(EstimatorParameters(world_frame="ned"))
    for k in range(len(t)):
        est.update(t[k], *g[k], *a[k])
    np.testing.assert_allclose(est.quaternion, ned.quaternions[-1], atol=1e-15)
    np.testing.assert_allclose(est.covariance(), ned.covariances[-1], atol=1e-15)


@pytest.mark.parametrize("world_frame", ["enu", "ned"])
def test_yaw_offset_turns_the_output_about_the_world_z_axis_only(world_frame: str) -> None:
    """yaw_offset ψ (imu_filter_madgwick's): q_out = R_z(ψ) ⊗ (the output without it) about
    the output frame's own z, covariance turned alike; roll, pitch and the state unchanged."""
    t, g, a, _ = _synthetic_motion(seed=6, duration=6.0)
    psi = 0.7
    plain = estimate_batch(t, g, a, EstimatorParameters(world_frame=world_frame))
    turned = estimate_batch(t, g, a, EstimatorParameters(world_frame=world_frame,
                                                         yaw_offset=psi))
    rz = np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])
    np.testing.assert_allclose(turned.quaternions, quat.multiply(rz, plain.quaternions),
                               atol=1e-12)
    rm = quat.to_matrix(rz)
    np.testing.assert_allclose(turned.covariances, rm @ plain.covariances @ rm.T, atol=1e-15)
    np.testing.assert_array_equal(turned.gyro_biases, plain.gyro_biases)  # state not turned


# --------------------------------------------------------------------------- PX4 flight logs
@pytest.mark.parametrize("log", ["sample_log_small.ulg", "sample_appended_multiple.ulg"])
def test_px4_roll_pitch_match_ekf2(log: str) -> None:
    """Defaults on real PX4 IMU data: inclination within 0.15° RMS of PX4's own EKF2."""
    from attitude_estimator.data.px4 import load_px4

    rec = load_px4((DATASETS / "px4") / log)
    t = rec.stamps_ns / 1e9
    res = estimate_batch(t, rec.gyro, rec.accel)
    t_ref = rec.reference_stamps_ns / 1e9
    idx = np.clip(np.searchsorted(t, t_ref), 0, len(t) - 1)
    late = t_ref > t[0] + 1.0  # EKF2 was converged before the log started; give ours 1 s
    err = np.degrees(inclination_error(res.quaternions[idx][late], rec.reference_samples[late]))
    assert np.sqrt(np.nanmean(err ** 2)) < 0.15  # measured 0.07° and 0.09°


def test_upside_down_start_realigns_after_turning_over() -> None:
    """Initialised inverted, then level: the linearised EKF alone would stay 180° off; the
    gross-error check re-aligns the tilt within realign_time (+ one correction interval)."""
    params = EstimatorParameters()
    est = AttitudeEstimator(params)
    assert est.update(0.005, 0.0, 0.0, 0.0, 0.0, 0.0, -G) is Outcome.INITIALISED
    t, recovered_at = 0.005, None
    for _ in range(600):
        t += 0.005
        est.update(t, 0.0, 0.0, 0.0, 0.0, 0.0, G)
        up = quat.rotate(np.array(est.quaternion), [0.0, 0.0, 1.0])
        if recovered_at is None and up[2] > np.cos(np.radians(1.0)):
            recovered_at = t
    assert est.realignments == 1
    assert recovered_at is not None
    assert recovered_at < params.realign_time + 2.0 / params.correction_rate + 0.01


@pytest.mark.slow
def test_no_realignment_on_real_fast_motion() -> None:
    rec = load_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    est = AttitudeEstimator()
    for k in range(len(rec)):
        est.update(rec.stamps[k], *rec.gyro[k], *rec.accel[k])
    assert est.realignments == 0


def test_set_parameters_keeps_the_state() -> None:
    est = AttitudeEstimator()
    t = 1.0
    for _ in range(800):
        t += 0.005
        est.update(t, 0.01, 0.0, 0.3, 0.0, 0.0, G)
    q, bias, cov = est.quaternion, est.gyro_bias, est.covariance()
    est.set_parameters(est.params.replace(gyro_noise_density=0.01, world_frame="ned"))
    assert est.gyro_bias == bias and est.initialised
    ned = np.array(est.quaternion)
    enu_back = quat.multiply(quat.conjugate([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0]), ned)
    assert np.allclose(enu_back, q, atol=1e-12) or np.allclose(enu_back, -np.array(q), atol=1e-12)
    assert est.update(t + 0.005, 0.01, 0.0, 0.3, 0.0, 0.0, G) is Outcome.USED
    assert not np.allclose(est.covariance(), cov)  # the new noise density is in use

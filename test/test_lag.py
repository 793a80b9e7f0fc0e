"""evaluation.lag: the reference's lag behind the gyro from cross-correlated angular rates,
against synthetic recordings with a known lag, and on the real data."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.paths import DATASETS
from helpers.truth import integrate_exponential

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.loaders import load_file
from attitude_estimator.data.recording import Recording
from attitude_estimator.data.reference import shift_reference
from attitude_estimator.evaluation.lag import gyro_integral, measure_lag

RATE = 250.0  # Hz
FINE = 1e-4  # s: step of the true motion
T0_NS = 1_000_000_000


def omega(t: np.ndarray) -> np.ndarray:
    """A smooth body rate (rad/s) exciting every axis."""
    return np.column_stack([0.8 * np.sin(2 * np.pi * 0.7 * t + 1.0),
                            0.6 * np.sin(2 * np.pi * 1.3 * t),
                            1.0 * np.sin(2 * np.pi * 0.4 * t + 2.0)])


@pytest.fixture(scope="module")
def truth() -> tuple[np.ndarray, np.ndarray]:
    """(times s, attitude) of the motion at 10 kHz: q(t_k) for t_k = k · FINE."""
    t = np.arange(0.0, 21.0, FINE)
    q = integrate_exponential(quat.IDENTITY, omega(t[:-1] + FINE / 2), np.diff(t))
    return t, np.vstack([quat.IDENTITY, q])


def synthetic(truth: tuple[np.ndarray, np.ndarray], lag: float, sampling: str,
              reference_rate: float | None = 32.0) -> Recording:
    """20 s of IMU at RATE with a gyro bias; the reference shows at t the attitude of t − lag,
    at ``reference_rate`` at its own stamps, or (``None``) at the IMU stamps, float times."""
    t_true, q_true = truth
    n = int(20.0 * RATE)
    t = np.arange(n) / RATE
    if sampling == "instantaneous":
        gyro = omega(t)
    else:  # each sample the mean rate of the interval ending at its stamp
        gyro = np.array([omega(np.linspace(tk - 1 / RATE, tk, 41)).mean(axis=0) for tk in t])
    gyro = gyro + np.array([0.01, -0.02, 0.005])
    accel = np.tile([0.0, 0.0, 9.81], (n, 1))

    def at(times: np.ndarray) -> np.ndarray:
        return q_true[np.round((times - lag) / FINE).astype(int)]

    if reference_rate is None:
        inside = (t - lag >= 0.0) & (t - lag <= t_true[-1])
        reference = np.full((n, 4), np.nan)
        reference[inside] = at(t[inside])
        return Recording(name="syn", stamps=t, gyro=gyro, accel=accel, reference=reference,
                         kind="broad", rate_hz=RATE)
    ref_t = np.arange(0.3, 19.7, 1.0 / reference_rate)
    return Recording(name="syn", stamps=t + 1.0, gyro=gyro, accel=accel,
                     reference=np.full((n, 4), np.nan), kind="px4", rate_hz=RATE,
                     stamps_ns=np.round(t * 1e9).astype(np.int64) + T0_NS,
                     reference_stamps_ns=np.round(ref_t * 1e9).astype(np.int64) + T0_NS,
                     reference_samples=at(ref_t))


@pytest.mark.parametrize("sampling", ["instantaneous", "interval_mean"])
@pytest.mark.parametrize("lag", [-0.0025, 0.0, 0.0055, 0.02])
def test_known_lag_of_a_32_hz_reference(truth: tuple, sampling: str, lag: float) -> None:
    found = measure_lag(synthetic(truth, lag, sampling), sampling)
    assert found.seconds == pytest.approx(lag, abs=5e-5)  # 0.05 ms
    assert found.correlation > 0.999 and found.measurable


def test_known_lag_of_a_reference_at_the_imu_stamps(truth: tuple) -> None:
    """BROAD-like: reference on the IMU's float time base, no integer stamps."""
    found = measure_lag(synthetic(truth, -0.004, "instantaneous", None), "instantaneous")
    assert found.seconds == pytest.approx(-0.004, abs=5e-5)


def test_the_sampling_convention_moves_the_lag_by_half_a_sample(truth: tuple) -> None:
    """Instantaneous samples read as interval means put the gyro half a step early."""
    rec = synthetic(truth, 0.0055, "instantaneous")
    wrong = measure_lag(rec, "interval_mean").seconds
    assert wrong == pytest.approx(0.0055 + 0.5 / RATE, abs=1e-4)


def test_shift_reference_removes_the_lag(truth: tuple) -> None:
    rec = synthetic(truth, 0.0055, "instantaneous")
    shifted = shift_reference(rec, 0.0055)
    assert measure_lag(shifted, "instantaneous").seconds == pytest.approx(0.0, abs=5e-5)
    np.testing.assert_array_equal(shifted.gyro, rec.gyro)  # nothing else changes
    assert shift_reference(rec, 0.0) is rec


def test_at_rest_the_lag_is_not_measurable(truth: tuple) -> None:
    rec = synthetic(truth, 0.0, "instantaneous")
    rng = np.random.default_rng(0)
    rec.gyro[:] = rng.normal(0.0, 0.003, rec.gyro.shape)  # no motion, only noise
    rec.reference_samples[:] = quat.IDENTITY
    found = measure_lag(rec, "instantaneous")
    assert found is not None and not found.measurable


def test_gyro_integral_conventions() -> None:
    t = np.array([0.0, 1.0, 3.0])
    gyro = np.array([[1.0, 0, 0], [3.0, 0, 0], [5.0, 0, 0]])
    np.testing.assert_allclose(gyro_integral(t, gyro, "instantaneous")[:, 0], [0, 2, 10])
    np.testing.assert_allclose(gyro_integral(t, gyro, "interval_mean")[:, 0], [0, 3, 13])
    with pytest.raises(ValueError):
        gyro_integral(t, gyro, "sometimes")


def test_no_reference_no_lag() -> None:
    rec = Recording(name="x", stamps=np.arange(10) * 0.01, gyro=np.zeros((10, 3)),
                    accel=np.zeros((10, 3)))
    assert measure_lag(rec) is None


@pytest.mark.parametrize(("path", "sampling", "expected", "tolerance"), [
    # BROAD: the IMU lags the optical reference; the same ~4.2 ms on every trial
    ("broad/07_undisturbed_fast_rotation_B.hdf5", "instantaneous", -0.0042, 3e-4),
    # PX4's EKF2 output stamped at its IMU sample: hardly any lag (sensor_combined samples
    # are interval means, PX4's delta angles)
    ("px4/sample_appended_multiple.ulg", "interval_mean", 0.0004, 3e-4),
])
def test_measured_on_the_real_data(path: str, sampling: str, expected: float,
                                   tolerance: float) -> None:
    found = measure_lag(load_file(DATASETS / path), sampling)
    print(f"{path}: {found.seconds * 1e3:.2f} ms (correlation {found.correlation:.4f})")
    assert found.measurable and found.seconds == pytest.approx(expected, abs=tolerance)


def test_an_almost_still_log_is_not_measurable() -> None:
    found = measure_lag(load_file(DATASETS / "px4" / "sample_log_small.ulg"))
    assert found is not None and not found.measurable

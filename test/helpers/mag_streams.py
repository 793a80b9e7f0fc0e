"""Synthetic streams and helpers of the magnetometer tests (``test_magnetometer*.py``): an
ideal instantaneous IMU and magnetometer in a uniform field, with an exact truth."""

from __future__ import annotations

import math

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.magnetometer import wrap_angle
from attitude_estimator.core.outcome import MagOutcome
from attitude_estimator.core.parameters import STANDARD_GRAVITY, EstimatorParameters
from helpers.paths import DATASETS
from helpers.truth import integrate_exponential

G = STANDARD_GRAVITY
RATE = 400.0
B = 50e-6  # T
DIP = math.radians(67.0)
FIELD = np.array([0.0, B * math.cos(DIP), -B * math.sin(DIP)])  # ENU, magnetic north = +y
BROAD = DATASETS / "broad"
P0 = EstimatorParameters(gyro_latency=0.0)  # an ideal sensor has no delay


def yaw_of(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaws(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q).T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrapped_deg(a: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi))


def yaw_error_deg(q, yaw: float) -> float:
    return abs(math.degrees(wrap_angle(yaw_of(q) - yaw)))


def up_in_sensor(q) -> np.ndarray:
    """World up in the sensor frame (rows): the tilt, independent of the heading."""
    return quat.rotate(quat.conjugate(np.asarray(q)), np.array([0.0, 0.0, 1.0]))


def tilt_between_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """(N,) angle between the tilts of two (N, 4) orientation series, deg: between world up
    seen in the sensor frame by each (the heading does not count)."""
    cos = np.sum(up_in_sensor(q1) * up_in_sensor(q2), axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def judged(est: AttitudeEstimator, stamp: float, m) -> MagOutcome:
    """One magnetometer sample's outcome: queued, then judged when the next IMU sample (level,
    still) passes ``stamp + mag_hold`` — against the state as it was before that sample."""
    before = dict(est.mag_counts)
    outcome = est.update_magnetometer(stamp, *m)
    if outcome is not MagOutcome.QUEUED:
        return outcome
    est.update(max(est.stamp + 1.0 / RATE, stamp + est.params.mag_hold + 1e-4),
               0.0, 0.0, 0.0, 0.0, 0.0, G)
    (decided,) = [k for k, n in est.mag_counts.items() if n != before[k]]
    return MagOutcome(decided)


def stand_still(est: AttitudeEstimator, yaw: float, seconds: float, field=None, start: float = 0.0,
           mag_every: int = 8, seed: int = 0) -> float:
    """Level and still at ENU yaw ``yaw`` (rad): noisy IMU at RATE, magnetometer (the field
    ``field`` in the world frame) with every ``mag_every``-th IMU sample. Returns the last stamp."""
    rng = np.random.default_rng(seed)
    q = quat.from_axis_angle([0.0, 0.0, 1.0], yaw)
    m_s = quat.rotate(quat.conjugate(q), FIELD if field is None else field)
    t = start
    for k in range(round(seconds * RATE)):
        t = start + (k + 1) / RATE
        a = np.array([0.0, 0.0, G]) + rng.normal(0.0, 0.05, 3)
        est.update(t, *rng.normal(0.0, 0.002, 3), *a)
        if k % mag_every == 0:
            est.update_magnetometer(t, *(m_s + rng.normal(0.0, 0.3e-6, 3)))
    return t


def truth(t: np.ndarray, rate, step: float = 2.5e-4) -> np.ndarray:
    """Orientation (sensor → ENU) at ``t`` (multiples of ``step``) for a body rate
    ``rate(t) -> (N, 3)``, from level and yaw 0, integrated on a ``step`` grid."""
    fine = np.arange(0.0, t[-1] + 2.0 * step, step)
    w = rate(fine)
    q = integrate_exponential(quat.IDENTITY, 0.5 * (w[:-1] + w[1:]), np.diff(fine))
    q = np.vstack([quat.IDENTITY, q])
    return q[np.clip(np.round(t / step).astype(int), 0, len(fine) - 1)]


def spin_truth(t: np.ndarray, rate) -> np.ndarray:
    """Level orientation at ``t`` for a rate ``rate(t) -> (N, 3)`` about up only (its x, y are
    zero): the yaw is the integral of the z rate (trapezoid on a 0.1 ms grid, vectorised)."""
    fine = np.arange(0.0, t[-1] + 2e-4, 1e-4)
    wz = rate(fine)[:, 2]
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(fine))])
    return quat.from_axis_angle([0.0, 0.0, 1.0], np.interp(t, fine, yaw))


def tumble(seconds: float, seed: int = 0, imu_rate: float = RATE):
    """A random, smooth tumble (rates up to ~2 rad/s about every axis) with an exact truth:
    stamps, truth q, gyro (rad/s), accel (m/s², gravity only)."""
    rng = np.random.default_rng(seed)
    freqs = rng.uniform(0.1, 0.8, (3, 3))
    phases = rng.uniform(0.0, 2 * np.pi, (3, 3))

    def rate(s: np.ndarray) -> np.ndarray:
        return np.stack([0.7 * np.sin(2 * np.pi * freqs[i][:, None] * s + phases[i][:, None])
                         .sum(axis=0) for i in range(3)], axis=-1)

    t = np.arange(1, int(seconds * imu_rate) + 1) / imu_rate
    q = truth(t, rate)
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    return t, q, rate(t), accel


def field_in_sensor(q: np.ndarray, field=FIELD) -> np.ndarray:
    return quat.rotate(quat.conjugate(q), np.broadcast_to(field, (len(q), 3)))

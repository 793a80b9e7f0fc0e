"""How far a reference attitude lags the gyro, measured by cross-correlating angular rates.

ROS-free. The reference's body rate over each pair of its samples ``q_i, q_j`` is the mean
rate of that interval, ``r = to_rotation_vector(q_i⁻¹ ⊗ q_j) / (t_j − t_i)`` (rad/s, sensor
frame, as the gyro measures it). The gyro's mean rate over the same interval shifted by a
candidate lag ``τ`` is ``m(τ) = (G(t_j − τ) − G(t_i − τ)) / (t_j − t_i)``, with ``G`` the
integral of the gyro under the ``gyro_sampling`` convention in use (``"instantaneous"``:
trapezoids between samples; ``"interval_mean"``: each sample is the mean rate over the
interval ending at its stamp), linearly interpolated. The lag is the ``τ`` that maximises
the normalised correlation of ``r`` and ``m(τ)`` over all intervals and axes (the means are
removed, so a constant gyro bias does not matter): a coarse grid over ±``max_lag`` on at most
:data:`COARSE_INTERVALS` evenly spread intervals, a fine grid around its best point on all of
them, a parabola through the three best fine points. Checked on synthetic data with known
lags (−2.5 … 20 ms, test/test_lag.py): exact to 0.01 ms.

Sign: ``lag > 0`` means the reference shows at ``t`` the motion the gyro showed at
``t − lag`` (an estimate computed from the IMU, e.g. PX4's EKF2, lags it); ``lag < 0`` means
the gyro lags the reference (optical truth: the IMU's own filter delay, what the estimator's
``gyro_latency`` predicts over).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording, stamp_order

MAX_LAG = 0.25  # s searched either way
COARSE_STEP = 2e-3  # s
COARSE_INTERVALS = 4000  # intervals used for the coarse search
FINE_STEP = 1e-4  # s
MIN_INTERVAL = 0.01  # s: reference samples closer than this are paired with a later one
MIN_CORRELATION = 0.5  # below this the lag counts as not measurable (too little motion)


@dataclass(frozen=True)
class Lag:
    """A measured lag of the reference behind the gyro.

    Attributes:
        seconds: the lag, s (sign as in the module doc).
        correlation: normalised correlation of the two rates at that lag (1 = identical up
            to a bias); below :data:`MIN_CORRELATION` the lag is not trusted.
        intervals: reference intervals that entered the correlation.
    """

    seconds: float
    correlation: float
    intervals: int

    @property
    def measurable(self) -> bool:
        """True if the correlation is clear enough to use the lag."""
        return self.intervals > 0 and self.correlation >= MIN_CORRELATION


def _reference_samples(recording: Recording, t0: int) -> tuple[np.ndarray, np.ndarray]:
    """(times s since ``t0`` ns (M,), unit quaternions (M, 4)) of the finite reference
    samples, at their own stamps where the recording has them."""
    if recording.reference_stamps_ns is not None:
        t = (recording.reference_stamps_ns - t0) * 1e-9
        q = recording.reference_samples
    else:
        t, q = _imu_times(recording, t0), recording.reference
    ok = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
    t, q = t[ok], q[ok]
    first = stamp_order(t)
    t, q = t[first], q[first]
    return t, quat.normalise(q) if len(t) else q


def _imu_times(recording: Recording, t0: int) -> np.ndarray:
    """IMU sample times, s since ``t0`` ns (from the integer stamps where there are some)."""
    if recording.stamps_ns is not None:
        return (recording.stamps_ns - t0) * 1e-9
    return recording.stamps - t0 * 1e-9


def gyro_integral(t: np.ndarray, gyro: np.ndarray, gyro_sampling: str) -> np.ndarray:
    """(N, 3) integral of the gyro from the first sample to each stamp, rad.

    Args:
        t: (N,) increasing sample times, s.
        gyro: (N, 3) rates, rad/s.
        gyro_sampling: ``"instantaneous"`` (trapezoids) or ``"interval_mean"`` (sample ``k``
            covers ``(t_{k−1}, t_k]``).
    """
    dt = np.diff(t)[:, None]
    if gyro_sampling == "interval_mean":
        steps = gyro[1:] * dt
    elif gyro_sampling == "instantaneous":
        steps = 0.5 * (gyro[:-1] + gyro[1:]) * dt
    else:
        raise ValueError(f"unknown gyro_sampling {gyro_sampling!r}")
    return np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def _correlation(r: np.ndarray, m: np.ndarray) -> float:
    """Normalised correlation of two (M, 3) series (means removed per axis)."""
    r = r - r.mean(axis=0)
    m = m - m.mean(axis=0)
    denominator = np.sqrt(np.sum(r * r) * np.sum(m * m))
    return float(np.sum(r * m) / denominator) if denominator > 0 else 0.0


def measure_lag(recording: Recording, gyro_sampling: str = "instantaneous",
                max_lag: float = MAX_LAG) -> Lag | None:
    """The lag of ``recording``'s reference behind its gyro (module doc), or ``None`` when
    there is no reference or too few usable samples.

    Args:
        recording: IMU samples with a reference attitude.
        gyro_sampling: the convention of ``EstimatorParameters.gyro_sampling``.
        max_lag: largest lag searched either way, s.
    """
    if recording.reference is None or len(recording) < 3:
        return None
    t0 = int(recording.stamps_ns[0]) if recording.stamps_ns is not None else 0
    t_imu, gyro = _gyro_samples(recording, t0)
    t_ref, q_ref = _reference_samples(recording, t0)
    if len(t_ref) < 3 or len(t_imu) < 3:
        return None
    i, j = _intervals(t_ref, t_imu, max_lag)
    if len(i) < 3:
        return None
    rates = _RateCorrelation(t_ref[i], q_ref[i], t_ref[j], q_ref[j], t_imu,
                             gyro_integral(t_imu, gyro, gyro_sampling))
    return _best_lag(rates, max_lag)


def _gyro_samples(recording: Recording, t0: int) -> tuple[np.ndarray, np.ndarray]:
    """(times s since ``t0`` ns (N,), rates rad/s (N, 3)) of the finite gyro samples whose
    stamps increase."""
    t_imu = _imu_times(recording, t0)
    good = np.all(np.isfinite(recording.gyro), axis=1) & np.r_[True, np.diff(t_imu) > 0]
    return t_imu[good], recording.gyro[good]


def _intervals(t_ref: np.ndarray, t_imu: np.ndarray, max_lag: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` into the reference times ``t_ref`` (s) of the intervals that
    enter the correlation: ``j = i + stride`` at least :data:`MIN_INTERVAL` apart, no
    reference gap (at most 3 strides' nominal span), inside the IMU's times ``t_imu`` (s) by
    ``max_lag`` either way and without an IMU dropout (at least half its samples there)."""
    period = float(np.median(np.diff(t_ref)))
    stride = max(1, round(MIN_INTERVAL / period))
    i, j = np.arange(len(t_ref) - stride), np.arange(stride, len(t_ref))
    span = t_ref[j] - t_ref[i]
    imu_period = float(np.median(np.diff(t_imu)))
    inside = ((t_ref[i] - max_lag > t_imu[0]) & (t_ref[j] + max_lag < t_imu[-1])
              & (span <= 3.0 * stride * period))
    count = np.searchsorted(t_imu, t_ref[j]) - np.searchsorted(t_imu, t_ref[i])
    inside &= count >= 0.5 * span / imu_period
    return i[inside], j[inside]


class _RateCorrelation:
    """The reference's mean body rate over each interval ``[t_start, t_stop]`` (s) from its
    quaternions at both ends, correlated with the gyro's mean rate over the same intervals
    shifted by a candidate lag (module doc), from the gyro's integral at ``t_imu`` (s)."""

    def __init__(self, t_start: np.ndarray, q_start: np.ndarray, t_stop: np.ndarray,
                 q_stop: np.ndarray, t_imu: np.ndarray, integral: np.ndarray) -> None:
        self.t_start, self.t_stop = t_start, t_stop
        self.span = t_stop - t_start
        delta = quat.multiply(quat.conjugate(q_start), q_stop)
        self.rate = quat.to_rotation_vector(delta) / self.span[:, None]
        self.t_imu, self.integral = t_imu, integral

    def __len__(self) -> int:
        return len(self.span)

    def score(self, tau: float, use: slice | np.ndarray = slice(None)) -> float:
        """Normalised correlation at lag ``tau`` (s) over the intervals ``use``."""
        start = np.column_stack([np.interp(self.t_start[use] - tau, self.t_imu,
                                           self.integral[:, a]) for a in range(3)])
        stop = np.column_stack([np.interp(self.t_stop[use] - tau, self.t_imu,
                                          self.integral[:, a]) for a in range(3)])
        return _correlation(self.rate[use], (stop - start) / self.span[use, None])


def _best_lag(rates: _RateCorrelation, max_lag: float) -> Lag:
    """The lag of highest correlation: a coarse grid over ±``max_lag`` (s) on at most
    :data:`COARSE_INTERVALS` intervals, a fine grid around its best on all of them, the
    vertex of a parabola through the best fine point and its neighbours."""
    few = np.linspace(0, len(rates) - 1, min(len(rates), COARSE_INTERVALS)).astype(int)
    coarse = np.arange(-max_lag, max_lag + COARSE_STEP / 2, COARSE_STEP)
    best = coarse[int(np.argmax([rates.score(tau, few) for tau in coarse]))]
    fine = best + np.arange(-COARSE_STEP, COARSE_STEP + FINE_STEP / 2, FINE_STEP)
    values = np.array([rates.score(tau) for tau in fine])
    k = int(np.clip(np.argmax(values), 1, len(fine) - 2))
    y0, y1, y2 = values[k - 1:k + 2]
    curvature = y0 - 2.0 * y1 + y2
    offset = 0.5 * (y0 - y2) / curvature if curvature < 0 else 0.0
    lag = float(fine[k] + np.clip(offset, -1.0, 1.0) * FINE_STEP)
    return Lag(seconds=lag, correlation=float(values.max()), intervals=len(rates))

"""Batch API: run the per-sample estimator over a whole recording (the same code path).

:func:`estimate_batch` feeds every sample to :meth:`AttitudeEstimator.update`, exactly as the
live node does, and collects the public :class:`~attitude_estimator.core.estimator.Snapshot`
after each; the covariances are then evaluated vectorised per chunk. So offline results are
bit-identical to the node's outputs for the same samples (tested over DDS). Magnetometer samples
are interleaved by stamp (:func:`interleave`), the order a node feeding both streams in stamp
order uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from attitude_estimator.core.estimator import AttitudeEstimator, Snapshot
from attitude_estimator.core.outcome import MagOutcome, Outcome
from attitude_estimator.core.parameters import EstimatorParameters

CHUNK = 1 << 16
"""Samples per chunk: bounds the memory of the per-sample Python objects on long recordings."""
_NAN4 = (math.nan,) * 4
_NAN3 = (math.nan,) * 3


@dataclass
class BatchResult:
    """Output of :func:`estimate_batch`, one row per input sample, in the ``world_frame``.

    Attributes:
        quaternions: (N, 4) w, x, y, z sensor → world; NaN before the first accepted sample.
        covariances: (N, 3, 3) world-frame orientation error covariance, rad².
        outcomes: what happened to each sample.
        gyro_biases: (N, 3) estimated gyro bias after each sample, rad/s.
        mag_outcomes: what happened to each magnetometer sample, in input order (``None``
            without magnetometer input; ``QUEUED`` for one still waiting for the IMU stream
            to pass ``stamp + mag_hold`` when the recording ended).
    """

    quaternions: NDArray[np.float64]
    covariances: NDArray[np.float64]
    outcomes: list[Outcome]
    gyro_biases: NDArray[np.float64]
    mag_outcomes: list[MagOutcome] | None = None


def interleave(imu_stamps: list[float], mag_stamps: list[float]) -> list[int]:
    """``fed[i]``: how many magnetometer samples go in before IMU sample ``i``.

    The order a node receiving both streams without transport delay sees: each stream in its
    own (input) order, a magnetometer sample before the first following IMU sample whose stamp
    is *later* than its own, so on equal stamps the IMU sample goes first (a 9-axis IMU or
    MAVROS stamps both messages of one reading alike). A non-finite magnetometer stamp goes in
    at once (and is rejected).
    """
    fed = []
    j = 0
    m = len(mag_stamps)
    keys = [k if math.isfinite(k) else -math.inf for k in mag_stamps]
    for ti in imu_stamps:
        while j < m and keys[j] < ti:
            j += 1
        fed.append(j)
    return fed


def estimate_batch(stamps: ArrayLike, gyro: ArrayLike, accel: ArrayLike,
                   params: EstimatorParameters | None = None,
                   mag_stamps: ArrayLike | None = None,
                   mag: ArrayLike | None = None) -> BatchResult:
    """Run :class:`AttitudeEstimator` over a recording, sample by sample.

    ``stamps`` (N,) s, ``gyro`` (N, 3) rad/s, ``accel`` (N, 3) m/s². Rejected samples repeat the
    previous estimate (NaN before the first accepted one). Optional magnetometer: ``mag_stamps``
    (M,) s and ``mag`` (M, 3) T, sensor frame, fed to
    :meth:`AttitudeEstimator.update_magnetometer` interleaved by stamp as :func:`interleave`
    says (the estimator then holds each until the IMU stream passes ``stamp + mag_hold``, as
    it does in the node; the rows stay one per IMU sample). Without it the run is the 6D one.
    """
    t, g, a = _imu_arrays(stamps, gyro, accel)
    est = AttitudeEstimator(params)
    feed = _MagnetometerFeed(est, t, mag_stamps, mag)
    n = len(t)
    q = np.empty((n, 4))
    cov = np.empty((n, 3, 3))
    biases = np.empty((n, 3))
    outcomes: list[Outcome] = []
    for start in range(0, n, CHUNK):
        stop = min(n, start + CHUNK)
        snaps = _run_chunk(est, feed, t[start:stop].tolist(), g[start:stop].tolist(),
                           a[start:stop].tolist(), feed.fed[start:stop], outcomes)
        q[start:stop] = [_NAN4 if s is None else s.orientation for s in snaps]
        biases[start:stop] = [_NAN3 if s is None else s.gyro_bias for s in snaps]
        cov[start:stop] = est.covariances_of(snaps)
    frame = est.frame
    return BatchResult(frame.orientations(q), frame.covariance(cov), outcomes, biases,
                       feed.finish())


def _imu_arrays(stamps: ArrayLike, gyro: ArrayLike, accel: ArrayLike
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(stamps (N,), gyro (N, 3), accel (N, 3))`` as float arrays, lengths checked."""
    t = np.asarray(stamps, dtype=float).reshape(-1)
    g = np.asarray(gyro, dtype=float).reshape(-1, 3)
    a = np.asarray(accel, dtype=float).reshape(-1, 3)
    if not len(t) == len(g) == len(a):
        raise ValueError(f"length mismatch: stamps {len(t)}, gyro {len(g)}, accel {len(a)}")
    return t, g, a


class _MagnetometerFeed:
    """The magnetometer samples of a batch run, handed to the estimator in stamp order.

    ``fed[i]``: how many go in before IMU sample ``i`` (:func:`interleave`); :meth:`up_to`
    feeds them, :meth:`finish` the rest and returns their outcomes in input order (None in 6D).
    """

    def __init__(self, est: AttitudeEstimator, imu_stamps: NDArray[np.float64],
                 mag_stamps: ArrayLike | None, mag: ArrayLike | None) -> None:
        if (mag is None) != (mag_stamps is None):
            raise ValueError("mag_stamps and mag go together")
        self._est = est
        self._next = 0
        self.on = mag is not None
        if not self.on:
            self._stamps: list[float] = []
            self._fields: list[list[float]] = []
            self.fed = [0] * len(imu_stamps)
            return
        self._stamps = np.asarray(mag_stamps, dtype=float).reshape(-1).tolist()
        self._fields = np.asarray(mag, dtype=float).reshape(-1, 3).tolist()
        if len(self._stamps) != len(self._fields):
            raise ValueError(f"length mismatch: mag_stamps {len(self._stamps)}, "
                             f"mag {len(self._fields)}")
        self.fed = interleave(imu_stamps.tolist(), self._stamps)
        est.mag_log = []

    def up_to(self, count: int) -> None:
        """Feed the samples before number ``count``."""
        update = self._est.update_magnetometer
        j = self._next
        while j < count:
            update(self._stamps[j], *self._fields[j])
            j += 1
        self._next = j

    def finish(self) -> list[MagOutcome] | None:
        """Feed those after the last IMU sample (they change no row, but get an outcome); the
        outcomes in input order, ``QUEUED`` for samples still waiting for the IMU stream."""
        if not self.on:
            return None
        self.up_to(len(self._stamps))
        outcomes = [MagOutcome.QUEUED] * len(self._stamps)
        log = self._est.mag_log or []
        for sequence, outcome in log:
            outcomes[sequence] = outcome
        self._est.mag_log = None
        return outcomes


def _run_chunk(est: AttitudeEstimator, feed: _MagnetometerFeed, stamps: list[float],
               gyro: list[list[float]], accel: list[list[float]], fed: list[int],
               outcomes: list[Outcome]) -> list[Snapshot | None]:
    """Feed one chunk of samples (appending their outcomes); the snapshot after each."""
    update = est.update
    snapshot = est.snapshot
    snaps: list[Snapshot | None] = []
    for ti, (gx, gy, gz), (ax, ay, az), jn in zip(stamps, gyro, accel, fed, strict=True):
        if feed.on:
            feed.up_to(jn)
        outcomes.append(update(ti, gx, gy, gz, ax, ay, az))
        snaps.append(snapshot())
    return snaps

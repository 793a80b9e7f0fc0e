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
    t = np.asarray(stamps, dtype=float).reshape(-1)
    g = np.asarray(gyro, dtype=float).reshape(-1, 3)
    a = np.asarray(accel, dtype=float).reshape(-1, 3)
    if not len(t) == len(g) == len(a):
        raise ValueError(f"length mismatch: stamps {len(t)}, gyro {len(g)}, accel {len(a)}")
    if (mag is None) != (mag_stamps is None):
        raise ValueError("mag_stamps and mag go together")
    est = AttitudeEstimator(params)
    n = len(t)
    mag_outcomes: list[MagOutcome] | None = None
    if mag is not None:
        mt = np.asarray(mag_stamps, dtype=float).reshape(-1).tolist()
        mf = np.asarray(mag, dtype=float).reshape(-1, 3).tolist()
        if len(mt) != len(mf):
            raise ValueError(f"length mismatch: mag_stamps {len(mt)}, mag {len(mf)}")
        fed = interleave(t.tolist(), mt)
        est.mag_log = []
        update_mag = est.update_magnetometer
    else:
        mt, mf, fed = [], [], [0] * n
    q = np.empty((n, 4))
    cov = np.empty((n, 3, 3))
    biases = np.empty((n, 3))
    outcomes: list[Outcome] = []
    nan4 = (math.nan,) * 4
    nan3 = (math.nan,) * 3
    update = est.update
    snapshot = est.snapshot
    j = 0
    for start in range(0, n, CHUNK):
        stop = min(n, start + CHUNK)
        quats: list[tuple[float, ...]] = []
        bias: list[tuple[float, ...]] = []
        snaps: list[Snapshot | None] = []
        for ti, (gx, gy, gz), (ax, ay, az), jn in zip(
                t[start:stop].tolist(), g[start:stop].tolist(), a[start:stop].tolist(),
                fed[start:stop], strict=True):
            while j < jn:
                update_mag(mt[j], *mf[j])
                j += 1
            outcomes.append(update(ti, gx, gy, gz, ax, ay, az))
            snap = snapshot()
            snaps.append(snap)
            if snap is not None:
                quats.append(snap.orientation)
                bias.append(snap.gyro_bias)
            else:
                quats.append(nan4)
                bias.append(nan3)
        q[start:stop] = quats
        biases[start:stop] = bias
        cov[start:stop] = est.covariances_of(snaps)
    while j < len(mt):  # after the last IMU sample: they change no row, but get an outcome
        update_mag(mt[j], *mf[j])
        j += 1
    if mag is not None:  # in input order; samples still waiting for the IMU stay QUEUED
        mag_outcomes = [MagOutcome.QUEUED] * len(mt)
        for sequence, outcome in est.mag_log:
            mag_outcomes[sequence] = outcome
        est.mag_log = None
    frame = est.frame
    return BatchResult(frame.orientations(q), frame.covariance(cov), outcomes, biases,
                       mag_outcomes)

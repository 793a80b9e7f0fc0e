"""Batch API: run the per-sample estimator over a whole recording (the same code path).

:func:`estimate_batch` feeds every sample to :meth:`AttitudeEstimator.update`, exactly as the
live node does, and collects the public :class:`~attitude_estimator.core.estimator.Snapshot`
after each; the covariances are then evaluated vectorised per chunk. So offline results are
bit-identical to the node's outputs for the same samples (tested over DDS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from attitude_estimator.core.estimator import AttitudeEstimator, Snapshot
from attitude_estimator.core.outcome import Outcome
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
    """

    quaternions: NDArray[np.float64]
    covariances: NDArray[np.float64]
    outcomes: list[Outcome]
    gyro_biases: NDArray[np.float64]


def estimate_batch(stamps: ArrayLike, gyro: ArrayLike, accel: ArrayLike,
                   params: EstimatorParameters | None = None) -> BatchResult:
    """Run :class:`AttitudeEstimator` over a recording, sample by sample.

    ``stamps`` (N,) s, ``gyro`` (N, 3) rad/s, ``accel`` (N, 3) m/s². Rejected samples repeat the
    previous estimate (NaN before the first accepted one).
    """
    t = np.asarray(stamps, dtype=float).reshape(-1)
    g = np.asarray(gyro, dtype=float).reshape(-1, 3)
    a = np.asarray(accel, dtype=float).reshape(-1, 3)
    if not len(t) == len(g) == len(a):
        raise ValueError(f"length mismatch: stamps {len(t)}, gyro {len(g)}, accel {len(a)}")
    est = AttitudeEstimator(params)
    n = len(t)
    q = np.empty((n, 4))
    cov = np.empty((n, 3, 3))
    biases = np.empty((n, 3))
    outcomes: list[Outcome] = []
    nan4 = (math.nan,) * 4
    nan3 = (math.nan,) * 3
    update = est.update
    snapshot = est.snapshot
    for start in range(0, n, CHUNK):
        stop = min(n, start + CHUNK)
        quats: list[tuple[float, ...]] = []
        bias: list[tuple[float, ...]] = []
        snaps: list[Snapshot | None] = []
        for ti, (gx, gy, gz), (ax, ay, az) in zip(t[start:stop].tolist(), g[start:stop].tolist(),
                                                  a[start:stop].tolist(), strict=True):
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
    frame = est.frame
    return BatchResult(frame.orientations(q), frame.covariance(cov), outcomes, biases)

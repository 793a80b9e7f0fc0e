"""Measure the estimator core: µs per sample (update loop), batch samples/s, filterpy cost.

Usage: ``python bench/tune_core.py [trial.hdf5]`` (default: the first shared BROAD trial).
Prints numbers only; nothing here is asserted (no timed tests).
"""

from __future__ import annotations

import argparse
import glob
import sys
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter, predict, update

from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.broad import load_broad
from attitude_estimator.data.recording import LoadError


def per_sample_us(stamps, gyro, accel, params: EstimatorParameters, repeat: int = 3) -> float:
    """Best-of-``repeat`` wall time of ``AttitudeEstimator.update`` per sample, µs (also used
    by ``benchmark.py``)."""
    rows = list(zip(stamps.tolist(), gyro.tolist(), accel.tolist(), strict=True))
    best = float("inf")
    for _ in range(repeat):
        est = AttitudeEstimator(params)
        update = est.update
        t0 = time.perf_counter()
        for t, (gx, gy, gz), (ax, ay, az) in rows:
            update(t, gx, gy, gz, ax, ay, az)
        best = min(best, time.perf_counter() - t0)
    return best / len(rows) * 1e6


def batch_rate(stamps, gyro, accel, params: EstimatorParameters, repeat: int = 3) -> float:
    """Best-of-``repeat`` samples/s of :func:`estimate_batch` (covariances included)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        estimate_batch(stamps, gyro, accel, params)
        best = min(best, time.perf_counter() - t0)
    return len(stamps) / best


def filterpy_us(n: int = 5000) -> tuple[float, float]:
    """µs of one predict + 2-D update: (functional API, KalmanFilter class)."""
    P = np.eye(6) * 1e-4
    F = np.eye(6)
    F[:3, 3:] = -0.04 * np.eye(3)
    Q = np.eye(6) * 1e-6
    H = np.zeros((2, 6))
    H[0, 1], H[1, 0] = -1.0, 1.0
    R = np.eye(2) * 1e-3
    z = np.array([0.01, 0.02])
    x = np.zeros(6)
    t0 = time.perf_counter()
    for _ in range(n):
        x1, P1 = predict(x, P, F, Q)
        update(x1, P1, z, R, H)
    functional = (time.perf_counter() - t0) / n * 1e6
    kf = KalmanFilter(dim_x=6, dim_z=2)
    kf.F, kf.Q, kf.H = F, Q, H
    zc = z.reshape(2, 1)
    t0 = time.perf_counter()
    for _ in range(n):
        kf.x = np.zeros((6, 1))
        kf.P = P
        kf.predict()
        kf.update(zc, R=R)
    cls = (time.perf_counter() - t0) / n * 1e6
    return functional, cls


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example (no DDS involved):\n"
               "  .venv/bin/python bench/tune_core.py ../shared/datasets/broad/"
               "02_undisturbed_slow_rotation_B.hdf5\n")
    parser.add_argument("trial", nargs="?", help="BROAD trial (.hdf5); default: the first "
                        "one in shared/datasets/broad beside the repository")
    args = parser.parse_args(argv)
    path = args.trial
    if path is None:
        trials = sorted(glob.glob(str(Path(__file__).resolve().parents[2]
                                      / "shared/datasets/broad/*.hdf5")))
        if not trials:
            parser.error("no BROAD trial found beside the repository: give one")
        path = trials[0]
    try:
        rec = load_broad(path)
    except LoadError as error:
        parser.error(str(error))
    stamps, gyro, accel = rec.stamps, rec.gyro, rec.accel
    p = EstimatorParameters()
    print(f"{path}: {len(stamps)} samples")
    print(f"update, EKF on:   {per_sample_us(stamps, gyro, accel, p):6.2f} µs/sample")
    print(f"update, gyro only:{per_sample_us(stamps, gyro, accel, p.replace(use_ekf=False)):6.2f}"
          " µs/sample")
    print(f"estimate_batch:   {batch_rate(stamps, gyro, accel, p):8.0f} samples/s")
    f, c = filterpy_us()
    print(f"filterpy predict+update: functional {f:.1f} µs, KalmanFilter class {c:.1f} µs")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Read one BROAD benchmark trial (``.hdf5``) into a :class:`Recording`, ROS-free (h5py).

BROAD (Laidig et al., Data 6(7), 2021, CC BY 4.0) stores per trial ``imu_gyr`` (N×3, rad/s),
``imu_acc`` (N×3, m/s²), ``opt_quat`` (N×4, w,x,y,z sensor → ENU, NaN where tracking was lost),
``movement`` (N, bool), the attribute ``sampling_rate`` (Hz) and ``imu_mag`` (N×3, µT, read
into ``Recording.mag`` in tesla when present). Sample ``k`` is at
``k / sampling_rate`` s; the trial has no integer stamps (``stamps_ns is None``). The noise
variances are those of its IMU (myon aktos-t), measured over the first 5 s at rest of trials
02, 05, 07 and 09 (per axis 2–3·10⁻⁶ (rad/s)² and 2–5·10⁻³ (m/s²)²).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from attitude_estimator.data.recording import LoadError, Recording

SUFFIXES = (".hdf5", ".h5")
DATASETS = ("imu_gyr", "imu_acc", "opt_quat", "movement")
MAG_DATASET = "imu_mag"  # µT, optional
TESLA_PER_MICROTESLA = 1e-6
GYRO_VARIANCE = 3.0e-6  # (rad/s)², each axis
ACCEL_VARIANCE = 3.0e-3  # (m/s²)², each axis


def load_broad(path: str | Path) -> Recording:
    """Read one BROAD trial into a :class:`Recording` of kind ``"broad"``.

    Raises:
        LoadError: unreadable or corrupt file, missing datasets or attribute, inconsistent
            lengths, invalid sampling rate.
    """
    path = Path(path)
    rate, arrays = _read_trial(path)
    if not np.isfinite(rate) or rate <= 0.0:
        raise LoadError(f"{path}: invalid sampling_rate {rate}")
    stamps = np.arange(len(arrays["gyro"]), dtype=np.float64) / rate
    try:
        return Recording(
            name=path.stem,
            stamps=stamps,
            kind="broad",
            source=str(path),
            rate_hz=rate,
            gyro_variance=np.full(3, GYRO_VARIANCE),
            accel_variance=np.full(3, ACCEL_VARIANCE),
            **arrays,
        )
    except ValueError as error:
        raise LoadError(f"{path}: inconsistent datasets: {error}") from None


def _read_trial(path: Path) -> tuple[float, dict[str, np.ndarray | None]]:
    """(sampling rate Hz, the trial's arrays as :class:`Recording` fields: ``gyro`` rad/s,
    ``accel`` m/s², ``reference``, ``movement``, ``mag`` T or ``None``) of a BROAD file.
    Raises LoadError: not HDF5, a dataset or the rate attribute missing."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            missing = [name for name in DATASETS if name not in f]
            if missing:
                raise LoadError(f"{path}: missing dataset(s) {', '.join(missing)}")
            if "sampling_rate" not in f.attrs:
                raise LoadError(f"{path}: missing attribute sampling_rate")
            rate = float(np.asarray(f.attrs["sampling_rate"]).reshape(-1)[0])
            return rate, {
                "gyro": np.asarray(f["imu_gyr"], dtype=np.float64),
                "accel": np.asarray(f["imu_acc"], dtype=np.float64),
                "reference": np.asarray(f["opt_quat"], dtype=np.float64),
                "movement": np.asarray(f["movement"]).astype(bool).reshape(-1),
                "mag": (np.asarray(f[MAG_DATASET], dtype=np.float64) * TESLA_PER_MICROTESLA
                        if MAG_DATASET in f else None),
            }
    except LoadError:
        raise
    except OSError as error:  # h5py raises OSError for non-HDF5 / truncated files
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise LoadError(f"{path}: cannot read as HDF5 ({reason})") from None

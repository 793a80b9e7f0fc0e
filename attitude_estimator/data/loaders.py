"""Load recordings for evaluation: BROAD ``.hdf5`` trials and rosbag2 bags, ROS-free.

:func:`load` accepts a BROAD trial file, a rosbag2 bag (a folder holding ``metadata.yaml``, or a
single ``.mcap`` / ``.db3`` file), or a folder containing any mix of those, and returns a list of
:class:`~attitude_estimator.data.recording.Recording`. Bags are read by
:func:`attitude_estimator.data.bags.load_bag`. Every failure is a :class:`DatasetError` whose
message is one line naming the file.

BROAD (Laidig et al., Data 6(7), 2021, CC BY 4.0) stores per trial ``imu_gyr`` (N×3, rad/s),
``imu_acc`` (N×3, m/s²), ``opt_quat`` (N×4, w,x,y,z sensor → ENU, NaN where tracking was lost),
``movement`` (N, bool) and the attribute ``sampling_rate`` (Hz); stamps are ``index / rate`` s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from attitude_estimator.data.recording import Recording

HDF5_SUFFIXES = (".hdf5", ".h5")
BAG_SUFFIXES = (".mcap", ".db3")
BROAD_DATASETS = ("imu_gyr", "imu_acc", "opt_quat", "movement")


class DatasetError(Exception):
    """A recording cannot be loaded; ``str(error)`` is a one-line message naming the file."""


def load(path: str | Path) -> list[Recording]:
    """Load one trial, one bag, or every trial and bag in a folder (sorted by name).

    Raises:
        DatasetError: missing path, unreadable or corrupt file, missing datasets, empty folder.
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or directory")
    if _is_bag(path):
        return [_load_bag(path)]
    if path.is_dir():
        members = sorted(p for p in path.iterdir() if _is_bag(p) or _is_hdf5(p))
        if not members:
            raise DatasetError(f"{path}: folder holds no .hdf5 trials or rosbag2 bags")
        return [rec for member in members for rec in load(member)]
    if _is_hdf5(path):
        return [load_broad(path)]
    raise DatasetError(f"{path}: not a BROAD .hdf5 file, rosbag2 bag or folder of them")


def load_broad(path: str | Path) -> Recording:
    """Read one BROAD trial into a :class:`Recording` of kind ``"broad"``."""
    import h5py

    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            missing = [name for name in BROAD_DATASETS if name not in f]
            if missing:
                raise DatasetError(f"{path}: missing dataset(s) {', '.join(missing)}")
            if "sampling_rate" not in f.attrs:
                raise DatasetError(f"{path}: missing attribute sampling_rate")
            rate = float(np.asarray(f.attrs["sampling_rate"]).reshape(-1)[0])
            gyro = np.asarray(f["imu_gyr"], dtype=np.float64)
            accel = np.asarray(f["imu_acc"], dtype=np.float64)
            reference = np.asarray(f["opt_quat"], dtype=np.float64)
            movement = np.asarray(f["movement"]).astype(bool).reshape(-1)
    except DatasetError:
        raise
    except OSError as error:  # h5py raises OSError for non-HDF5 / truncated files
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise DatasetError(f"{path}: cannot read as HDF5 ({reason})") from None
    if not np.isfinite(rate) or rate <= 0.0:
        raise DatasetError(f"{path}: invalid sampling_rate {rate}")
    stamps = np.arange(len(gyro), dtype=np.float64) / rate
    try:
        return Recording(
            name=path.stem,
            stamps=stamps,
            gyro=gyro,
            accel=accel,
            reference=reference,
            movement=movement,
            kind="broad",
            source=str(path),
            rate_hz=rate,
        )
    except ValueError as error:
        raise DatasetError(f"{path}: inconsistent datasets: {error}") from None


def _is_hdf5(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in HDF5_SUFFIXES


def _is_bag(path: Path) -> bool:
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.is_file() and path.suffix.lower() in BAG_SUFFIXES


def _load_bag(path: Path) -> Recording:
    try:
        from attitude_estimator.data import bags as bagio
    except ImportError as error:
        raise DatasetError(f"{path}: cannot read rosbag2 bags ({error})") from None
    try:
        return bagio.load_bag(path)
    except bagio.BagError as error:
        message = " ".join(str(error).split())
        raise DatasetError(message if str(path) in message else f"{path}: {message}") from None

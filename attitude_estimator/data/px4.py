"""Read a PX4 flight log (ULog ``.ulg``) into a :class:`Recording`, ROS-free (pyulog).

* IMU: ``sensor_combined`` (``timestamp`` µs since boot, ``gyro_rad[3]`` — older logs
  ``gyro_rad_s[3]`` — rad/s, ``accelerometer_m_s2[3]`` m/s²), FRD body turned into FLU by
  negating y and z. Stamps ``ns = 1000 · µs``; ``stamps`` from them with
  ``ros_convention.stamp_to_seconds``, exactly as a converted bag gives them.
* Reference: ``vehicle_attitude.q`` (w, x, y, z, FRD → NED; PX4's own EKF2, a reference, not
  truth) turned into ENU/FLU, ``q_ENU←FLU = R ⊗ q ⊗ S``, stamped with ``timestamp_sample`` (the
  IMU time the estimate belongs to) where logged, else ``timestamp``. It is kept at its own
  stamps (``reference_samples``) and slerped to the IMU stamps (``reference``) by
  :func:`attitude_estimator.data.reference.interpolate_reference`, as for a PX4 bag.
* Noise variances: ``EKF2_GYR_NOISE²`` and ``EKF2_ACC_NOISE²`` from the log's parameters
  (PX4 defaults if absent).
* Magnetometer (``Recording.mag``, T, FLU, at its own stamps): ``vehicle_magnetometer``
  (``magnetometer_ga[3]``, calibrated, body FRD; ``timestamp_sample`` where logged), else the
  older ``sensor_combined.magnetometer_ga[3]`` at ``timestamp +
  magnetometer_timestamp_relative`` (each magnetometer sample once); gauss × 10⁻⁴ = tesla.
* A log that ends inside a message (cut off: the logger died, the copy was incomplete) is
  read as far as it goes, with a warning in ``Recording.warnings`` saying how many IMU
  samples (and seconds) were read.

Robust to real logs: of several instances (``multi_id``) the one with most samples, repeated
subscriptions of it merged, timestamps sorted and de-duplicated (first kept); rows with a zero
stamp, a missing accelerometer sample (``accelerometer_timestamp_relative`` invalid) or
non-finite values dropped.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import (
    LoadError,
    Recording,
    nominal_rate,
    one_line,
    stamp_order,
)
from attitude_estimator.data.reference import interpolate_reference
from attitude_estimator.data.ros_convention import nanoseconds_to_seconds

SUFFIXES = (".ulg",)
GYRO_NOISE = 0.015  # rad/s, EKF2_GYR_NOISE default
ACCEL_NOISE = 0.35  # m/s², EKF2_ACC_NOISE default
RELATIVE_TIMESTAMP_INVALID = 0x7FFFFFFF  # sensor_combined: accelerometer sample missing
NANOSECONDS_PER_MICROSECOND = 1000
# q_ENU←FLU = R ⊗ q_NED←FRD ⊗ S: R turns NED into ENU, S turns FLU into FRD (w, x, y, z).
NED_TO_ENU = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])
FRD_TO_FLU_AXES = np.array([1.0, -1.0, -1.0])  # multiply a body vector's components
TESLA_PER_GAUSS = 1e-4
HEADER_SIZE = 3  # bytes of a ULog message header (msg_size uint16, msg_type uint8)
TOPICS = ["sensor_combined", "vehicle_attitude", "vehicle_magnetometer"]


class _CutDetector(io.RawIOBase):
    """A read-only file that notes a short read: pyulog stops silently where a log is cut
    inside a message. It reads a message as a 3-byte header and then its payload, so a log
    that ends cleanly ends with an empty read of a header; any other short read means the
    file ends inside a message."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self._file = path.open("rb")
        self.cut = False

    def read(self, size: int = -1) -> bytes:
        data = self._file.read(size)
        if size >= 0 and len(data) < size and not (size == HEADER_SIZE and not data):
            self.cut = True
        return data

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._file.seek(offset, whence)

    def tell(self) -> int:
        return self._file.tell()

    def close(self) -> None:
        self._file.close()
        super().close()


def topic_rows(ulog: object, name: str) -> dict[str, np.ndarray] | None:
    """All samples of topic ``name`` from its fullest instance (``multi_id``), merged over
    repeated subscriptions of that instance, sorted by ``timestamp`` (µs) with duplicates and
    zero stamps dropped; ``None`` if the log has no such topic."""
    by_instance: dict[int, list] = {}
    for data in ulog.data_list:
        if data.name == name:
            by_instance.setdefault(data.multi_id, []).append(data.data)
    if not by_instance:
        return None
    parts = max(by_instance.values(), key=lambda p: (sum(len(d["timestamp"]) for d in p)))
    fields = set.intersection(*(set(d) for d in parts))
    rows = {f: np.concatenate([np.asarray(d[f]) for d in parts]) for f in fields}
    t = rows["timestamp"].astype(np.int64)
    first = stamp_order(t)
    first = first[t[first] > 0]
    return {f: v[first] for f, v in rows.items()}


def _vector(rows: dict[str, np.ndarray], names: tuple[str, ...], path: Path) -> np.ndarray:
    """(K, 3) float64 of the first field ``name[0..2]`` present among ``names``."""
    for name in names:
        if all(f"{name}[{i}]" in rows for i in range(3)):
            return np.column_stack([rows[f"{name}[{i}]"] for i in range(3)]).astype(np.float64)
    raise LoadError(f"{path}: sensor_combined has no field {names[0]}[3]")


def _reference(ulog: object) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamps ns (M,), q_ENU←FLU (M, 4)) of ``vehicle_attitude``, or ``None`` if unusable."""
    att = topic_rows(ulog, "vehicle_attitude")
    if att is None or not all(f"q[{i}]" in att for i in range(4)):
        return None
    t = att["timestamp"].astype(np.int64)
    if "timestamp_sample" in att:
        sample_t = att["timestamp_sample"].astype(np.int64)
        t = np.where(sample_t > 0, sample_t, t)
    q = np.column_stack([att[f"q[{i}]"] for i in range(4)]).astype(np.float64)
    good = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5) & (t > 0)
    t, q = t[good], q[good]
    first = stamp_order(t)
    if len(first) == 0:
        return None
    t, q = t[first], q[first]
    q_enu = quat.multiply(NED_TO_ENU, quat.multiply(quat.normalise(q), FLU_TO_FRD))
    return t * NANOSECONDS_PER_MICROSECOND, q_enu


def _magnetometer(ulog: object, sensor: dict[str, np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamps ns (K,), field T FLU (K, 3)) of the log's magnetometer, or ``None``."""
    names = tuple(f"magnetometer_ga[{i}]" for i in range(3))
    mag = topic_rows(ulog, "vehicle_magnetometer")
    if mag is not None and all(n in mag for n in names):
        t = mag["timestamp"].astype(np.int64)
        if "timestamp_sample" in mag:
            t = np.where(mag["timestamp_sample"] > 0, mag["timestamp_sample"].astype(np.int64), t)
    elif all(n in sensor for n in names) and "magnetometer_timestamp_relative" in sensor:
        mag, relative = sensor, sensor["magnetometer_timestamp_relative"].astype(np.int64)
        t = np.where(relative != RELATIVE_TIMESTAMP_INVALID, mag["timestamp"] + relative, 0)
    else:
        return None
    field = np.column_stack([mag[n] for n in names]).astype(np.float64)
    first = stamp_order(t)
    t, field = t[first], field[first]
    keep = (t > 0) & np.all(np.isfinite(field), axis=1)
    if not keep.any():
        return None
    return (t[keep] * NANOSECONDS_PER_MICROSECOND,
            field[keep] * FRD_TO_FLU_AXES * TESLA_PER_GAUSS)


def _read_ulog(path: Path) -> tuple[object, bool, str]:
    """(the parsed ``pyulog.ULog`` of :data:`TOPICS`, whether the file ends inside a message,
    what pyulog printed while parsing). Raises LoadError: not a readable ULog."""
    from pyulog import ULog

    try:
        with _CutDetector(path) as log_file, contextlib.redirect_stdout(io.StringIO()) as said:
            ulog = ULog(log_file, TOPICS)  # pyulog prints its warnings: collected in `said`
            cut = log_file.cut
    except Exception as error:  # pyulog raises many types for a bad file
        raise LoadError(f"{path}: not a readable PX4 ULog ({one_line(error)})") from None
    return ulog, cut, said.getvalue()


def _imu_samples(imu: dict[str, np.ndarray], path: Path
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps ns (N,), gyro rad/s (N, 3), specific force m/s² (N, 3)), body FLU, of the
    valid ``sensor_combined`` rows: finite, with an accelerometer sample. Raises LoadError:
    none is valid."""
    gyro = _vector(imu, ("gyro_rad", "gyro_rad_s"), path) * FRD_TO_FLU_AXES
    accel = _vector(imu, ("accelerometer_m_s2",), path) * FRD_TO_FLU_AXES
    ok = np.all(np.isfinite(gyro), axis=1) & np.all(np.isfinite(accel), axis=1)
    if "accelerometer_timestamp_relative" in imu:
        ok &= imu["accelerometer_timestamp_relative"] != RELATIVE_TIMESTAMP_INVALID
    if not ok.any():
        raise LoadError(f"{path}: sensor_combined has no valid sample")
    stamps_ns = imu["timestamp"][ok].astype(np.int64) * NANOSECONDS_PER_MICROSECOND
    return stamps_ns, gyro[ok], accel[ok]


def _noise_variances(ulog: object) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis (gyro (rad/s)², accelerometer (m/s²)²) noise variances: ``EKF2_GYR_NOISE²``
    and ``EKF2_ACC_NOISE²`` of the log's parameters, PX4's defaults where absent."""
    params = ulog.initial_parameters
    gyro_noise = float(params.get("EKF2_GYR_NOISE", GYRO_NOISE))
    accel_noise = float(params.get("EKF2_ACC_NOISE", ACCEL_NOISE))
    return np.full(3, gyro_noise**2), np.full(3, accel_noise**2)


def _warnings(path: Path, cut: bool, corrupt: bool, said: str, stamps_ns: np.ndarray
              ) -> tuple[str, ...]:
    """The loader's one-line warnings: a cut-off or corrupt log and how much of it was read
    (``stamps_ns`` of the IMU samples read, ns), else what pyulog printed, if anything."""
    if cut or corrupt:
        span = (stamps_ns[-1] - stamps_ns[0]) * 1e-9
        what = "ends inside a message (truncated)" if cut else "is corrupt"
        return (f"{path}: the log {what}: read {len(stamps_ns)} IMU samples "
                f"({span:.1f} s) up to where it could be parsed",)
    if said.strip():
        return (f"{path}: pyulog: {' '.join(said.split())}",)
    return ()


def load_px4(path: str | Path) -> Recording:
    """Read a PX4 ULog into a :class:`Recording` (see module doc): kind ``"px4"`` if the log
    has a usable ``vehicle_attitude``, else ``"imu"`` (no reference).

    Raises:
        LoadError: not a readable ULog, no (valid) ``sensor_combined`` sample.
    """
    path = Path(path)
    ulog, cut, said = _read_ulog(path)
    imu = topic_rows(ulog, "sensor_combined")
    if imu is None or len(imu["timestamp"]) == 0:
        where = " before its first one (truncated)" if cut or ulog.file_corruption else ""
        raise LoadError(f"{path}: log has no sensor_combined samples{where}")
    stamps_ns, gyro, accel = _imu_samples(imu, path)
    stamps = np.asarray(nanoseconds_to_seconds(stamps_ns), dtype=np.float64)
    gyro_variance, accel_variance = _noise_variances(ulog)
    reference = _reference(ulog)
    ref_ns, ref_q = reference if reference is not None else (None, None)
    magnetometer = _magnetometer(ulog, imu)
    mag_ns, mag = magnetometer if magnetometer is not None else (None, None)
    return Recording(
        name=path.stem,
        stamps=stamps,
        gyro=gyro,
        accel=accel,
        reference=None if reference is None else interpolate_reference(stamps_ns, ref_ns, ref_q),
        kind="imu" if reference is None else "px4",
        source=str(path),
        rate_hz=nominal_rate(stamps),
        stamps_ns=stamps_ns,
        reference_stamps_ns=ref_ns,
        reference_samples=ref_q,
        gyro_variance=gyro_variance,
        accel_variance=accel_variance,
        mag=mag,
        mag_stamps_ns=mag_ns,
        reference_name="" if reference is None else "vehicle_attitude (PX4 EKF2)",
        warnings=_warnings(path, cut, ulog.file_corruption, said, stamps_ns),
    )

"""data.bags: bundled bags → Recording, reference matching (data.reference), raw iteration,
and its errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers.cli import run_main
from helpers.paths import DATASETS
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data import reference
from attitude_estimator.data.bags import BagError, iter_raw, load_bag
from attitude_estimator.data.loaders import load
from attitude_estimator.data.recording import LoadError
from attitude_estimator.data.ros_convention import nanoseconds_to_stamp
from attitude_estimator.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / "bags"
DATA = DATASETS
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def _header(ns: int, frame: str) -> object:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](*nanoseconds_to_stamp(ns)), frame_id=frame)


def write_bag(path: Path, imu_ns: list[int] = (), ref_ns: list[int] = (),
              imu_topic: str = "/imu/data_raw", gyro_cov: np.ndarray | None = None) -> Path:
    """A small MCAP bag with level-at-rest IMU samples and identity references."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        if imu_ns:
            c_imu = writer.add_connection(imu_topic, "sensor_msgs/msg/Imu", typestore=TS)
        if ref_ns:
            c_ref = writer.add_connection("/ground_truth/attitude",
                                          "geometry_msgs/msg/QuaternionStamped", typestore=TS)
        vec = T["geometry_msgs/msg/Vector3"]
        for ns in imu_ns:
            msg = T["sensor_msgs/msg/Imu"](
                header=_header(ns, "imu_link"),
                orientation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
                orientation_covariance=np.r_[-1.0, np.zeros(8)],
                angular_velocity=vec(0.01, 0.02, 0.03),
                angular_velocity_covariance=np.zeros(9) if gyro_cov is None else gyro_cov,
                linear_acceleration=vec(0.0, 0.0, 9.81),
                linear_acceleration_covariance=np.zeros(9))
            writer.write(c_imu, ns, TS.serialize_cdr(msg, msg.__msgtype__))
        for ns in ref_ns:
            msg = T["geometry_msgs/msg/QuaternionStamped"](
                header=_header(ns, "world"),
                quaternion=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))
            writer.write(c_ref, ns, TS.serialize_cdr(msg, msg.__msgtype__))
    return path


def test_broad_clip_matches_the_hdf5_trial() -> None:
    rec = load_bag(BAGS / "broad_09_breaks_clip")
    assert rec.kind == "broad" and rec.frame_id == "imu_link"
    assert rec.rate_hz == pytest.approx(285.714, abs=1e-2)
    with h5py.File(DATA / "broad" / "09_undisturbed_fast_rotation_with_breaks_B.hdf5") as f:
        rate = float(f.attrs["sampling_rate"])
        first = round((rec.stamps[0] - 1.0) * rate)
        part = slice(first, first + len(rec))
        np.testing.assert_array_equal(rec.gyro, f["imu_gyr"][part])
        np.testing.assert_array_equal(rec.accel, f["imu_acc"][part])
        np.testing.assert_array_equal(rec.movement, f["movement"][part].astype(bool))
        np.testing.assert_array_equal(rec.reference, f["opt_quat"][part])  # NaN where lost
    assert first == int(np.ceil(20.0 * rate))  # first sample at or after 20 s
    assert 0 < rec.movement.sum() < len(rec)


@pytest.mark.parametrize("name", ["px4_sample_log_small", "px4_sample_appended_multiple"])
def test_px4_bags_reference_interpolated_inside_its_span(name: str) -> None:
    rec = load_bag(BAGS / name)
    assert rec.kind == "px4" and rec.movement is None
    assert np.all(np.diff(rec.stamps) > 0)
    finite = np.all(np.isfinite(rec.reference), axis=1)
    assert finite.mean() > 0.95
    np.testing.assert_allclose(np.linalg.norm(rec.reference[finite], axis=1), 1.0, atol=1e-9)
    ref = [(stamp, msg) for _, _, stamp, msg in iter_raw(BAGS / name, ["/ground_truth/attitude"])]
    first_ref = ref[0][0]
    assert not np.any(finite[rec.stamps_ns < first_ref])  # NaN before the span
    # the reference messages are kept as they are, at their own stamps
    assert len(rec.reference_stamps_ns) == len(ref) and rec.reference_stamps_ns[0] == first_ref
    imu_times = [t for _, _, t, _ in iter_raw(BAGS / name, ["/imu/data_raw"])]
    np.testing.assert_array_equal(rec.stamps_ns, imu_times)  # header stamps = bag times here
    np.testing.assert_allclose(rec.gyro_variance, [0.015**2] * 3, rtol=1e-6)  # EKF2 defaults
    np.testing.assert_allclose(rec.accel_variance, [0.35**2] * 3, rtol=1e-6)


def test_interpolation_is_slerp_between_neighbours() -> None:
    q0 = quat.from_axis_angle([1.0, 0.0, 0.0], 0.0)
    q1 = -quat.from_axis_angle([1.0, 0.0, 0.0], 0.2)  # other hemisphere: shorter arc wanted
    ref_ns = np.array([1_000, 2_000, 5_000_000_000])
    refs = np.vstack([q0, q1, q1])
    out = reference.interpolate_reference(
        np.array([500, 1_000, 1_250, 1_500, 2_000, 3_000, 5_000_000_000]), ref_ns, refs)
    assert np.all(np.isnan(out[0]))  # before the span
    angles = 2 * np.arccos(np.clip(np.abs(out[1:5, 0]), None, 1.0))
    np.testing.assert_allclose(angles, [0.0, 0.05, 0.1, 0.2], atol=1e-12)
    assert np.all(np.isnan(out[5]))  # inside a gap longer than MAX_REFERENCE_GAP
    np.testing.assert_allclose(np.abs(out[6]), np.abs(q1))  # on the sample after the gap


def test_exact_match_leaves_missing_stamps_nan() -> None:
    refs = np.array([[1.0, 0, 0, 0], [0.0, 1, 0, 0]])
    out = reference.match_exact(np.array([10, 20, 30]), np.array([30, 10]), refs)
    np.testing.assert_array_equal(out[0], refs[1])
    assert np.all(np.isnan(out[1]))
    np.testing.assert_array_equal(out[2], refs[0])


def test_single_mcap_file_and_registry_load_accepted() -> None:
    folder = BAGS / "px4_sample_log_small"
    by_file = load_bag(folder / "px4_sample_log_small.mcap")
    by_folder = load_bag(folder)
    np.testing.assert_array_equal(by_file.stamps, by_folder.stamps)
    (via_registry,) = load(folder)
    np.testing.assert_array_equal(via_registry.gyro, by_folder.gyro)


def test_iter_raw_yields_bytes_in_time_order() -> None:
    bag = BAGS / "px4_sample_appended_multiple"
    items = list(iter_raw(bag))
    assert {t for t, *_ in items} == {"/imu/data_raw", "/ground_truth/attitude", "/imu/mag"}
    assert all(isinstance(raw, bytes) for *_, raw in items)
    times = [t for _, _, t, _ in items]
    assert times == sorted(times)
    imu = [x for x in items if x[0] == "/imu/data_raw"]
    assert len(imu) == len(load_bag(bag))
    assert imu[0][1] == "sensor_msgs/msg/Imu"
    with pytest.raises(BagError, match="no topic /nope"):
        list(iter_raw(bag, ["/nope"]))


def _one_line(error: BaseException, path: Path) -> str:
    text = str(error)
    assert "\n" not in text and str(path) in text
    return text


@pytest.mark.parametrize("keep", [0.5, 0.97])
def test_truncated_bag_is_a_bag_error(tmp_path: Path, keep: float) -> None:
    bag = tmp_path / "cut"
    shutil.copytree(BAGS / "px4_sample_appended_multiple", bag)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(BagError) as info:
        load_bag(bag)
    assert "truncated" in _one_line(info.value, bag)
    with pytest.raises(LoadError):
        load(bag)


def test_not_a_bag_and_missing_path(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such bag"):
        load_bag(tmp_path / "missing")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 50)
    with pytest.raises(BagError) as info:
        load_bag(junk)
    _one_line(info.value, junk)


def test_missing_imu_topic(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "ref_only", ref_ns=[1_000_000_000, 2_000_000_000])
    with pytest.raises(BagError) as info:
        load_bag(bag)
    assert "no sensor_msgs/msg/Imu topic" in _one_line(info.value, bag)


def test_only_imu_topic_under_another_name_is_used(tmp_path: Path) -> None:
    stamps = [1_000_000_000 + k * 5_000_000 for k in range(10)]
    bag = write_bag(tmp_path / "other", imu_ns=stamps, imu_topic="/drone/imu")
    rec = load_bag(bag)
    assert len(rec) == 10
    np.testing.assert_array_equal(rec.stamps_ns, stamps)
    np.testing.assert_allclose(rec.gyro[0], [0.01, 0.02, 0.03])


def test_no_ground_truth(tmp_path: Path) -> None:
    stamps = [1_000_000_000 + k * 5_000_000 for k in range(20)]
    bag = write_bag(tmp_path / "imu_only", imu_ns=stamps)
    rec = load_bag(bag)
    assert rec.kind == "imu" and rec.reference is None and rec.movement is None
    assert rec.reference_stamps_ns is None and rec.reference_samples is None
    assert rec.stamps[1] - rec.stamps[0] == pytest.approx(0.005)
    np.testing.assert_allclose(rec.accel[0], [0.0, 0.0, 9.81])
    assert rec.gyro_variance is None and rec.accel_variance is None  # zero covariance: unknown


def test_per_axis_variances_from_the_covariance_diagonal(tmp_path: Path) -> None:
    cov = np.zeros(9)
    cov[[0, 4, 8]] = [1e-6, 2e-6, 3e-6]
    cov[1] = 5.0  # off-diagonal: not a variance
    bag = write_bag(tmp_path / "cov", imu_ns=[1_000_000_000, 1_005_000_000], gyro_cov=cov)
    np.testing.assert_array_equal(load_bag(bag).gyro_variance, [1e-6, 2e-6, 3e-6])


def test_reference_but_no_imu_message(tmp_path: Path) -> None:
    bag = tmp_path / "empty_imu"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.add_connection("/imu/data_raw", "sensor_msgs/msg/Imu", typestore=TS)
    with pytest.raises(BagError, match="holds no messages"):
        load_bag(bag)


def test_evaluate_cli_on_truncated_bag_exits_cleanly(tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    shutil.copytree(BAGS / "px4_sample_log_small", bag)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:5000])
    result = run_main(evaluate.main, bag)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr and "truncated" in result.stderr

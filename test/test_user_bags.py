"""A user's own bags: several Imu topics (MAVROS), a reference from any orientation topic
(Imu orientation, QuaternionStamped, PoseStamped, Odometry, ...), a MagneticField topic; in
the loader, evaluate and convert (ROS-free)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import DATASETS
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from attitude_estimator.data import convert
from attitude_estimator.data.bags import BagError, load_bag
from attitude_estimator.data.loaders import LoadOptions, load_file
from attitude_estimator.data.ros_convention import nanoseconds_to_stamp, quaternion_to_ros

REPO = Path(__file__).resolve().parents[1]
LOG = DATASETS / "px4" / "sample_appended_multiple.ulg"
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
IMU = "sensor_msgs/msg/Imu"


def _header(ns: int, frame: str = "base_link") -> object:
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        *nanoseconds_to_stamp(ns)), frame_id=frame)


def _quaternion(wxyz: np.ndarray) -> object:
    return T["geometry_msgs/msg/Quaternion"](*quaternion_to_ros(wxyz))


def _imu(ns: int, gyro: np.ndarray, accel: np.ndarray, orientation: np.ndarray | None) -> object:
    vec = T["geometry_msgs/msg/Vector3"]
    cov = np.zeros(9)
    cov[0] = -1.0 if orientation is None else 0.0
    return T[IMU](header=_header(ns), orientation=_quaternion(
        orientation if orientation is not None else np.array([1.0, 0, 0, 0])),
        orientation_covariance=cov, angular_velocity=vec(*gyro),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(*accel),
        linear_acceleration_covariance=np.zeros(9))


def _pose(msgtype: str, ns: int, q: np.ndarray) -> object:
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0),
                                       orientation=_quaternion(q))
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return T[msgtype](header=_header(ns, "map"), pose=pose)
    if msgtype == "geometry_msgs/msg/QuaternionStamped":
        return T[msgtype](header=_header(ns, "map"), quaternion=_quaternion(q))
    if msgtype == "geometry_msgs/msg/TransformStamped":
        return T[msgtype](header=_header(ns, "map"), child_frame_id="body",
                          transform=T["geometry_msgs/msg/Transform"](
                              translation=T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                              rotation=_quaternion(q)))
    with_cov = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))
    if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
        return T[msgtype](header=_header(ns, "map"), pose=with_cov)
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](0, 0, 0),
                                          angular=T["geometry_msgs/msg/Vector3"](0, 0, 0)),
        covariance=np.zeros(36))
    return T[msgtype](header=_header(ns, "odom"), child_frame_id="base_link", pose=with_cov,
                      twist=twist)


def write_user_bag(path: Path, reference_type: str = IMU, reference_topic: str =
                   "/mavros/imu/data", raw_topic: str = "/mavros/imu/data_raw") -> Path:
    """The PX4 log as a drone bag would hold it: raw IMU on ``raw_topic``, PX4's attitude
    on ``reference_topic`` (as an Imu orientation — MAVROS — or another type), the
    magnetometer on /mavros/imu/mag."""
    rec = load_file(LOG)
    events = [(int(t), 0, k) for k, t in enumerate(rec.stamps_ns)]
    events += [(int(t), 1, k) for k, t in enumerate(rec.reference_stamps_ns)]
    events += [(int(t), 2, k) for k, t in enumerate(rec.mag_stamps_ns)]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        raw = writer.add_connection(raw_topic, IMU, typestore=TS)
        ref = writer.add_connection(reference_topic, reference_type, typestore=TS)
        mag = writer.add_connection("/mavros/imu/mag", "sensor_msgs/msg/MagneticField",
                                    typestore=TS)
        for t, kind, k in sorted(events):
            if kind == 0:
                conn, msg = raw, _imu(t, rec.gyro[k], rec.accel[k], None)
            elif kind == 1 and reference_type == IMU:
                conn, msg = ref, _imu(t, np.zeros(3), np.zeros(3), rec.reference_samples[k])
            elif kind == 1:
                conn, msg = ref, _pose(reference_type, t, rec.reference_samples[k])
            else:
                conn = mag
                msg = T["sensor_msgs/msg/MagneticField"](
                    header=_header(t), magnetic_field=T["geometry_msgs/msg/Vector3"](
                        *rec.mag[k]), magnetic_field_covariance=np.zeros(9))
            writer.write(conn, t, TS.serialize_cdr(msg, msg.__msgtype__))
    return path


@pytest.fixture(scope="module")
def mavros_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_user_bag(tmp_path_factory.mktemp("mavros") / "mavros_flight")


def test_mavros_bag_reads_like_the_log(mavros_bag: Path) -> None:
    log = load_file(LOG)
    rec = load_bag(mavros_bag, reference_topic="/mavros/imu/data")
    assert rec.kind == "estimate" and rec.reference_is_estimate
    assert rec.reference_name == "/mavros/imu/data (Imu)"
    for field in ("stamps", "stamps_ns", "gyro", "accel", "reference", "reference_stamps_ns",
                  "reference_samples", "mag", "mag_stamps_ns"):
        np.testing.assert_array_equal(getattr(rec, field), getattr(log, field), err_msg=field)
    assert any("IMU from /mavros/imu/data_raw" in w for w in rec.warnings)  # told, not silent
    explicit = load_bag(mavros_bag, imu_topic="mavros/imu/data_raw")  # leading / optional
    assert explicit.warnings == () and explicit.reference is None and explicit.kind == "imu"


def test_choosing_the_imu_topic(tmp_path: Path) -> None:
    bag = write_user_bag(tmp_path / "two", raw_topic="/drone/imu_a",
                         reference_topic="/drone/imu_b")
    with pytest.raises(BagError, match=r"several Imu topics \(/drone/imu_a, /drone/imu_b\): "
                                       r"choose one with --imu-topic"):
        load_bag(bag)
    assert len(load_bag(bag, imu_topic="/drone/imu_a")) == len(load_file(LOG))
    with pytest.raises(BagError, match="no topic /nope for the IMU"):
        load_bag(bag, imu_topic="/nope")
    with pytest.raises(BagError, match="the IMU topic /mavros/imu/mag is a "
                                       "sensor_msgs/msg/MagneticField, not a Imu"):
        load_bag(bag, imu_topic="/mavros/imu/mag")
    with pytest.raises(BagError, match="reference topic /drone/imu_a holds no orientation"):
        load_bag(bag, imu_topic="/drone/imu_b", reference_topic="/drone/imu_a")  # cov = -1


@pytest.mark.parametrize("msgtype", [
    "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/QuaternionStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped", "geometry_msgs/msg/TransformStamped",
    "nav_msgs/msg/Odometry"])
def test_any_orientation_topic_is_a_reference(tmp_path: Path, msgtype: str) -> None:
    bag = write_user_bag(tmp_path / "mocap", reference_type=msgtype,
                         reference_topic="/mocap/body")
    rec = load_bag(bag, reference_topic="/mocap/body")
    assert rec.kind == "truth" and not rec.reference_is_estimate  # motion capture: truth
    np.testing.assert_array_equal(rec.reference_samples, load_file(LOG).reference_samples)
    assert load_bag(bag).reference is None  # no default reference topic in this bag


def test_evaluate_on_the_mavros_bag_equals_the_log(mavros_bag: Path, tmp_path: Path) -> None:
    """Same samples → same lag, same scores; the lag is removed (Imu orientation: an
    estimate) and printed."""
    entries = {}
    for label, args in (("log", [LOG]), ("bag", [mavros_bag, "--reference-topic",
                                                  "/mavros/imu/data"])):
        result = subprocess.run([sys.executable, "-m", "attitude_estimator.evaluation.evaluate",
                                 *map(str, args), "--json", str(tmp_path / f"{label}.json")],
                                cwd=REPO, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        (entries[label],) = json.loads((tmp_path / f"{label}.json").read_text())[
            "trials"].values()
        assert "lag removed" in result.stdout
    log, bag = entries["log"], entries["bag"]
    assert bag["kind"] == "estimate" and log["kind"] == "px4"
    assert bag["reference_lag_removed_ms"] == bag["reference_lag_ms"] != 0.0
    for key in ("inclination_rmse_deg", "roll_rms_deg", "pitch_rms_deg", "reference_lag_ms",
                "reference_lag_removed_ms", "scored_samples"):
        assert bag[key] == log[key], key


def test_convert_a_mavros_bag_into_the_standard_topics(mavros_bag: Path, tmp_path: Path
                                                       ) -> None:
    out = tmp_path / "standard"
    result = subprocess.run([sys.executable, "-m", "attitude_estimator.data.convert",
                             str(mavros_bag), str(out), "--reference-topic", "/mavros/imu/data",
                             "--mag-topic", "/mavros/imu/mag"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "IMU from /mavros/imu/data_raw" in result.stderr  # the choice is reported
    back, log = load_bag(out), load_file(LOG)
    assert back.kind == "estimate"  # kept through the bag's metadata
    for field in ("stamps_ns", "gyro", "reference_samples", "mag", "mag_stamps_ns"):
        np.testing.assert_array_equal(getattr(back, field), getattr(log, field), err_msg=field)


def test_kind_survives_conversion(tmp_path: Path) -> None:
    """A motion-capture reference written to /ground_truth/attitude stays truth."""
    bag = write_user_bag(tmp_path / "mocap", reference_type="geometry_msgs/msg/PoseStamped",
                         reference_topic="/mocap/body")
    convert.convert(bag, tmp_path / "out", options=LoadOptions(reference_topic="/mocap/body"))
    assert load_bag(tmp_path / "out").kind == "truth"
    convert.convert(LOG, tmp_path / "px4")
    assert load_bag(tmp_path / "px4").kind == "px4"


def test_several_magnetometers_need_a_choice(tmp_path: Path) -> None:
    bag = tmp_path / "mags"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c = writer.add_connection("/imu/data_raw", IMU, typestore=TS)
        for name in ("/mag_a", "/mag_b"):
            writer.add_connection(name, "sensor_msgs/msg/MagneticField", typestore=TS)
        msg = _imu(1_000_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), None)
        writer.write(c, 1_000_000_000, TS.serialize_cdr(msg, msg.__msgtype__))
    with pytest.raises(BagError, match=r"several MagneticField topics.*--mag-topic"):
        load_bag(bag)
    rec = load_bag(bag, mag_topic="/mag_b")
    assert rec.mag.shape == (0, 3) and len(rec) == 1

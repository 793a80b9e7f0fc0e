"""A user's own bags: several Imu topics (MAVROS), a reference from any orientation topic
(Imu orientation, QuaternionStamped, PoseStamped, Odometry, ...), a MagneticField topic; in
the loader, evaluate and convert (ROS-free)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_main
from helpers.user_bags import IMU, LOG, TS, imu_record, write_user_bag
from rosbags.rosbag2 import StoragePlugin, Writer

from attitude_estimator.data import convert
from attitude_estimator.data.bags import BagError, load_bag
from attitude_estimator.data.loaders import LoadOptions, load_file
from attitude_estimator.evaluation import evaluate

REPO = Path(__file__).resolve().parents[1]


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


@pytest.mark.slow
def test_evaluate_on_the_mavros_bag_equals_the_log(mavros_bag: Path, tmp_path: Path) -> None:
    """Same samples → same lag, same scores; the lag is removed (Imu orientation: an
    estimate) and printed."""
    entries = {}
    for label, args in (("log", [LOG]), ("bag", [mavros_bag, "--reference-topic",
                                                  "/mavros/imu/data"])):
        result = run_main(evaluate.main, *args, "--json", tmp_path / f"{label}.json")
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
    result = run_main(convert.main, mavros_bag, out, "--reference-topic", "/mavros/imu/data",
                      "--mag-topic", "/mavros/imu/mag")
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
        msg = imu_record(1_000_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), None)
        writer.write(c, 1_000_000_000, TS.serialize_cdr(msg, msg.__msgtype__))
    with pytest.raises(BagError, match=r"several MagneticField topics.*--mag-topic"):
        load_bag(bag)
    rec = load_bag(bag, mag_topic="/mag_b")
    assert rec.mag.shape == (0, 3) and len(rec) == 1

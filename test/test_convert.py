"""Converters: BROAD .hdf5 and PX4 .ulg → rosbag2 MCAP bags readable by rosbags (ROS-free)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from conftest import DATASETS
from pyulog import ULog
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.estimator import estimate_batch
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data import convert
from attitude_estimator.data.bags import load_bag
from attitude_estimator.evaluation import metrics

DATA = DATASETS
if not DATA.is_dir():  # CI keeps a copy of shared/ beside the clone
    DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"
PX4_LOGS = ("sample_log_small", "sample_appended_multiple")
BROAD_TRIAL = DATA / "broad" / "09_undisturbed_fast_rotation_with_breaks_B.hdf5"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)



def read_all(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(bag_time_ns, message), ...]} read back with rosbags' AnyReader."""
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp_ns(msg: object) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "attitude_estimator.data.convert", *args],
        capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize("log", PX4_LOGS)
def test_px4_bag_messages_stamps_and_frames(tmp_path: Path, log: str) -> None:
    src = DATA / "px4" / f"{log}.ulg"
    bag = tmp_path / log
    result = run_cli("px4", str(src), str(bag))
    assert result.returncode == 0, result.stderr
    meta = (bag / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta and "version: 9" in meta
    assert "reliability: reliable" in meta

    ulog = ULog(str(src), ["sensor_combined", "vehicle_attitude"])
    sc = ulog.get_dataset("sensor_combined").data
    va = ulog.get_dataset("vehicle_attitude").data
    msgs = read_all(bag)
    imu = msgs["/imu/data_raw"]
    assert len(imu) == len(np.unique(sc["timestamp"]))
    assert [stamp_ns(m) for _, m in imu] == [int(t) * 1000 for t in np.unique(sc["timestamp"])]
    assert all(t == stamp_ns(m) for t, m in imu)  # bag time = header stamp
    first = imu[0][1]
    assert first.header.frame_id == "imu_link"
    assert first.orientation_covariance[0] == -1.0
    assert first.angular_velocity_covariance[0] == pytest.approx(0.015**2, rel=1e-6)
    assert first.linear_acceleration_covariance[8] == pytest.approx(0.35**2, rel=1e-6)
    # FRD -> FLU: x kept, y and z negated
    i = int(np.searchsorted(sc["timestamp"], first.header.stamp.sec * 1_000_000
                            + first.header.stamp.nanosec // 1000))
    assert first.angular_velocity.x == pytest.approx(sc["gyro_rad[0]"][i])
    assert first.angular_velocity.y == pytest.approx(-sc["gyro_rad[1]"][i])
    assert first.linear_acceleration.z == pytest.approx(-sc["accelerometer_m_s2[2]"][i])

    ref = msgs["/ground_truth/attitude"]
    assert len(ref) == len(np.unique(va["timestamp"]))
    assert all(t == stamp_ns(m) for t, m in ref)
    assert ref[0][1].header.frame_id == "world"


def _matrix(q_wxyz: np.ndarray) -> np.ndarray:
    return quat.to_matrix(np.asarray(q_wxyz, dtype=float))


def test_px4_reference_rotation_equals_frame_change_by_matrices(tmp_path: Path) -> None:
    """R_ENU←FLU = M_ENU←NED · R_NED←FRD · M_FRD←FLU, built independently with matrices."""
    src = DATA / "px4" / "sample_appended_multiple.ulg"
    samples = convert.read_px4(src)
    va = ULog(str(src), ["vehicle_attitude"]).get_dataset("vehicle_attitude").data
    q_ned = np.column_stack([va[f"q[{i}]"] for i in range(4)])
    enu_from_ned = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
    frd_from_flu = np.diag([1.0, -1.0, -1.0])
    for k in (0, len(q_ned) // 2, len(q_ned) - 1):
        expected = enu_from_ned @ _matrix(q_ned[k]) @ frd_from_flu
        np.testing.assert_allclose(_matrix(samples.reference[k]), expected, atol=1e-6)


def test_px4_at_rest_gravity_up_and_reference_matches_estimator(tmp_path: Path) -> None:
    bag = tmp_path / "small"
    convert.convert("px4", DATA / "px4" / "sample_log_small.ulg", bag)
    rec = load_bag(bag)
    mean_accel = rec.accel.mean(axis=0)
    assert 9.0 < mean_accel[2] < 10.5  # specific force +g on z (up) in FLU
    assert np.hypot(mean_accel[0], mean_accel[1]) < 0.5
    result = estimate_batch(rec.stamps, rec.gyro, rec.accel, EstimatorParameters())
    d_roll, d_pitch = metrics.roll_pitch_difference(result.quaternions, rec.reference)
    settled = slice(len(rec) // 5, None)
    assert np.degrees(metrics.rms(d_roll[settled])) < 0.5
    assert np.degrees(metrics.rms(d_pitch[settled])) < 0.5


def test_broad_clip_topics_stamps_and_values(tmp_path: Path) -> None:
    bag = tmp_path / "clip"
    counts = convert.convert("broad", BROAD_TRIAL, bag, start=20.0, duration=5.0)
    with h5py.File(BROAD_TRIAL, "r") as f:
        rate = float(f.attrs["sampling_rate"])
        first = int(np.ceil(20.0 * rate - 1e-9))
        n = counts["/imu/data_raw"]
        gyro = f["imu_gyr"][first:first + n]
        accel = f["imu_acc"][first:first + n]
        ref = f["opt_quat"][first:first + n]
        movement = f["movement"][first:first + n].astype(bool)
    assert abs(n - 5.0 * rate) <= 1
    msgs = read_all(bag)
    imu = msgs["/imu/data_raw"]
    stamps = np.array([stamp_ns(m) for _, m in imu])
    expected = [round((1.0 + (first + k) / rate) * 1e9) for k in range(n)]
    np.testing.assert_array_equal(stamps, expected)
    assert all(t == stamp_ns(m) for t, m in imu)
    np.testing.assert_allclose([(m.angular_velocity.x, m.angular_velocity.y,
                                 m.angular_velocity.z) for _, m in imu], gyro)
    np.testing.assert_allclose([m.linear_acceleration.z for _, m in imu], accel[:, 2])
    assert imu[0][1].orientation_covariance[0] == -1.0
    assert imu[0][1].angular_velocity_covariance[4] == convert.BROAD_GYRO_VARIANCE
    finite = np.all(np.isfinite(ref), axis=1)
    gt = msgs["/ground_truth/attitude"]
    assert len(gt) == finite.sum()
    assert {stamp_ns(m) for _, m in gt} <= set(stamps.tolist())
    q0 = gt[0][1].quaternion
    np.testing.assert_allclose((q0.w, q0.x, q0.y, q0.z), ref[finite][0])
    mov = msgs["/ground_truth/movement"]
    assert [t for t, _ in mov] == stamps.tolist()
    assert [m.data for _, m in mov] == movement.tolist()


def test_topic_rows_merges_sorts_dedupes_and_picks_fullest_instance() -> None:
    """Real-log robustness: repeated subscriptions, non-monotonic / duplicate / zero stamps."""
    def data(name: str, multi_id: int, t: list[int]) -> SimpleNamespace:
        return SimpleNamespace(name=name, multi_id=multi_id,
                               data={"timestamp": np.array(t, dtype=np.uint64),
                                     "v": np.array(t, dtype=float) * 2})

    ulog = SimpleNamespace(data_list=[
        data("sensor_combined", 0, [30, 10, 20, 20]),
        data("sensor_combined", 1, [1, 2]),
        data("sensor_combined", 0, [0, 50, 40]),  # appended / re-subscribed part
        data("vehicle_attitude", 0, [5]),
    ])
    rows = convert._topic_rows(ulog, "sensor_combined")
    assert rows["timestamp"].tolist() == [10, 20, 30, 40, 50]
    assert rows["v"].tolist() == [20.0, 40.0, 60.0, 80.0, 100.0]
    assert convert._topic_rows(ulog, "vehicle_imu") is None


def test_cli_errors_are_one_line_without_traceback(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.ulg"
    garbage.write_bytes(b"\x00not a log at all" * 100)
    bad_h5 = tmp_path / "garbage.hdf5"
    bad_h5.write_bytes(b"nope" * 100)
    existing = tmp_path / "exists"
    existing.mkdir()
    cases = [
        ("px4", str(tmp_path / "missing.ulg"), str(tmp_path / "o1")),
        ("px4", str(garbage), str(tmp_path / "o2")),
        ("broad", str(bad_h5), str(tmp_path / "o3")),
        ("broad", str(BROAD_TRIAL), str(existing)),
        ("broad", str(BROAD_TRIAL), str(tmp_path / "o4"), "--start", "9999"),
    ]
    for args in cases:
        result = run_cli(*args)
        assert result.returncode == 1, args
        assert "Traceback" not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert result.stderr.startswith("convert: error:")
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 5))  # no partial bags


def test_truncated_ulog_converts_what_it_can_or_fails_cleanly(tmp_path: Path) -> None:
    src = (DATA / "px4" / "sample_appended_multiple.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(src[: len(src) // 2])
    result = run_cli("px4", str(cut), str(tmp_path / "cut"))
    assert "Traceback" not in result.stderr
    if result.returncode == 0:
        assert 0 < len(load_bag(tmp_path / "cut")) < 2373
    else:
        assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1


BAGS = Path(__file__).resolve().parents[1] / "bags"
BUNDLED = {  # bag -> the converter call recorded in bags/README.md
    "px4_sample_log_small": ("px4", DATA / "px4" / "sample_log_small.ulg", None, None),
    "px4_sample_appended_multiple": ("px4", DATA / "px4" / "sample_appended_multiple.ulg",
                                     None, None),
    "broad_09_breaks_clip": ("broad", BROAD_TRIAL, 20.0, 60.0),
}


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_bag_is_what_the_converter_makes(tmp_path: Path, name: str) -> None:
    source, src, start, duration = BUNDLED[name]
    fresh = tmp_path / name
    convert.convert(source, src, fresh, start, duration)
    with AnyReader([BAGS / name]) as a, AnyReader([fresh]) as b:
        old = [(c.topic, t, bytes(raw)) for c, t, raw in a.messages()]
        new = [(c.topic, t, bytes(raw)) for c, t, raw in b.messages()]
    assert old == new


@pytest.mark.parametrize("bag", sorted(p.name for p in BAGS.iterdir() if p.is_dir()))
def test_bundled_bags_pass_the_official_mcap_reader(bag: str) -> None:
    """What rosbag2's MCAP plugin checks: profile, encodings, QoS metadata, CRCs, counts."""
    import yaml
    from mcap.reader import make_reader

    meta = yaml.safe_load((BAGS / bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    (relative,) = meta["relative_file_paths"]
    with (BAGS / bag / relative).open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        per_topic: dict[str, int] = {}
        for _, channel, message in reader.iter_messages():
            per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
            assert message.log_time == message.publish_time
    assert summary.statistics.message_count == meta["message_count"] == sum(per_topic.values())
    assert summary.statistics.message_start_time == meta["starting_time"]["nanoseconds_since_epoch"]
    expected = {t["topic_metadata"]["name"]: t["message_count"]
                for t in meta["topics_with_message_count"]}
    assert per_topic == expected
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert summary.schemas[channel.schema_id].encoding == "ros2msg"
        (qos,) = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert qos["reliability"] == "reliable" and qos["history"] == "keep_last"
    assert sum((BAGS / bag).joinpath(p).stat().st_size for p in meta["relative_file_paths"]) \
        < 10_000_000


def _fake_ulog(topics: dict[str, list[tuple[int, dict]]]) -> type:
    """A stand-in for pyulog.ULog exposing what read_px4 uses: data_list, initial_parameters."""
    entries = [
        SimpleNamespace(name=name, multi_id=mid, data={k: np.asarray(v) for k, v in d.items()})
        for name, parts in topics.items() for mid, d in parts
    ]

    class FakeULog:
        def __init__(self, path: str, names: list[str]) -> None:
            self.data_list = [e for e in entries if e.name in names]
            self.initial_parameters = {"EKF2_GYR_NOISE": 0.02}

    return FakeULog


def test_read_px4_drops_invalid_rows_and_uses_timestamp_sample(monkeypatch: pytest.MonkeyPatch,
                                                               tmp_path: Path) -> None:
    import pyulog

    t = [3000, 1000, 2000, 2000, 0, 4000, 5000]  # unsorted, duplicate, zero
    n = len(t)
    sensor = {"timestamp": t, "accelerometer_timestamp_relative": [0, 0, 0, 0, 0, 0x7FFFFFFF, 0]}
    for i in range(3):
        sensor[f"gyro_rad[{i}]"] = [0.1 * (i + 1)] * n
        sensor[f"accelerometer_m_s2[{i}]"] = [0.0, 0.0, -9.8][i:i + 1] * n
    sensor["gyro_rad[0]"] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, np.nan]  # last row non-finite
    level = {"timestamp": [1500, 2500], "timestamp_sample": [1000, 0],
             "q[0]": [1.0, 1.0], "q[1]": [0.0, 0.0], "q[2]": [0.0, 0.0], "q[3]": [0.0, 0.0]}
    other_instance = {k: v[:1] for k, v in sensor.items()}  # multi_id 1: fewer samples
    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({
        "sensor_combined": [(0, sensor), (1, other_instance)],
        "vehicle_attitude": [(0, level)],
    }))
    samples = convert.read_px4(tmp_path / "fake.ulg")
    assert samples.imu_ns.tolist() == [1_000_000, 2_000_000, 3_000_000]  # sorted, deduped, valid
    np.testing.assert_allclose(samples.gyro[0], [0.1, -0.2, -0.3])  # FRD -> FLU
    np.testing.assert_allclose(samples.accel[0], [0.0, 0.0, 9.8])
    assert samples.gyro_variance == pytest.approx(0.02**2)
    assert samples.reference_ns.tolist() == [1_000_000, 2_500_000]  # timestamp_sample if set
    # PX4 level (identity NED<-FRD) is level in ENU/FLU too: z stays up, heading 90° apart
    np.testing.assert_allclose(quat.rotate(samples.reference[0], [0.0, 0.0, 1.0]), [0, 0, 1],
                               atol=1e-12)

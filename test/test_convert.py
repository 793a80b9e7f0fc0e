"""The converter: any registry format (BROAD .hdf5, PX4 .ulg, a bag) → rosbag2 MCAP bags
readable by rosbags (ROS-free); the bundled bags are exactly what bags/README.md's commands
make."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers.cli import run_main
from helpers.paths import DATASETS
from pyulog import ULog
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data import broad, convert
from attitude_estimator.data.bags import load_bag
from attitude_estimator.data.ros_convention import stamp_to_nanoseconds
from attitude_estimator.evaluation import metrics

DATA = DATASETS
PX4_LOGS = ("sample_log_small", "sample_appended_multiple")
BROAD_TRIAL = DATA / "broad" / "09_undisturbed_fast_rotation_with_breaks_B.hdf5"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / "bags"


def read_all(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(bag_time_ns, message), ...]} read back with rosbags' AnyReader."""
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp_ns(msg: object) -> int:
    return stamp_to_nanoseconds(msg.header.stamp.sec, msg.header.stamp.nanosec)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``python -m attitude_estimator.data.convert ARGS`` in-process (``main(argv)``)."""
    return run_main(convert.main, *args)


def run_process(*args: str) -> subprocess.CompletedProcess:
    """The same as its own process (the command's smoke test)."""
    return subprocess.run(
        [sys.executable, "-m", "attitude_estimator.data.convert", *args],
        capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize("log", PX4_LOGS)
def test_px4_bag_messages_stamps_and_frames(tmp_path: Path, log: str) -> None:
    src = DATA / "px4" / f"{log}.ulg"
    bag = tmp_path / log
    # the first log through a real process (`python -m`), the second in-process
    result = (run_process if log == PX4_LOGS[0] else run_cli)(str(src), str(bag))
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


def test_px4_at_rest_gravity_up_and_reference_matches_estimator(tmp_path: Path) -> None:
    bag = tmp_path / "small"
    convert.convert(DATA / "px4" / "sample_log_small.ulg", bag)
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
    counts = convert.convert(BROAD_TRIAL, bag, start=20.0, duration=5.0)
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
    assert imu[0][1].angular_velocity_covariance[4] == broad.GYRO_VARIANCE
    assert imu[0][1].linear_acceleration_covariance[8] == broad.ACCEL_VARIANCE
    assert imu[0][1].angular_velocity_covariance[1] == 0.0
    finite = np.all(np.isfinite(ref), axis=1)
    gt = msgs["/ground_truth/attitude"]
    assert len(gt) == finite.sum()
    assert {stamp_ns(m) for _, m in gt} <= set(stamps.tolist())
    q0 = gt[0][1].quaternion
    np.testing.assert_allclose((q0.w, q0.x, q0.y, q0.z), ref[finite][0])
    mov = msgs["/ground_truth/movement"]
    assert [t for t, _ in mov] == stamps.tolist()
    assert [m.data for _, m in mov] == movement.tolist()


@pytest.mark.parametrize("log", PX4_LOGS)
def test_px4_magnetometer_topic(tmp_path: Path, log: str) -> None:
    """/imu/mag: the log's magnetometer in tesla, FLU, at its own stamps, frame imu_link."""
    from attitude_estimator.data.px4 import load_px4

    rec = load_px4(DATA / "px4" / f"{log}.ulg")
    convert.convert(DATA / "px4" / f"{log}.ulg", tmp_path / log)
    mag = read_all(tmp_path / log)["/imu/mag"]
    assert len(mag) == len(rec.mag) > 100
    assert [stamp_ns(m) for _, m in mag] == rec.mag_stamps_ns.tolist()
    assert all(t == stamp_ns(m) for t, m in mag)
    first = mag[0][1]
    assert first.header.frame_id == "imu_link" and list(first.magnetic_field_covariance) == [0] * 9
    field = first.magnetic_field
    np.testing.assert_array_equal((field.x, field.y, field.z), rec.mag[0])


def test_broad_magnetometer_per_sample_in_tesla(tmp_path: Path) -> None:
    convert.convert(BROAD_TRIAL, tmp_path / "clip", start=20.0, duration=1.0)
    msgs = read_all(tmp_path / "clip")
    imu, mag = msgs["/imu/data_raw"], msgs["/imu/mag"]
    assert [stamp_ns(m) for _, m in mag] == [stamp_ns(m) for _, m in imu]  # with the IMU
    with h5py.File(BROAD_TRIAL, "r") as f:
        first = int(np.ceil(20.0 * float(f.attrs["sampling_rate"]) - 1e-9))
        micro = f["imu_mag"][first]
    field = mag[0][1].magnetic_field
    np.testing.assert_allclose((field.x, field.y, field.z), micro * 1e-6, rtol=1e-15)


def test_cli_errors_are_one_line_without_traceback(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.ulg"
    garbage.write_bytes(b"\x00not a log at all" * 100)
    bad_h5 = tmp_path / "garbage.hdf5"
    bad_h5.write_bytes(b"nope" * 100)
    existing = tmp_path / "exists"
    existing.mkdir()
    notes = tmp_path / "notes.txt"
    notes.write_text("not a recording")
    cases = [
        ((str(tmp_path / "missing.ulg"), str(tmp_path / "o1")), "no such file"),
        ((str(garbage), str(tmp_path / "o2")), "not a readable PX4 ULog"),
        ((str(bad_h5), str(tmp_path / "o3")), "cannot read as HDF5"),
        ((str(BROAD_TRIAL), str(existing)), "exists already"),
        ((str(BROAD_TRIAL), str(tmp_path / "o4"), "--start", "9999"), "no IMU sample inside"),
        ((str(notes), str(tmp_path / "o5")), "not a BROAD .hdf5 trial or rosbag2 bag"),
        ((str(BROAD_TRIAL), str(tmp_path / "nodir" / "o6")), "no such folder"),
    ]
    for args, words in cases:
        result = run_cli(*args)
        assert result.returncode == 1, args
        assert "Traceback" not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert result.stderr.startswith("convert: error:") and words in result.stderr
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 6))  # no partial bags
    assert not (tmp_path / "nodir").exists()  # nothing created silently


def test_truncated_ulog_converts_what_it_can_with_a_warning(tmp_path: Path) -> None:
    src = (DATA / "px4" / "sample_appended_multiple.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(src[: len(src) // 2])
    result = run_cli(str(cut), str(tmp_path / "cut"))
    assert result.returncode == 0 and "Traceback" not in result.stderr
    n = len(load_bag(tmp_path / "cut"))
    assert 0 < n < 2373
    assert result.stderr.startswith("convert: warning:") and f"read {n} IMU samples" in \
        result.stderr and len(result.stderr.strip().splitlines()) == 1
    cut.write_bytes(src[:3000])  # not even one sample: an error
    result = run_cli(str(cut), str(tmp_path / "cut2"))
    assert result.returncode == 1 and "truncated" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def readme_commands() -> dict[str, list[str]]:
    """bag name → converter arguments, from the commands in bags/README.md (``$D`` = DATA)."""
    prefix = "python -m attitude_estimator.data.convert "
    commands = {}
    for line in (BAGS / "README.md").read_text().splitlines():
        if line.startswith(prefix):
            args = shlex.split(line[len(prefix):].replace("$D", str(DATA)))
            commands[Path(args[1]).name] = args
    return commands


def bag_contents(bag: Path) -> tuple[list, list]:
    """(connections: topic, type, offered QoS, count; messages: topic, bag time, raw CDR)."""
    with AnyReader([bag]) as reader:
        connections = [(c.topic, c.msgtype, c.ext.offered_qos_profiles, c.msgcount)
                       for c in reader.connections]
        messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    return connections, messages


BUNDLED = sorted(p.name for p in BAGS.iterdir() if p.is_dir())


def test_readme_has_a_command_for_every_bundled_bag() -> None:
    assert sorted(readme_commands()) == BUNDLED


@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_bag_is_what_the_readme_command_makes(tmp_path: Path, name: str) -> None:
    args = readme_commands()[name]
    assert Path(args[1]) == Path("bags") / name
    args[1] = str(tmp_path / name)
    assert convert.main(args) == 0
    old, new = bag_contents(BAGS / name), bag_contents(tmp_path / name)
    assert old[0] == new[0]  # topics, types, QoS, counts
    assert len(old[1]) == len(new[1]) and old[1] == new[1]  # message for message


@pytest.mark.slow
@pytest.mark.parametrize("name", ["broad_09_breaks_clip", "px4_sample_appended_multiple"])
def test_bag_converted_again_is_the_same_bag(tmp_path: Path, name: str) -> None:
    """A bag read through the registry and written again loses nothing (stamps, covariances,
    reference at its own stamps, movement)."""
    convert.convert(BAGS / name, tmp_path / name)
    assert bag_contents(BAGS / name) == bag_contents(tmp_path / name)


def test_bag_clip_keeps_its_stamps(tmp_path: Path) -> None:
    source = load_bag(BAGS / "px4_sample_appended_multiple")
    counts = convert.convert(BAGS / "px4_sample_appended_multiple", tmp_path / "clip",
                             start=2.0, duration=1.5)
    clip = load_bag(tmp_path / "clip")
    lo = source.stamps_ns[0] + 2_000_000_000
    inside = (source.stamps_ns >= lo) & (source.stamps_ns < lo + 1_500_000_000)
    np.testing.assert_array_equal(clip.stamps_ns, source.stamps_ns[inside])
    np.testing.assert_array_equal(clip.gyro, source.gyro[inside])
    ref_inside = ((source.reference_stamps_ns >= lo)
                  & (source.reference_stamps_ns < lo + 1_500_000_000))
    np.testing.assert_array_equal(clip.reference_samples, source.reference_samples[ref_inside])
    mag_inside = (source.mag_stamps_ns >= lo) & (source.mag_stamps_ns < lo + 1_500_000_000)
    np.testing.assert_array_equal(clip.mag, source.mag[mag_inside])
    assert counts == {"/imu/data_raw": inside.sum(), "/ground_truth/attitude": ref_inside.sum(),
                      "/imu/mag": mag_inside.sum()}


@pytest.mark.slow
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



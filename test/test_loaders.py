"""The loader registry (data.loaders): BROAD .hdf5 trials, bags and PX4 logs through one
load, folders of them, and its errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers.paths import DATASETS

from attitude_estimator.data import loaders
from attitude_estimator.data.recording import LoadError

BROAD = DATASETS / "broad"
TRIAL = BROAD / "02_undisturbed_slow_rotation_B.hdf5"
PX4_LOG = DATASETS / "px4" / "sample_log_small.ulg"
BAGS = Path(__file__).resolve().parents[1] / "bags"
RATE = 285.7142857142857


def write_trial(path: Path, n: int = 20, drop: str | None = None) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    data = {
        "imu_gyr": rng.normal(size=(n, 3)),
        "imu_acc": rng.normal(size=(n, 3)) + np.array([0.0, 0.0, 9.81]),
        "opt_quat": np.tile([1.0, 0, 0, 0], (n, 1)),
        "movement": np.arange(n) >= n // 2,
    }
    data["opt_quat"][:3] = np.nan
    with h5py.File(path, "w") as f:
        for name, value in data.items():
            if name != drop:
                f[name] = value
        f.attrs["sampling_rate"] = 200.0
    return data


def test_synthetic_trial_is_read_exactly(tmp_path: Path) -> None:
    data = write_trial(tmp_path / "05_my_trial.hdf5")
    (rec,) = loaders.load(tmp_path / "05_my_trial.hdf5")
    assert rec.name == "05_my_trial" and rec.kind == "broad" and rec.rate_hz == 200.0
    np.testing.assert_array_equal(rec.stamps, np.arange(20) / 200.0)
    np.testing.assert_array_equal(rec.gyro, data["imu_gyr"])
    np.testing.assert_array_equal(rec.accel, data["imu_acc"])
    np.testing.assert_array_equal(rec.reference, data["opt_quat"])  # NaN rows kept
    assert rec.movement.dtype == bool
    np.testing.assert_array_equal(rec.movement, data["movement"])
    assert rec.stamps_ns is None and rec.reference_stamps_ns is None  # float times only
    np.testing.assert_array_equal(rec.gyro_variance, [3e-6] * 3)  # the BROAD IMU's
    np.testing.assert_array_equal(rec.accel_variance, [3e-3] * 3)


def test_real_broad_trial() -> None:
    (rec,) = loaders.load(TRIAL)
    assert rec.name == TRIAL.stem and rec.kind == "broad"
    assert rec.rate_hz == pytest.approx(RATE)
    assert len(rec) == 53240 and rec.reference.shape == (53240, 4)
    assert rec.stamps[1] == pytest.approx(1 / RATE) and rec.stamps[0] == 0.0
    assert np.isnan(rec.reference).any() and 0 < rec.movement.sum() < len(rec)
    # at rest at the start the accelerometer reads ≈ g
    assert np.linalg.norm(rec.accel[:100].mean(axis=0)) == pytest.approx(9.81, abs=0.3)


def test_folder_loads_all_trials_sorted() -> None:
    recs = loaders.load(BROAD)
    names = [r.name for r in recs]
    assert len(recs) == 12 and names == sorted(names)
    assert all(r.kind == "broad" for r in recs)


def test_folder_mixes_bags_trials_and_logs(tmp_path: Path) -> None:
    from attitude_estimator.data import convert

    write_trial(tmp_path / "a_trial.hdf5")
    convert.convert(TRIAL, tmp_path / "b_bag", start=40.0, duration=2.0)
    shutil.copy(PX4_LOG, tmp_path / "c_log.ulg")
    (tmp_path / "notes.txt").write_text("ignored")
    recs = loaders.load(tmp_path)
    assert [(r.name, r.kind) for r in recs] == [
        ("a_trial", "broad"), ("b_bag", "broad"), ("c_log", "px4")]
    bag = recs[1]
    assert bag.kind == "broad" and 560 <= len(bag) <= 580
    (direct,) = loaders.load(tmp_path / "b_bag")
    np.testing.assert_array_equal(direct.gyro, bag.gyro)
    # the bag holds the same samples as the trial (clip from 40 s)
    (trial,) = loaders.load(TRIAL)
    first = round(40.0 * RATE)
    k = int(np.argmin(np.abs(np.linalg.norm(trial.gyro[first - 5:first + 5] - bag.gyro[0],
                                            axis=1)))) + first - 5
    np.testing.assert_allclose(bag.gyro, trial.gyro[k:k + len(bag)], atol=1e-6)


def test_bag_errors_become_dataset_errors(tmp_path: Path) -> None:
    bag = tmp_path / "broken_bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("not: a rosbag2 metadata file\n")
    with pytest.raises(LoadError) as info:
        loaders.load(bag)
    assert "broken_bag" in str(info.value) and "\n" not in str(info.value)
    (tmp_path / "x.mcap").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(LoadError) as info:
        loaders.load(tmp_path / "x.mcap")
    assert "x.mcap" in str(info.value) and "\n" not in str(info.value)


def test_missing_path() -> None:
    with pytest.raises(LoadError, match="no such file"):
        loaders.load("/nonexistent/trial.hdf5")


def test_corrupt_file(tmp_path: Path) -> None:
    path = tmp_path / "garbage.hdf5"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(LoadError) as info:
        loaders.load(path)
    assert "garbage.hdf5" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("drop", ["imu_gyr", "opt_quat", "movement"])
def test_missing_dataset_is_named(tmp_path: Path, drop: str) -> None:
    write_trial(tmp_path / "t.hdf5", drop=drop)
    with pytest.raises(LoadError, match=drop):
        loaders.load(tmp_path / "t.hdf5")


def test_inconsistent_lengths(tmp_path: Path) -> None:
    path = tmp_path / "t.hdf5"
    write_trial(path)
    with h5py.File(path, "a") as f:
        del f["movement"]
        f["movement"] = np.zeros(5, dtype=bool)
    with pytest.raises(LoadError, match="movement"):
        loaders.load(path)


def test_empty_folder_and_unknown_file(tmp_path: Path) -> None:
    with pytest.raises(LoadError, match=r"holds no BROAD \.hdf5 trial, rosbag2 bag, PX4"):
        loaders.load(tmp_path)
    (tmp_path / "x.csv").write_text("1,2\n")
    with pytest.raises(LoadError, match=r"x\.csv: not a BROAD \.hdf5 trial or rosbag2 bag or"):
        loaders.load(tmp_path / "x.csv")


@pytest.mark.parametrize(("path", "name"), [
    (TRIAL, "broad"), (BAGS / "px4_sample_log_small", "rosbag2"),
    (BAGS / "px4_sample_log_small" / "px4_sample_log_small.mcap", "rosbag2"),
    (PX4_LOG, "px4"), (BAGS, None), (BAGS / "README.md", None)])
def test_registry_tells_the_format_by_file_kind(path: Path, name: str | None) -> None:
    found = loaders.format_of(path)
    assert (found and found.name) == name


def test_missing_format_library_is_a_load_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "pyulog", None)  # import pyulog now raises ImportError
    with pytest.raises(LoadError, match=r"sample_log_small\.ulg: cannot read a PX4 \.ulg log"):
        loaders.load(PX4_LOG)


def test_broad_magnetometer_in_tesla_with_the_imu(tmp_path: Path) -> None:
    (rec,) = loaders.load(TRIAL)
    with h5py.File(TRIAL, "r") as f:
        np.testing.assert_array_equal(rec.mag, np.asarray(f["imu_mag"]) * 1e-6)
    assert rec.mag_stamps_ns is None  # sampled with the IMU
    write_trial(tmp_path / "no_mag.hdf5")  # the magnetometer is optional
    assert loaders.load(tmp_path / "no_mag.hdf5")[0].mag is None


def test_decimate_keeps_every_kth_sample_and_what_belongs_to_it() -> None:
    (rec,) = loaders.load(TRIAL)
    third = rec.decimate(3)
    for field in ("stamps", "gyro", "accel", "reference", "movement", "mag"):
        np.testing.assert_array_equal(getattr(third, field), getattr(rec, field)[::3])
    assert third.rate_hz == pytest.approx(RATE / 3) and len(third) == -(-len(rec) // 3)
    assert rec.decimate(1) is rec
    with pytest.raises(ValueError):
        rec.decimate(0)
    log = loaders.load_file(PX4_LOG).decimate(2)  # streams at their own stamps stay whole
    full = loaders.load_file(PX4_LOG)
    np.testing.assert_array_equal(log.stamps_ns, full.stamps_ns[::2])
    np.testing.assert_array_equal(log.reference, full.reference[::2])
    np.testing.assert_array_equal(log.reference_samples, full.reference_samples)
    np.testing.assert_array_equal(log.mag_stamps_ns, full.mag_stamps_ns)


def test_options_choose_the_topics_of_bags_only(tmp_path: Path) -> None:
    bag = BAGS / "px4_sample_log_small"
    calls = []
    options = loaders.LoadOptions(reference_topic="/imu/data_raw",
                                  progress=lambda done, total: calls.append((done, total)))
    with pytest.raises(LoadError, match="reference topic /imu/data_raw holds no orientation"):
        loaders.load_file(bag, options)
    from attitude_estimator.data.bags import message_counts

    counts = message_counts(bag)  # the IMU is also the (chosen) reference topic: read once
    assert calls and calls[-1][1] == counts["/imu/data_raw"] + counts["/imu/mag"]
    assert sum(done for done, _ in calls) == calls[-1][1]  # every message counted once
    plain = loaders.load_file(TRIAL, options)  # not a bag: options do not apply
    assert plain.kind == "broad"


def test_expand_lists_a_folder_and_keeps_a_file() -> None:
    assert loaders.expand(TRIAL) == [TRIAL]
    members = loaders.expand(BAGS)
    assert [m.name for m in members] == sorted(p.name for p in BAGS.iterdir() if p.is_dir())
    assert loaders.expand(BAGS / "px4_sample_log_small") == [BAGS / "px4_sample_log_small"]

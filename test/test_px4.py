"""data.px4: PX4 ULog → Recording (frames, stamps, robustness to real logs), and that a log
read directly gives what its converted bag gives."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.cli import run_main
from helpers.paths import DATASETS
from pyulog import ULog

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data import convert, px4
from attitude_estimator.data.bags import load_bag
from attitude_estimator.data.px4 import load_px4
from attitude_estimator.data.recording import LoadError
from attitude_estimator.evaluation import evaluate

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / "bags"
LOGS = DATASETS / "px4"


def _matrix(q_wxyz: np.ndarray) -> np.ndarray:
    return quat.to_matrix(np.asarray(q_wxyz, dtype=float))


def test_reference_rotation_equals_frame_change_by_matrices() -> None:
    """R_ENU←FLU = M_ENU←NED · R_NED←FRD · M_FRD←FLU, built independently with matrices."""
    src = LOGS / "sample_appended_multiple.ulg"
    rec = load_px4(src)
    va = ULog(str(src), ["vehicle_attitude"]).get_dataset("vehicle_attitude").data
    q_ned = np.column_stack([va[f"q[{i}]"] for i in range(4)])
    enu_from_ned = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
    frd_from_flu = np.diag([1.0, -1.0, -1.0])
    assert len(rec.reference_samples) == len(q_ned)
    for k in (0, len(q_ned) // 2, len(q_ned) - 1):
        expected = enu_from_ned @ _matrix(q_ned[k]) @ frd_from_flu
        np.testing.assert_allclose(_matrix(rec.reference_samples[k]), expected, atol=1e-6)


@pytest.mark.parametrize("name", ["sample_log_small", "sample_appended_multiple"])
def test_log_read_directly_equals_its_converted_bag(name: str) -> None:
    """What evaluate gets from the .ulg is bit for bit what it gets from the bundled bag:
    the same stamps, samples, reference interpolated to the IMU stamps, rate and noise."""
    log, bag = load_px4(LOGS / f"{name}.ulg"), load_bag(BAGS / f"px4_{name}")
    assert log.kind == bag.kind == "px4" and log.movement is None and bag.movement is None
    for field in ("stamps", "stamps_ns", "gyro", "accel", "reference", "reference_stamps_ns",
                  "reference_samples", "gyro_variance", "accel_variance", "mag",
                  "mag_stamps_ns"):
        np.testing.assert_array_equal(getattr(log, field), getattr(bag, field), err_msg=field)
    assert log.rate_hz == bag.rate_hz and log.frame_id == bag.frame_id
    assert np.isfinite(log.reference).all(axis=1).mean() > 0.95


def test_evaluate_reads_a_ulg_like_its_bag(tmp_path: Path) -> None:
    scores = {}
    for label, path in (("log", LOGS / "sample_log_small.ulg"),
                        ("bag", BAGS / "px4_sample_log_small")):
        result = run_main(evaluate.main, path, "--json", tmp_path / f"{label}.json")
        assert result.returncode == 0, result.stderr
        (entry,) = json.loads((tmp_path / f"{label}.json").read_text())["trials"].values()
        scores[label] = {k: v for k, v in entry.items() if k not in ("source", "reference")}
    assert scores["log"]["kind"] == "px4" and scores["log"]["roll_rms_deg"] > 0
    assert scores["log"] == scores["bag"]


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
    rows = px4.topic_rows(ulog, "sensor_combined")
    assert rows["timestamp"].tolist() == [10, 20, 30, 40, 50]
    assert rows["v"].tolist() == [20.0, 40.0, 60.0, 80.0, 100.0]
    assert px4.topic_rows(ulog, "vehicle_imu") is None


def _fake_ulog(topics: dict[str, list[tuple[int, dict]]]) -> type:
    """A stand-in for pyulog.ULog exposing what load_px4 uses: data_list, initial_parameters."""
    entries = [
        SimpleNamespace(name=name, multi_id=mid, data={k: np.asarray(v) for k, v in d.items()})
        for name, parts in topics.items() for mid, d in parts
    ]

    class FakeULog:
        file_corruption = False

        def __init__(self, log_file: object, names: list[str]) -> None:
            self.data_list = [e for e in entries if e.name in names]
            self.initial_parameters = {"EKF2_GYR_NOISE": 0.02}

    return FakeULog


def _fake_file(tmp_path: Path) -> Path:
    """An (empty) file for load_px4 to open; the fake ULog does not read it."""
    path = tmp_path / "fake.ulg"
    path.write_bytes(b"")
    return path


def _sensor(t: list[int]) -> dict[str, list]:
    n = len(t)
    sensor = {"timestamp": t, "accelerometer_timestamp_relative": [0] * n}
    for i in range(3):
        sensor[f"gyro_rad[{i}]"] = [0.1 * (i + 1)] * n
        sensor[f"accelerometer_m_s2[{i}]"] = [0.0, 0.0, -9.8][i:i + 1] * n
    return sensor


def test_invalid_rows_dropped_and_timestamp_sample_used(monkeypatch: pytest.MonkeyPatch,
                                                         tmp_path: Path) -> None:
    import pyulog

    sensor = _sensor([3000, 1000, 2000, 2000, 0, 4000, 5000])  # unsorted, duplicate, zero
    sensor["accelerometer_timestamp_relative"][5] = 0x7FFFFFFF  # no accelerometer sample
    sensor["gyro_rad[0]"] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, np.nan]  # last row non-finite
    level = {"timestamp": [1500, 2500], "timestamp_sample": [1000, 0],
             "q[0]": [1.0, 1.0], "q[1]": [0.0, 0.0], "q[2]": [0.0, 0.0], "q[3]": [0.0, 0.0]}
    other_instance = {k: v[:1] for k, v in sensor.items()}  # multi_id 1: fewer samples
    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({
        "sensor_combined": [(0, sensor), (1, other_instance)],
        "vehicle_attitude": [(0, level)],
    }))
    rec = load_px4(_fake_file(tmp_path))
    assert rec.stamps_ns.tolist() == [1_000_000, 2_000_000, 3_000_000]  # sorted, deduped, valid
    np.testing.assert_allclose(rec.stamps, [0.001, 0.002, 0.003], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rec.gyro[0], [0.1, -0.2, -0.3])  # FRD -> FLU
    np.testing.assert_allclose(rec.accel[0], [0.0, 0.0, 9.8])
    np.testing.assert_allclose(rec.gyro_variance, [0.02**2] * 3)
    np.testing.assert_allclose(rec.accel_variance, [0.35**2] * 3)  # the PX4 default
    assert rec.reference_stamps_ns.tolist() == [1_000_000, 2_500_000]  # timestamp_sample if set
    # PX4 level (identity NED<-FRD) is level in ENU/FLU too: z stays up, heading 90° apart
    np.testing.assert_allclose(quat.rotate(rec.reference_samples[0], [0.0, 0.0, 1.0]),
                               [0, 0, 1], atol=1e-12)
    assert np.isfinite(rec.reference[:2]).all() and np.isnan(rec.reference[2]).all()  # > span
    assert rec.kind == "px4" and rec.rate_hz == pytest.approx(1000.0)


def test_log_without_attitude_has_no_reference(monkeypatch: pytest.MonkeyPatch,
                                              tmp_path: Path) -> None:
    import pyulog

    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({"sensor_combined": [(0, _sensor([1, 2]))]}))
    rec = load_px4(_fake_file(tmp_path))
    assert rec.kind == "imu" and rec.reference is None and rec.reference_samples is None


def test_unreadable_or_empty_logs_are_load_errors(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.ulg"
    garbage.write_bytes(b"\x00not a log" * 100)
    with pytest.raises(LoadError, match=r"garbage\.ulg: not a readable PX4 ULog"):
        load_px4(garbage)
    import pyulog

    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({"vehicle_attitude": []}))
    with pytest.raises(LoadError, match="no sensor_combined samples"):
        load_px4(_fake_file(tmp_path))


@pytest.mark.parametrize(("name", "count"), [("sample_log_small", 319),
                                             ("sample_appended_multiple", 444)])
def test_magnetometer_in_tesla_flu_at_its_own_stamps(name: str, count: int) -> None:
    """sample_log_small logs vehicle_magnetometer, sample_appended_multiple only
    sensor_combined.magnetometer_ga (one row per IMU sample, each field sample repeated)."""
    rec = load_px4(LOGS / f"{name}.ulg")
    assert rec.mag.shape == (count, 3) and len(rec.mag_stamps_ns) == count
    assert np.all(np.diff(rec.mag_stamps_ns) > 0)
    ulog = ULog(str(LOGS / f"{name}.ulg"), ["vehicle_magnetometer", "sensor_combined"])
    topic = "vehicle_magnetometer" if name == "sample_log_small" else "sensor_combined"
    raw = ulog.get_dataset(topic).data
    ga = np.column_stack([raw[f"magnetometer_ga[{i}]"] for i in range(3)])
    t = raw["timestamp"].astype(np.int64)
    if topic == "sensor_combined":
        t = t + raw["magnetometer_timestamp_relative"].astype(np.int64)
    k = int(np.flatnonzero(t * 1000 == rec.mag_stamps_ns[5])[0])
    np.testing.assert_allclose(rec.mag[5], ga[k] * [1e-4, -1e-4, -1e-4], rtol=1e-12)  # FRD→FLU
    field = np.linalg.norm(rec.mag, axis=1)
    assert 1e-5 < np.median(field) < 2e-4  # 0.1 … 2 gauss: a magnetometer, not µT or gauss


def test_fake_log_magnetometer_sources(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import pyulog

    sensor = _sensor([1000, 2000, 3000, 4000])
    sensor["magnetometer_timestamp_relative"] = [0, -1000, 0, 0x7FFFFFFF]  # 2nd repeats 1st
    for i, v in enumerate((0.2, 0.1, -0.4)):
        sensor[f"magnetometer_ga[{i}]"] = [v] * 4
    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({"sensor_combined": [(0, sensor)]}))
    rec = load_px4(_fake_file(tmp_path))
    assert rec.mag_stamps_ns.tolist() == [1_000_000, 3_000_000]  # deduplicated, invalid gone
    np.testing.assert_allclose(rec.mag[0], [0.2e-4, -0.1e-4, 0.4e-4])
    vm = {"timestamp": [5000, 6000], "timestamp_sample": [4500, 0],
          **{f"magnetometer_ga[{i}]": [0.3, 0.3] for i in range(3)}}
    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({"sensor_combined": [(0, sensor)],
                                                    "vehicle_magnetometer": [(0, vm)]}))
    rec = load_px4(_fake_file(tmp_path))  # vehicle_magnetometer (calibrated) preferred
    assert rec.mag_stamps_ns.tolist() == [4_500_000, 6_000_000]
    monkeypatch.setattr(pyulog, "ULog", _fake_ulog({"sensor_combined": [(0, _sensor([1, 2]))]}))
    assert load_px4(_fake_file(tmp_path)).mag is None


@pytest.mark.parametrize("keep", [0.3, 0.5, 0.77, 0.95])
def test_truncated_log_warns_how_many_samples_were_read(tmp_path: Path, keep: float) -> None:
    """A log cut off (here inside or right after a message header) is read as far as it
    goes, with a warning that says so and how much was read; the whole log has none."""
    for name in ("sample_log_small", "sample_appended_multiple"):
        data = (LOGS / f"{name}.ulg").read_bytes()
        cut = tmp_path / f"{name}_cut.ulg"
        cut.write_bytes(data[: int(len(data) * keep)])
        rec = load_px4(cut)
        assert len(rec.warnings) == 1 and "truncated" in rec.warnings[0]
        assert f"read {len(rec)} IMU samples" in rec.warnings[0] and str(cut) in rec.warnings[0]
        assert load_px4(LOGS / f"{name}.ulg").warnings == ()


def test_evaluate_and_convert_print_the_truncation_warning(tmp_path: Path) -> None:
    data = (LOGS / "sample_appended_multiple.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) // 2])
    n = len(load_px4(cut))
    for main, args in ((evaluate.main, [cut]), (convert.main, [cut, tmp_path / "b"])):
        result = run_main(main, *args)
        assert result.returncode == 0, result.stderr
        (line,) = [x for x in result.stderr.splitlines() if x.strip()]
        assert "warning" in line and "truncated" in line and f"read {n} IMU samples" in line
    assert len(load_bag(tmp_path / "b")) == n

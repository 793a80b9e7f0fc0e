"""The evaluation CLI end to end (in-process through main(argv); as a process with -m, and
ROS-free with rclpy unimportable), its errors, the peers' conventions and the plot helpers."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers.evaluate_cli import (
    TRIAL,
    assert_one_line_error,
    evaluate,
    evaluate_process,
    synthetic_recording,
)
from helpers.paths import DATASETS

from attitude_estimator.data import loaders
from attitude_estimator.evaluation import metrics, peers, plots

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
run_cli = evaluate  # in-process main(argv); one ROS-free run is a process (ENU / NED)


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Samples 8000..20000 of a real trial (rest, then the start of the motion phase)."""
    path = tmp_path_factory.mktemp("clip") / "clip_02.hdf5"
    with h5py.File(TRIAL, "r") as src, h5py.File(path, "w") as dst:
        for name in ("imu_gyr", "imu_acc", "opt_quat", "movement"):
            dst[name] = src[name][8000:20000]
        dst.attrs["sampling_rate"] = src.attrs["sampling_rate"]
    return path


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One `evaluate CLIP --json --estimates --plot` of the trial's samples 8000..20000 with its
    magnetometer (rest, then motion: what each test below reads of a run; the whole trial,
    4.4 times longer, only took longer)."""
    out = tmp_path_factory.mktemp("full")
    trial = out / "clip_02_9d.hdf5"
    with h5py.File(TRIAL, "r") as src, h5py.File(trial, "w") as dst:
        for name in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement"):
            dst[name] = src[name][8000:20000]
        dst.attrs["sampling_rate"] = src.attrs["sampling_rate"]
    (out / "est").mkdir()
    (out / "plots").mkdir()
    result = run_cli(trial, "--json", out / "r.json", "--estimates", out / "est",
                     "--plot", out / "plots")
    assert result.returncode == 0, result.stderr
    return {"out": out, "result": result, "json": json.loads((out / "r.json").read_text()),
            "trial": trial}


def test_cli_json_schema_and_table(full_run: dict) -> None:
    document = full_run["json"]
    assert set(document) >= {"trials", "mean_inclination_rmse_deg"}
    entry = document["trials"][full_run["trial"].stem]
    (rec,) = loaders.load(full_run["trial"])
    assert entry["samples"] == len(rec)
    assert isinstance(entry["inclination_rmse_deg"], float)
    assert 0.0 < entry["inclination_rmse_deg"] < 10.0
    means = [t["inclination_rmse_deg"] for t in document["trials"].values()]
    assert document["mean_inclination_rmse_deg"] == pytest.approx(np.mean(means), abs=1e-12)
    table = full_run["result"].stdout
    assert full_run["trial"].stem in table and "mean" in table
    assert f"{entry['inclination_rmse_deg']:.3f}" in table


def test_cli_estimates_csv(full_run: dict) -> None:
    path = full_run["out"] / "est" / f"{full_run['trial'].stem}.csv"
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "qw", "qx", "qy", "qz"]
    assert len(rows) - 1 == full_run["json"]["trials"][full_run["trial"].stem]["samples"]
    values = np.array(rows[1:], dtype=float)
    (rec,) = loaders.load(full_run["trial"])
    np.testing.assert_allclose(values[:, 0], rec.stamps, atol=1e-9)
    finite = np.all(np.isfinite(values[:, 1:]), axis=1)
    assert finite.mean() > 0.99
    np.testing.assert_allclose(np.linalg.norm(values[finite, 1:], axis=1), 1.0, atol=1e-8)


def test_cli_plots_are_real_images(full_run: dict) -> None:
    import matplotlib.image

    for name in (f"{full_run['trial'].stem}_error.png", "summary.png"):
        path = full_run["out"] / "plots" / name
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        assert path.stat().st_size > 10_000
        image = matplotlib.image.imread(path)
        assert image.shape[0] > 300 and image.shape[1] > 600
        assert image[..., :3].std() > 0.05  # not a blank canvas


def test_cli_rmse_equals_metrics_of_estimate_batch(full_run: dict) -> None:
    """The trial has a magnetometer (BROAD's imu_mag): evaluate feeds it to estimate_batch."""
    from attitude_estimator.core.batch import estimate_batch
    from attitude_estimator.core.parameters import EstimatorParameters

    (rec,) = loaders.load(full_run["trial"])
    assert rec.mag is not None and rec.mag_stamps_ns is None
    batch = estimate_batch(rec.stamps, rec.gyro, rec.accel, EstimatorParameters(),
                           rec.stamps, rec.mag)
    direct = metrics.evaluate_trial(batch.quaternions, rec, heading=True)
    entry = full_run["json"]["trials"][full_run["trial"].stem]
    assert entry["inclination_rmse_deg"] == pytest.approx(direct.inclination_rmse_deg, abs=1e-9)
    assert entry["heading_rmse_deg"] == pytest.approx(direct.heading_rmse_deg, abs=1e-9)
    assert entry["total_rmse_deg"] == pytest.approx(direct.total_rmse_deg, abs=1e-9)
    assert entry["scored_samples"] == direct.scored_samples
    values = np.loadtxt(full_run["out"] / "est" / f"{full_run['trial'].stem}.csv", delimiter=",",
                        skiprows=1)
    np.testing.assert_allclose(values[:, 1:], batch.quaternions, atol=1e-9)


@pytest.fixture(scope="module")
def clip_mag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The clip of :func:`clip` from a magnetic-disturbance trial, with its magnetometer."""
    path = tmp_path_factory.mktemp("clip_mag") / "clip_32.hdf5"
    source = DATASETS / "broad" / "32_disturbed_attached_magnet_1cm.hdf5"
    with h5py.File(source, "r") as src, h5py.File(path, "w") as dst:
        for name in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement"):
            dst[name] = src[name][8000:20000]
        dst.attrs["sampling_rate"] = src.attrs["sampling_rate"]
    return path


@pytest.mark.slow
def test_9d_columns_with_a_magnetometer_and_none_with_use_mag_false(clip_mag: Path,
                                                                    tmp_path: Path) -> None:
    pytest.importorskip("vqf")
    runs = {}
    for label, extra in {"9d": [], "6d": ["--param", "use_mag=false"]}.items():
        result = run_cli(clip_mag, "--compare", "vqf,madgwick", "--json",
                         tmp_path / f"{label}.json", *extra)
        assert result.returncode == 0, result.stderr
        header = next(line for line in result.stdout.splitlines() if line.startswith("trial"))
        runs[label] = (header, json.loads((tmp_path / f"{label}.json").read_text()),
                       result.stdout)
    header, document, stdout = runs["9d"]
    entry = document["trials"]["clip_32"]
    assert header.split()[2:] == ["ours", "vqf", "madgwick", "hdg", "ours", "hdg", "vqf",
                                  "tot", "ours", "tot", "vqf", "lag[ms]"]
    assert entry["mag_used"] is True
    for scores in (entry, entry["peers"]["vqf"]):
        assert 0.0 < scores["heading_rmse_deg"] <= scores["total_rmse_deg"] < 30.0
    assert "heading_rmse_deg" not in entry["peers"]["madgwick"]  # stays 6D
    assert document["mean_heading_rmse_deg"] == entry["heading_rmse_deg"]
    assert document["mean_total_rmse_deg"] == entry["total_rmse_deg"]
    assert document["peers_mean_heading_rmse_deg"] == {
        "vqf": entry["peers"]["vqf"]["heading_rmse_deg"]}
    assert document["peer_treatment"]["magnetometer"] == ["vqf"]
    assert f"{entry['heading_rmse_deg']:.3f}" in stdout and "vqf 9D" in stdout
    header, document, stdout = runs["6d"]
    entry = document["trials"]["clip_32"]
    assert header.split()[2:] == ["ours", "vqf", "madgwick", "lag[ms]"]
    assert entry["mag_used"] is False and "heading_rmse_deg" not in entry
    assert "heading_rmse_deg" not in entry["peers"]["vqf"]
    assert not any(key.startswith(("mean_heading", "peers_mean_heading")) for key in document)
    assert "magnetometer" not in document["peer_treatment"] and "9D" not in stdout
    # the magnetometer changes the heading only, never the 6D evaluation's inclination path
    assert entry["peers"]["vqf"]["inclination_rmse_deg"] == pytest.approx(
        runs["9d"][1]["trials"]["clip_32"]["peers"]["vqf"]["inclination_rmse_deg"], abs=1e-9)


def test_param_override_changes_result(clip: Path, tmp_path: Path) -> None:
    runs = {}
    for label, extra in {"default": [], "gyro_only": ["--param", "use_ekf=false"],
                         "slow": ["--param", "correction_rate=5", "--param", "init_time=0"]
                         }.items():
        result = run_cli(clip, "--json", tmp_path / f"{label}.json", *extra)
        assert result.returncode == 0, result.stderr
        runs[label] = json.loads((tmp_path / f"{label}.json").read_text())
    rmse = {k: v["trials"]["clip_02"]["inclination_rmse_deg"] for k, v in runs.items()}
    assert rmse["gyro_only"] != pytest.approx(rmse["default"], abs=1e-6)
    assert rmse["slow"] != pytest.approx(rmse["default"], abs=1e-6)
    assert runs["gyro_only"]["parameters"]["use_ekf"] is False
    assert runs["slow"]["parameters"]["correction_rate"] == 5.0


def test_ned_output_scores_like_enu(clip: Path, tmp_path: Path) -> None:
    """(Also the ROS-free process smoke test: ENU runs with rclpy unimportable.)"""
    enu = evaluate_process(clip, "--json", tmp_path / "enu.json")
    ned = run_cli(clip, "--json", tmp_path / "ned.json", "--param", "world_frame=ned")
    assert enu.returncode == 0 and ned.returncode == 0, ned.stderr
    a, b = (json.loads((tmp_path / f).read_text())["mean_inclination_rmse_deg"]
            for f in ("enu.json", "ned.json"))
    assert b == pytest.approx(a, abs=1e-6)


@pytest.mark.parametrize(
    ("param", "words"),
    [
        ("no_such_parameter=1", ["no_such_parameter", "unknown"]),
        ("use_ekf=maybe", ["use_ekf", "true/false"]),
        ("max_dt=abc", ["max_dt", "number"]),
        ("max_dt=-1", ["max_dt"]),
        ("integrator=euler", ["integrator"]),
        ("use_ekf", ["NAME=VALUE"]),
    ],
)
def test_invalid_param_exits_2_with_message(clip: Path, param: str, words: list[str]) -> None:
    assert_one_line_error(run_cli(clip, "--param", param), 2, *words)


def test_compare_adds_peers_side_by_side(clip: Path, tmp_path: Path) -> None:
    pytest.importorskip("vqf")
    pytest.importorskip("imufusion")
    from attitude_estimator.core.parameters import EstimatorParameters

    (tmp_path / "plots").mkdir()
    result = run_cli(clip, "--compare", "vqf,fusion", "--json", tmp_path / "r.json",
                     "--plot", tmp_path / "plots")
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "r.json").read_text())
    entry = document["trials"]["clip_02"]
    (rec,) = loaders.load(clip)
    treatment = peers.Treatment.of(EstimatorParameters())  # what evaluate gives every peer
    assert document["peer_treatment"] == {"gyro_latency": treatment.latency,
                                          "gyro_sampling": treatment.sampling}
    for name in ("vqf", "fusion"):
        direct = metrics.evaluate_trial(peers.run_peer(name, rec, treatment), rec)
        assert entry["peers"][name]["inclination_rmse_deg"] == pytest.approx(
            direct.inclination_rmse_deg, abs=1e-9)
        assert document["peers_mean_inclination_rmse_deg"][name] == pytest.approx(
            direct.inclination_rmse_deg, abs=1e-9)
    header = next(line for line in result.stdout.splitlines() if line.startswith("trial"))
    assert header.split()[2:] == ["ours", "vqf", "fusion", "lag[ms]"]
    assert "peers, treated as ours: gyro_sampling = instantaneous" in result.stdout


def test_missing_peer_library_is_a_clear_error(clip: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "vqf", None)  # not importable
    result = run_cli(clip, "--compare", "vqf")
    assert_one_line_error(result, 1, "vqf", "pip install")


def test_unknown_peer_exits_2(clip: Path) -> None:
    assert_one_line_error(run_cli(clip, "--compare", "vqf,kalman9000"), 2, "kalman9000")


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_missing_file_exits_1(tmp_path: Path, jobs: str) -> None:
    missing = tmp_path / "nope.hdf5"
    result = run_cli(REPO / "bags" / "px4_sample_log_small", missing, "--json",
                     tmp_path / "r.json", "--jobs", jobs)
    assert_one_line_error(result, 1, str(missing))  # also from a worker process
    assert not (tmp_path / "r.json").exists()


def test_corrupt_file_exits_1(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.hdf5"
    garbage.write_bytes(np.random.default_rng(1).bytes(10_000))
    assert_one_line_error(run_cli(garbage), 1, str(garbage))


def test_px4_bag_reports_roll_pitch(tmp_path: Path) -> None:
    from attitude_estimator.data import convert

    bag = tmp_path / "px4_small"
    convert.convert(DATASETS / "px4" / "sample_log_small.ulg", bag)
    result = run_cli(bag, "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stderr
    entry = json.loads((tmp_path / "r.json").read_text())["trials"]["px4_small"]
    assert entry["kind"] == "px4"
    for key in ("roll_rms_deg", "pitch_rms_deg", "roll_pitch_rms_deg"):
        assert math.isfinite(entry[key]) and entry[key] >= 0.0
    combined = math.sqrt((entry["roll_rms_deg"] ** 2 + entry["pitch_rms_deg"] ** 2) / 2)
    assert entry["roll_pitch_rms_deg"] == pytest.approx(combined, rel=1e-6)
    assert "roll" in result.stdout and "px4_small" in result.stdout


def _without_timing(document: dict) -> dict:
    document = dict(document)
    document.pop("throughput_samples_per_s")
    return document


@pytest.mark.slow
def test_jobs_give_exactly_the_serial_result(clip: Path, tmp_path: Path) -> None:
    """--jobs 2 (worker processes): the same table, JSON and estimates, byte for byte."""
    bags = REPO / "bags"
    small = bags / "px4_sample_log_small"
    inputs = [clip, small, DATASETS / "px4" / "sample_appended_multiple.ulg",
              small / "px4_sample_log_small.mcap"]  # the same name twice: renamed in order
    runs = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"jobs{jobs}"
        out.mkdir()
        result = run_cli(*inputs, "--jobs", jobs, "--compare", "vqf,madgwick", "--json",
                         out / "r.json", "--estimates", out)
        assert result.returncode == 0, result.stderr
        table = [line for line in result.stdout.splitlines() if "throughput" not in line]
        files = {p.name: p.read_bytes() for p in sorted(out.glob("*.csv"))}
        runs[jobs] = (table, _without_timing(json.loads((out / "r.json").read_text())), files)
    assert len(runs["1"][2]) == 4
    assert list(runs["1"][1]["trials"]) == ["clip_02", "px4_sample_log_small",
                                            "sample_appended_multiple", "px4_sample_log_small_2"]
    assert runs["2"] == runs["1"]
    assert runs["1"][1]["trials"]["px4_sample_log_small"]["mag_used"] is True  # 9D, with VQF
    assert "heading_rmse_deg" in runs["1"][1]["trials"]["px4_sample_log_small"]["peers"]["vqf"]


def test_decimate_evaluates_every_kth_sample(clip: Path, tmp_path: Path) -> None:
    from attitude_estimator.core.parameters import EstimatorParameters
    from attitude_estimator.evaluation.trial import evaluate_recording

    result = run_cli(clip, "--decimate", "3", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "r.json").read_text())
    entry = document["trials"]["clip_02"]
    (rec,) = loaders.load(clip)
    direct = evaluate_recording(rec.decimate(3), EstimatorParameters(), [], "auto")
    assert document["decimate"] == 3 and entry["samples"] == 4000 == len(rec) // 3
    assert entry["inclination_rmse_deg"] == pytest.approx(
        direct.scores.inclination_rmse_deg, abs=1e-12)
    assert entry["scored_samples"] == direct.scores.scored_samples
    assert "every 3th IMU sample" in result.stdout
    assert_one_line_error(run_cli(clip, "--decimate", "0"), 2, "--decimate")


def test_lag_removed_for_estimates_only(clip: Path, tmp_path: Path) -> None:
    """PX4's EKF2 (an estimate) is shifted by its measured lag; BROAD's optical reference
    (truth) is not, its lag (the IMU's delay) is only printed; overrides do what they say.
    (BROAD: the clip of a trial, rest then motion; its lag measures as the whole trial's,
    −4.17 ms, at a fifth of the samples.)"""
    from attitude_estimator.core.parameters import EstimatorParameters
    from attitude_estimator.data.reference import shift_reference
    from attitude_estimator.evaluation.lag import measure_lag

    log = DATASETS / "px4" / "sample_appended_multiple.ulg"
    docs = {}
    for label, extra in {"auto": [], "off": ["--reference-lag", "0"],
                         "fixed": ["--reference-lag", "3"],
                         "truth": ["--reference-kind", "truth"]}.items():
        result = run_cli(log, clip, "--json", tmp_path / f"{label}.json", *extra)
        assert result.returncode == 0, result.stderr
        docs[label] = json.loads((tmp_path / f"{label}.json").read_text())["trials"]
        if label == "auto":
            assert "ground truth: not shifted; the gyro lags it by" in result.stdout
    px4, broad = docs["auto"]["sample_appended_multiple"], docs["auto"][clip.stem]
    rec = loaders.load_file(log)
    lag = measure_lag(rec, EstimatorParameters().gyro_sampling)
    assert px4["reference_lag_ms"] == pytest.approx(lag.seconds * 1e3, abs=1e-12)
    assert px4["reference_lag_removed_ms"] == px4["reference_lag_ms"] != 0.0
    assert broad["reference_lag_ms"] < -1.0 and broad["reference_lag_removed_ms"] == 0.0
    assert broad["inclination_rmse_deg"] == docs["off"][clip.stem]["inclination_rmse_deg"]
    from attitude_estimator.core.batch import estimate_batch
    from attitude_estimator.evaluation.trial import magnetometer_input

    estimate = estimate_batch(rec.stamps, rec.gyro, rec.accel, EstimatorParameters(),
                              *magnetometer_input(rec, EstimatorParameters())).quaternions
    shifted = metrics.evaluate_trial(estimate, shift_reference(rec, lag.seconds))
    assert px4["roll_rms_deg"] == pytest.approx(shifted.roll_rms_deg, abs=1e-12)
    assert docs["off"]["sample_appended_multiple"]["reference_lag_removed_ms"] == 0.0
    assert docs["off"]["sample_appended_multiple"]["roll_rms_deg"] != px4["roll_rms_deg"]
    for trial in ("sample_appended_multiple", clip.stem):  # a fixed shift applies to all
        assert docs["fixed"][trial]["reference_lag_removed_ms"] == pytest.approx(3.0)
    assert docs["truth"]["sample_appended_multiple"]["reference_lag_removed_ms"] == 0.0
    assert docs["truth"]["sample_appended_multiple"]["kind"] == "truth"
    assert_one_line_error(run_cli(log, "--reference-lag", "soon"), 2, "--reference-lag")


@pytest.mark.parametrize("option", ["--plot", "--estimates", "--json"])
def test_output_into_a_missing_folder_is_refused(clip: Path, tmp_path: Path, option: str
                                                 ) -> None:
    target = tmp_path / "missing" / ("r.json" if option == "--json" else "")
    result = run_cli(clip, option, target)
    assert_one_line_error(result, 1, option, "no such folder")
    assert not (tmp_path / "missing").exists() and result.stdout == ""  # refused before work


# --- peers: conventions checked at rest and while tumbling ---------------------------------


@pytest.mark.parametrize("name", ["vqf", "fusion", "madgwick"])
def test_peer_convention_at_rest_and_tumbling(name: str) -> None:
    pytest.importorskip({"vqf": "vqf", "fusion": "imufusion", "madgwick": "ahrs"}[name])
    rec = synthetic_recording()
    estimate = peers.run_peer(name, rec)
    assert estimate.shape == (len(rec), 4)
    error = np.degrees(metrics.inclination_error(estimate, rec.reference))
    t = rec.stamps
    assert np.nanmax(error[(t > 3.0) & (t < 5.0)]) < 1.0  # at rest, converged
    assert np.sqrt(np.nanmean(error[t > 5.0] ** 2)) < 3.0  # tumbling: a conjugate gives tens


def test_peer_skips_unusable_samples_and_unknown_name() -> None:
    pytest.importorskip("vqf")
    rec = synthetic_recording()
    rec.accel[0] = np.nan
    rec.gyro[500] = np.nan
    estimate = peers.run_peer("vqf", rec)
    assert np.all(np.isnan(estimate[0]))
    np.testing.assert_array_equal(estimate[500], estimate[499])
    with pytest.raises(peers.PeerError, match="unknown peer"):
        peers.run_peer("kalman9000", rec)


# --- plot helpers --------------------------------------------------------------------------


def test_motion_phases_and_moving_rms() -> None:
    movement = np.array([0, 1, 1, 0, 0, 1, 1, 1], dtype=bool)
    assert plots.motion_phases(movement) == [(1, 3), (5, 8)]
    assert plots.motion_phases(np.ones(3, dtype=bool)) == [(0, 3)]
    values = np.array([3.0, 4.0, np.nan, 0.0])
    smoothed = plots.moving_rms(values, 2)  # window [k-1, k+1)
    np.testing.assert_allclose(smoothed, [3.0, math.sqrt(12.5), 4.0, 0.0])

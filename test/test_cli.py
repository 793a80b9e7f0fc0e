"""Every command behaves: --help with an example (never read as a file name), progress bars
on a terminal only, one-line errors (ROS-free commands; replay's bar is in test_replay)."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import on_terminal, run_main
from helpers.paths import DATASETS

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / "bags"
MODULES = ["attitude_estimator.evaluation.evaluate", "attitude_estimator.data.convert",
           "attitude_estimator.ros.replay", "attitude_estimator.ros.capture",
           "attitude_estimator.evaluation.mag_calibration"]


IN_PROCESS = MODULES[:4]
"""Commands whose --help runs through ``main(argv)``: each runs as a process elsewhere (the
progress bars below, test_replay.py); mag_calibration's process is its --help here."""


@pytest.mark.parametrize("command", [*MODULES, "scripts/demo", "scripts/setup", "scripts/isolated",
                                     "scripts/test"])
def test_help_with_an_example(command: str) -> None:
    if command in IN_PROCESS:
        result = run_main(importlib.import_module(command).main, "--help")
    else:
        args = [str(REPO / command)] if command.startswith("scripts/") else [
            sys.executable, "-m", command]
        result = subprocess.run([*args, "--help"], cwd=REPO, capture_output=True, text=True,
                                timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage:") and "example" in result.stdout
    assert result.stderr == ""


@pytest.mark.slow
def test_demo_refuses_bad_arguments_in_one_line(tmp_path: Path) -> None:
    """Checked before anything starts: a missing bag, not a bag, an unknown option."""
    for args, words in (([str(tmp_path / "missing_bag")], "no such bag"),
                        ([str(REPO / "README.md")], "no such bag"),
                        (["--imu-topic", "/nope", str(BAGS / "px4_sample_log_small")],
                         "no topic /nope"),
                        (["--frobnicate"], "unknown option"),
                        ([str(BAGS / "px4_sample_log_small"), "fast"], "RATE")):
        result = subprocess.run([str(REPO / "scripts" / "demo"), *args], cwd=REPO,
                                capture_output=True, text=True, timeout=300)
        assert result.returncode != 0, args
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert lines[-1].startswith("demo: error:") and words in lines[-1], result.stderr
        assert "Traceback" not in result.stderr


@pytest.mark.slow
def test_progress_bars_on_a_terminal_only(tmp_path: Path) -> None:
    trial = DATASETS / "px4" / "sample_appended_multiple.ulg"
    (tmp_path / "est").mkdir()
    commands = {
        "evaluating": [sys.executable, "-m", MODULES[0], str(trial), "--estimates",
                       str(tmp_path / "est")],
        "writing": [sys.executable, "-m", MODULES[1], str(BAGS / "px4_sample_log_small"),
                    str(tmp_path / "bag")],
        "reading": [sys.executable, "-m", MODULES[3],
                    str(tmp_path / "est" / "sample_appended_multiple.csv"), "--summarise",
                    str(BAGS / "px4_sample_appended_multiple")],
    }
    for word, args in commands.items():
        status, shown = on_terminal(args)
        assert status == 0, shown
        assert word in shown and "\r" in shown, (word, shown)
        assert re.search(r"\b[1-9][0-9.]*k?(sample|msg)\b|\b[1-9][0-9]?%\|", shown), shown
    piped = subprocess.run(commands["evaluating"], cwd=REPO, capture_output=True, text=True,
                           timeout=300)
    assert piped.returncode == 0 and piped.stderr == ""  # no bar on a pipe


def test_summarise_refuses_estimates_of_another_bag(tmp_path: Path) -> None:
    """Today's "0.0 % covered" with exit 0 is now a one-line error."""
    from attitude_estimator.data.estimates_csv import EstimatesWriter
    from attitude_estimator.data.loaders import load_file
    from attitude_estimator.data.ros_convention import nanoseconds_to_stamp
    from attitude_estimator.ros import capture  # ROS-free until it captures

    rec = load_file(BAGS / "px4_sample_log_small")
    csv = tmp_path / "other.csv"
    with EstimatesWriter(csv) as writer:
        for ns in rec.stamps_ns[:50] + 7:  # 7 ns off every IMU stamp
            writer.write(*nanoseconds_to_stamp(int(ns)), (1.0, 0.0, 0.0, 0.0))
    for args, words in (([str(csv), "--summarise", str(BAGS / "px4_sample_log_small")],
                         "none of its 50 estimates is stamped like an IMU sample"),
                        ([str(csv), "--summarise", str(BAGS / "px4_sample_log_small"),
                          "--plot", str(tmp_path / "missing" / "p.png")], "no such folder"),
                        ([str(csv), "--plot", str(tmp_path / "p.png")], "--summarise")):
        result = run_main(capture.main, *args)  # in-process; its process: progress test
        assert result.returncode in (1, 2), result.stderr
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert words in lines[-1] and "Traceback" not in result.stderr, result.stderr
        if result.returncode == 1:
            assert len(lines) == 1
    assert not (tmp_path / "missing").exists() and not (tmp_path / "p.png").exists()


@pytest.mark.slow
def test_summarise_plot_shows_the_error_over_time(tmp_path: Path) -> None:
    """The figure of capture --summarise --plot (and the demo): error panel with the motion
    phases shaded, then roll and pitch."""
    import matplotlib.image

    from attitude_estimator.core.batch import estimate_batch
    from attitude_estimator.data.bags import load_bag
    from attitude_estimator.data.estimates_csv import EstimatesWriter
    from attitude_estimator.data.ros_convention import nanoseconds_to_stamp
    from attitude_estimator.evaluation.bag_summary import summarise

    bag = BAGS / "broad_09_breaks_clip"
    rec = load_bag(bag)
    q = estimate_batch(rec.stamps, rec.gyro, rec.accel).quaternions
    with EstimatesWriter(tmp_path / "a.csv") as writer:
        for ns, row in zip(rec.stamps_ns, q, strict=True):
            writer.write(*nanoseconds_to_stamp(int(ns)), tuple(row))
    text = summarise(tmp_path / "a.csv", bag, plot=tmp_path / "p.png")
    assert "100.0 % covered" in text and f"plot: {tmp_path / 'p.png'}" in text
    image = matplotlib.image.imread(tmp_path / "p.png")[..., :3]
    top = image[: image.shape[0] // 3]  # the error panel
    shaded = np.all(np.abs(top - 0.88) < 0.02, axis=-1)  # the motion phases' grey
    assert shaded.mean() > 0.05
    assert image.shape[0] > 600


@pytest.mark.slow
def test_summarise_shows_heading_when_the_bag_has_a_magnetometer(tmp_path: Path) -> None:
    """9D (the bag carries /imu/mag, the estimate used it): yaw beside the reference's, BROAD's
    heading and total RMSE, and a heading-error and a yaw panel in the figure."""
    import matplotlib.image

    from attitude_estimator.core.batch import estimate_batch
    from attitude_estimator.core.parameters import EstimatorParameters
    from attitude_estimator.data.bags import load_bag
    from attitude_estimator.data.estimates_csv import write_estimates
    from attitude_estimator.evaluation import metrics
    from attitude_estimator.evaluation.bag_summary import summarise
    from attitude_estimator.evaluation.trial import magnetometer_input

    bag = BAGS / "broad_09_breaks_clip"
    rec = load_bag(bag)
    assert rec.mag is not None
    q = estimate_batch(rec.stamps, rec.gyro, rec.accel, EstimatorParameters(),
                       *magnetometer_input(rec, EstimatorParameters())).quaternions
    write_estimates(tmp_path / "a.csv", rec.stamps, q)
    text = summarise(tmp_path / "a.csv", bag, plot=tmp_path / "p.png")
    scores = metrics.evaluate_trial(q, rec, heading=True)
    assert "ref yaw" in text and "yaw is the absolute (9D) heading" in text
    assert f"heading RMSE (9D, BROAD's definition) vs broad reference over motion phases: " \
           f"{scores.heading_rmse_deg:.3f} deg; total RMSE {scores.total_rmse_deg:.3f}" in text
    assert scores.heading_rmse_deg < 3.0
    tall = matplotlib.image.imread(tmp_path / "p.png").shape[0]
    plain = summarise(tmp_path / "a.csv", bag, plot=tmp_path / "q.png", mag_used=False)
    assert "heading RMSE" not in plain and "ref yaw" not in plain
    assert tall > 1.4 * matplotlib.image.imread(tmp_path / "q.png").shape[0]  # 5 vs 3 panels

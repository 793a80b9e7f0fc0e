"""The evaluation command (ROS-free): in-process through ``main(argv)``, or as a process with
rclpy made unimportable; its one-line errors; a synthetic recording with an exact truth."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording
from attitude_estimator.evaluation import evaluate as evaluate_module
from helpers.cli import run_main
from helpers.paths import DATASETS, ROOT

TRIAL = DATASETS / "broad" / "02_undisturbed_slow_rotation_B.hdf5"
"""A real BROAD trial with a magnetometer (slow rotation)."""

ROS_FREE = ("import runpy, sys; sys.modules['rclpy'] = None; sys.argv[0] = 'evaluate'; "
            "runpy.run_module('attitude_estimator.evaluation.evaluate', run_name='__main__')")
"""Runs the module as ``-m`` would, with rclpy made unimportable: proves the CLI is ROS-free."""


def evaluate(*args: str | Path) -> subprocess.CompletedProcess:
    """``python -m attitude_estimator.evaluation.evaluate ARGS``, in this process."""
    return run_main(evaluate_module.main, *args)


def evaluate_process(*args: str | Path, ros_free: bool = True,
                     prelude: str = "") -> subprocess.CompletedProcess:
    """The command as its own process: with rclpy unimportable (``ros_free``, plus whatever
    ``prelude`` blocks) or as ``python -m``."""
    command = [sys.executable, "-c", prelude + ROS_FREE] if ros_free else [
        sys.executable, "-m", "attitude_estimator.evaluation.evaluate"]
    return subprocess.run([*command, *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def assert_one_line_error(result: subprocess.CompletedProcess, status: int, *words: str) -> None:
    assert result.returncode == status, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0]


def synthetic_recording(rate: float = 200.0) -> Recording:
    """5 s at rest tilted (roll 0.5, pitch −0.3 rad), then 15 s tumbling at a constant body
    rate: q(t) = q0 ⊗ exp(½ ω t) exactly; accel = R(q)ᵀ (0, 0, g), the specific force."""
    n_rest, n_move = int(5 * rate), int(15 * rate)
    q0 = quat.from_euler(0.5, -0.3, 0.2)
    omega = np.array([0.3, -0.5, 0.8])
    t = np.arange(n_rest + n_move) / rate
    moving = np.clip(t - 5.0, 0.0, None)
    q = quat.multiply(q0, quat.exp(0.5 * omega * moving[:, None]))
    gyro = np.where((t >= 5.0)[:, None], omega, 0.0)
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, 9.81]))
    return Recording(name="synthetic", stamps=t, gyro=gyro, accel=accel, reference=q,
                     movement=t >= 2.0, kind="broad", rate_hz=rate)

"""Hard-iron calibration (``evaluation/mag_calibration.py``): the offset for ``mag_bias_*``."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_main
from helpers.paths import DATASETS

from attitude_estimator.core import quaternion as quat
from attitude_estimator.evaluation.mag_calibration import MIN_COVERAGE, fit_hard_iron

EARTH = np.array([0.0, 22e-6, -40e-6])  # T, ENU: 45.7 µT, dip 61°
OFFSET = np.array([12e-6, -30e-6, 7e-6])  # T, sensor frame


def _readings(q: np.ndarray, noise: float = 0.3e-6, seed: int = 0) -> np.ndarray:
    """What a magnetometer with OFFSET reads at orientations ``q`` (sensor → ENU)."""
    rng = np.random.default_rng(seed)
    field = quat.rotate(quat.conjugate(q), np.broadcast_to(EARTH, (len(q), 3)))
    return field + OFFSET + rng.normal(0.0, noise, (len(q), 3))


def test_offset_and_field_strength_from_readings_all_around() -> None:
    rng = np.random.default_rng(1)
    q = rng.normal(size=(2000, 4))
    fit = fit_hard_iron(_readings(q / np.linalg.norm(q, axis=1, keepdims=True)))
    np.testing.assert_allclose(fit.bias, OFFSET, atol=0.1e-6)
    assert fit.field == pytest.approx(np.linalg.norm(EARTH), abs=0.1e-6)
    assert fit.residual == pytest.approx(0.3e-6, rel=0.2)  # the radial part of the noise
    assert fit.coverage > 0.5  # readings over the whole sphere: 0.577


def test_turns_about_one_axis_do_not_calibrate() -> None:
    """A drone turned on the ground only (yaw): the readings lie on a circle, not a sphere."""
    yaw = np.linspace(0.0, 2 * np.pi, 500)
    q = np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])
    assert fit_hard_iron(_readings(q, noise=0.0)).coverage < MIN_COVERAGE


def _cli(*args: str) -> subprocess.CompletedProcess:
    """The command in-process (``main(argv)``; its process: test_cli's --help)."""
    from attitude_estimator.evaluation import mag_calibration

    return run_main(mag_calibration.main, *args)


@pytest.mark.slow
def test_cli_on_a_calibrated_broad_trial_and_refusals() -> None:
    """BROAD's magnetometer is calibrated: the fit finds < 1 µT of offset and Earth's field;
    a translation trial (hardly any rotation) and a magnet on the sensor are refused."""
    broad = DATASETS / "broad"
    ok = _cli(str(broad / "02_undisturbed_slow_rotation_B.hdf5"), "--yaml")
    assert ok.returncode == 0, ok.stderr
    values = dict(line.split(": ") for line in ok.stdout.splitlines()[1:])
    assert max(abs(float(values[f"mag_bias_{a}"])) for a in "xyz") < 1e-6
    assert "field 44." in ok.stdout
    for trial, reason in [("10_undisturbed_slow_translation_A.hdf5", "not the Earth's"),
                          ("32_disturbed_attached_magnet_1cm.hdf5", "disturbed")]:
        refused = _cli(str(broad / trial))
        assert refused.returncode == 1 and reason in refused.stderr, refused.stderr
        assert len(refused.stderr.strip().splitlines()) == 1
    missing = _cli(str(Path("no/such/bag")))
    assert missing.returncode == 1 and "Traceback" not in missing.stderr

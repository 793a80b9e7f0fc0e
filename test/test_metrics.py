"""Metrics against hand-computed cases (inclination, heading and total error — BROAD's
broad_utils definitions —, RMS, roll/pitch differences)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording
from attitude_estimator.evaluation import metrics

RNG = np.random.default_rng(7)


def random_orientations(n: int) -> np.ndarray:
    return quat.normalise(RNG.normal(size=(n, 4)))


def world_rotation(axis: list[float], angle: float, n: int) -> np.ndarray:
    return np.tile(quat.from_axis_angle(np.array(axis, dtype=float), angle), (n, 1))


def recording(reference: np.ndarray, movement: np.ndarray | None = None,
              kind: str = "broad") -> Recording:
    n = len(reference)
    return Recording(name="t", stamps=np.arange(n) * 0.01, gyro=np.zeros((n, 3)),
                     accel=np.tile([0.0, 0.0, 9.81], (n, 1)), reference=reference,
                     movement=movement, kind=kind)


@pytest.mark.parametrize("angle", [0.01, 0.3, 1.0, 2.5])
@pytest.mark.parametrize("axis", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, -0.8, 0.0]])
def test_known_tilt_gives_exactly_that_error(axis: list[float], angle: float) -> None:
    # e = q_est ⊗ q_ref⁻¹ = tilt by `angle` about a horizontal world axis: e_w = cos(angle/2),
    # e_z = 0, so 2·arccos(√(e_w² + e_z²)) = angle, whatever the reference orientation.
    reference = random_orientations(50)
    estimate = quat.multiply(world_rotation(axis, angle, 50), reference)
    np.testing.assert_allclose(metrics.inclination_error(estimate, reference), angle, atol=1e-9)


@pytest.mark.parametrize("heading", [0.2, -1.7, math.pi])
def test_pure_heading_offset_gives_zero(heading: float) -> None:
    reference = random_orientations(50)
    estimate = quat.multiply(world_rotation([0, 0, 1], heading, 50), reference)
    np.testing.assert_allclose(metrics.inclination_error(estimate, reference), 0.0, atol=1e-7)


def test_heading_offset_plus_tilt_counts_only_the_tilt() -> None:
    # e = tilt(θ about x) ⊗ heading(δ): e_w = cos(θ/2)cos(δ/2), e_z = cos(θ/2)sin(δ/2),
    # √(e_w² + e_z²) = cos(θ/2) → error θ.
    reference = random_orientations(20)
    offset = quat.multiply(world_rotation([1, 0, 0], 0.4, 20), world_rotation([0, 0, 1], 2.0, 20))
    estimate = quat.multiply(offset, reference)
    np.testing.assert_allclose(metrics.inclination_error(estimate, reference), 0.4, atol=1e-9)


def test_sign_of_quaternions_does_not_matter() -> None:
    reference = random_orientations(20)
    estimate = quat.multiply(world_rotation([0, 1, 0], 0.25, 20), reference)
    np.testing.assert_allclose(metrics.inclination_error(-estimate, reference), 0.25, atol=1e-9)
    np.testing.assert_allclose(metrics.inclination_error(estimate, -reference), 0.25, atol=1e-9)


def test_nan_rows_give_nan_and_are_ignored_by_rms() -> None:
    reference = np.tile(quat.IDENTITY, (4, 1))
    reference[2] = np.nan
    estimate = np.stack([quat.from_axis_angle([1.0, 0, 0], math.radians(a)) for a in (1, 2, 3, 2)])
    estimate[3] = np.nan  # an estimate missing (before the first accepted sample)
    error = np.degrees(metrics.inclination_error(estimate, reference))
    np.testing.assert_allclose(error[:2], [1.0, 2.0], atol=1e-9)
    assert np.isnan(error[2]) and np.isnan(error[3])
    scores = metrics.evaluate_trial(estimate, recording(reference))
    assert scores.inclination_rmse_deg == pytest.approx(math.sqrt((1 + 4) / 2), abs=1e-9)
    assert scores.samples == 4 and scores.scored_samples == 2
    assert scores.coverage == pytest.approx(0.5)


def test_movement_mask_respected() -> None:
    n = 10
    reference = np.tile(quat.IDENTITY, (n, 1))
    angles = np.full(n, 40.0)  # large errors outside the motion phase must not count
    angles[3:7] = [1.0, 1.0, 3.0, 3.0]
    estimate = quat.from_axis_angle(np.tile([0.0, 1.0, 0.0], (n, 1)), np.radians(angles))
    movement = np.zeros(n, dtype=bool)
    movement[3:7] = True
    scores = metrics.evaluate_trial(estimate, recording(reference, movement))
    assert scores.inclination_rmse_deg == pytest.approx(math.sqrt((1 + 1 + 9 + 9) / 4), abs=1e-9)
    assert scores.scored_samples == 4 and scores.coverage == 1.0
    everything = metrics.evaluate_trial(estimate, recording(reference, None))
    assert everything.inclination_rmse_deg > 20.0


def test_roll_pitch_differences_for_px4() -> None:
    n = 30
    roll = RNG.uniform(-0.5, 0.5, n)
    pitch = RNG.uniform(-0.5, 0.5, n)
    yaw = RNG.uniform(-3, 3, n)
    reference = quat.from_euler(roll, pitch, yaw)
    d_roll = np.where(np.arange(n) % 2 == 0, 0.02, -0.02)
    d_pitch = np.full(n, 0.01)
    estimate = quat.from_euler(roll + d_roll, pitch + d_pitch, yaw + 1.3)  # heading is free
    scores = metrics.evaluate_trial(estimate, recording(reference, kind="px4"))
    assert scores.roll_rms_deg == pytest.approx(math.degrees(0.02), rel=1e-6)
    assert scores.pitch_rms_deg == pytest.approx(math.degrees(0.01), rel=1e-6)
    combined = math.degrees(math.sqrt((0.02**2 + 0.01**2) / 2))
    assert scores.roll_pitch_rms_deg == pytest.approx(combined, rel=1e-6)
    assert "roll_rms_deg" in scores.as_dict()
    broad = metrics.evaluate_trial(estimate, recording(reference, kind="broad"))
    assert broad.roll_rms_deg is None and "roll_rms_deg" not in broad.as_dict()


def test_roll_difference_wraps_around_180_degrees() -> None:
    reference = quat.from_euler(np.radians([179.0]), np.zeros(1), np.zeros(1))
    estimate = quat.from_euler(np.radians([-179.0]), np.zeros(1), np.zeros(1))
    d_roll, d_pitch = metrics.roll_pitch_difference(estimate, reference)
    np.testing.assert_allclose(np.degrees(d_roll), [2.0], atol=1e-9)
    np.testing.assert_allclose(d_pitch, [0.0], atol=1e-12)


def test_rms_hand_computed_and_empty() -> None:
    assert metrics.rms(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5))
    assert metrics.rms(np.array([3.0, np.nan, 4.0]), np.array([True, True, False])) == 3.0
    assert math.isnan(metrics.rms(np.array([np.nan])))


def test_shape_mismatch_and_missing_reference_raise() -> None:
    with pytest.raises(ValueError):
        metrics.inclination_error(np.zeros((3, 4)), np.zeros((2, 4)))
    rec = recording(np.tile(quat.IDENTITY, (3, 1)))
    with pytest.raises(ValueError):
        metrics.evaluate_trial(np.zeros((2, 4)), rec)
    rec.reference = None
    with pytest.raises(ValueError):
        metrics.evaluate_trial(np.tile(quat.IDENTITY, (3, 1)), rec)


@pytest.mark.parametrize(("kind", "has_roll_pitch"), [("px4", True), ("estimate", True),
                                                      ("broad", False), ("truth", False)])
def test_roll_pitch_reported_for_estimate_references(kind: str, has_roll_pitch: bool) -> None:
    reference = random_orientations(30)
    estimate = quat.multiply(world_rotation([1, 0, 0], 0.01, 30), reference)
    scores = metrics.evaluate_trial(estimate, recording(reference, kind=kind))
    assert (scores.roll_rms_deg is not None) == has_roll_pitch


# --- 9D: BROAD's heading and total error (broad_utils.calculateHeadingError / TotalError) ---


@pytest.mark.parametrize("heading", [0.1, -0.7, 2.5])
@pytest.mark.parametrize("tilt", [0.0, 0.3, 1.2])
def test_heading_and_total_of_a_known_world_error(heading: float, tilt: float) -> None:
    # e = q_z(α) ⊗ q_x(β): e_w = cos(α/2)cos(β/2), e_z = sin(α/2)cos(β/2), so
    # heading 2·arctan(|e_z/e_w|) = |α|, inclination β, total 2·arccos(cos(α/2)cos(β/2)).
    reference = random_orientations(40)
    offset = quat.multiply(world_rotation([0, 0, 1], heading, 40),
                           world_rotation([1, 0, 0], tilt, 40))
    estimate = quat.multiply(offset, reference)
    np.testing.assert_allclose(metrics.heading_error(estimate, reference), abs(heading),
                               atol=1e-9)
    np.testing.assert_allclose(metrics.inclination_error(estimate, reference), tilt, atol=1e-7)
    total = 2.0 * math.acos(math.cos(heading / 2) * math.cos(tilt / 2))
    np.testing.assert_allclose(metrics.total_error(estimate, reference), total, atol=1e-7)
    np.testing.assert_allclose(metrics.heading_error(-estimate, reference), abs(heading),
                               atol=1e-9)  # the sign of a quaternion does not matter


def test_constant_heading_offset_counts_in_full() -> None:
    """broad_utils aligns no heading frame for 9D: a constant 30° offset of the whole estimate
    is a 30° heading and total RMSE (an alignment, e.g. removing the mean heading error,
    would give 0), and no inclination error."""
    reference = random_orientations(60)
    estimate = quat.multiply(world_rotation([0, 0, 1], math.radians(30.0), 60), reference)
    scores = metrics.evaluate_trial(estimate, recording(reference), heading=True)
    assert scores.heading_rmse_deg == pytest.approx(30.0, abs=1e-9)
    assert scores.total_rmse_deg == pytest.approx(30.0, abs=1e-9)
    assert scores.inclination_rmse_deg == pytest.approx(0.0, abs=1e-5)
    plain = metrics.evaluate_trial(estimate, recording(reference))  # 6D: not scored
    assert plain.heading_rmse_deg is None and "heading_rmse_deg" not in plain.as_dict()


def test_heading_rmse_over_motion_phases_nan_rows_and_half_turn() -> None:
    n = 8
    reference = np.tile(quat.IDENTITY, (n, 1))
    angles = np.array([90.0, 10.0, 20.0, -10.0, 20.0, 90.0, 180.0, 0.0])
    estimate = quat.from_axis_angle(np.tile([0.0, 0.0, 1.0], (n, 1)), np.radians(angles))
    estimate[7] = np.nan
    movement = np.array([0, 1, 1, 1, 1, 0, 0, 1], dtype=bool)
    scores = metrics.evaluate_trial(estimate, recording(reference, movement), heading=True)
    # |10|, 20, |−10|, 20 over the motion phase (90° outside it, NaN row 7 left out)
    assert scores.heading_rmse_deg == pytest.approx(math.sqrt((100 + 400 + 100 + 400) / 4))
    assert scores.total_rmse_deg == pytest.approx(scores.heading_rmse_deg)
    error = np.degrees(metrics.heading_error(estimate, reference))
    assert error[6] == pytest.approx(180.0) and np.isnan(error[7])  # e_w = 0: arctan(∞)

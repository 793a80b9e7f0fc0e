"""Attitude error metrics against a reference, vectorised over samples, ROS-free.

BROAD's metrics (Laidig et al. 2021, "BROAD—A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7); reproduced from its ``example_code/broad_utils.py``, github.com/dlaidig/
broad: ``calculateErrorQuatEarth``, ``calculateInclinationError``, ``calculateHeadingError``,
``calculateTotalError``, ``rmse``). With both quaternions sensor → world (w, x, y, z), each
normalised, the error quaternion ``e = q_est ⊗ q_ref⁻¹`` (normalised again) is a rotation in
the world frame, and (rad):

* inclination (the 6D metric): ``2·arccos(clip(√(e_w² + e_z²), 0, 1))``, the tilt left after
  taking out a rotation about the vertical ``z``: a pure heading offset gives 0, a tilt of θ
  about a horizontal axis gives θ;
* heading (9D): ``2·arctan(|e_z / e_w|)``, the rotation about the vertical (π where e_w = 0);
* total (9D): ``2·arccos(clip(|e_w|, 0, 1))``, the whole rotation angle of ``e``.

Heading frame: ``broad_utils`` aligns nothing for 9D. ``e`` is taken as it is, so the estimate
must already be in the reference's ENU world frame (BROAD: ``y`` = magnetic north); a constant
heading offset counts in full. The one alignment of BROAD's example code is in
``process_data.py``, on the *estimate*: Madgwick's / Mahony's earth frame (``x`` north) is
turned into ENU by ``q_z(90°) ⊗ q``. Ours and VQF's 9D outputs are ENU with ``y`` = magnetic
north already (declination 0), so nothing is aligned here either. For the 6D inclination the
heading frame does not matter.

Roll/pitch differences (for references that are an estimate from the same IMU, e.g. PX4's own
EKF2 or a MAVROS ``imu/data``, not truth: ``Recording.reference_is_estimate``) compare the
ZYX Euler roll and pitch (:func:`attitude_estimator.core.quaternion.to_euler`), which do not depend
on heading either; differences are wrapped to (−180°, 180°].

All errors are NaN where the estimate or the reference is missing (NaN) and are left out of
the root-mean-square values.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording


def _valid_rows(*quaternions: np.ndarray) -> np.ndarray:
    """(N,) bool: rows where every given (N, 4) array is finite and non-zero."""
    ok = np.ones(len(quaternions[0]), dtype=bool)
    for q in quaternions:
        ok &= np.all(np.isfinite(q), axis=1) & (np.einsum("ij,ij->i", q, q) > 0.0)
    return ok


def error_quaternion(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-sample world-frame error ``e = q_est ⊗ q_ref⁻¹`` (both normalised, ``e`` too), as
    ``broad_utils.calculateErrorQuatEarth``.

    Args:
        estimate, reference: (N, 4) quaternions (w, x, y, z), sensor → world; need not be
            exactly unit; NaN rows allowed.

    Returns:
        (N, 4) unit quaternions, NaN rows where either input row is missing.
    """
    estimate = np.asarray(estimate, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    if estimate.shape != reference.shape or estimate.ndim != 2 or estimate.shape[1] != 4:
        raise ValueError(f"need two (N, 4) arrays, got {estimate.shape} and {reference.shape}")
    ok = _valid_rows(estimate, reference)
    e = np.full(estimate.shape, np.nan)
    if ok.any():
        q_est, q_ref = quat.normalise(estimate[ok]), quat.normalise(reference[ok])
        e[ok] = quat.normalise(quat.multiply(q_est, quat.conjugate(q_ref)))
    return e


def _inclination(e: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))


def _heading(e: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return 2.0 * np.arctan(np.abs(e[:, 3] / e[:, 0]))


def _total(e: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return 2.0 * np.arccos(np.clip(np.abs(e[:, 0]), 0.0, 1.0))


def inclination_error(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-sample inclination error, rad: ``2·arccos(clip(√(e_w² + e_z²), 0, 1))`` of
    :func:`error_quaternion`; (N,) in [0, π], NaN where either row is missing."""
    return _inclination(error_quaternion(estimate, reference))


def heading_error(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-sample heading error, rad: ``2·arctan(|e_z / e_w|)`` of :func:`error_quaternion`
    (no heading alignment: module doc); (N,) in [0, π] (π where ``e_w = 0``), NaN where
    either row is missing."""
    return _heading(error_quaternion(estimate, reference))


def total_error(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-sample total error, rad: ``2·arccos(clip(|e_w|, 0, 1))`` of
    :func:`error_quaternion`, the whole rotation angle; (N,) in [0, π], NaN where missing."""
    return _total(error_quaternion(estimate, reference))


def roll_pitch_difference(
    estimate: np.ndarray, reference: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ``(roll_est − roll_ref, pitch_est − pitch_ref)``, rad, wrapped to (−π, π];
    NaN where either row is missing."""
    estimate = np.asarray(estimate, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    ok = _valid_rows(estimate, reference)
    d_roll = np.full(len(estimate), np.nan)
    d_pitch = np.full(len(estimate), np.nan)
    if ok.any():
        roll_e, pitch_e, _ = quat.to_euler(estimate[ok])
        roll_r, pitch_r, _ = quat.to_euler(reference[ok])
        d_roll[ok] = _wrap(np.asarray(roll_e) - roll_r)
        d_pitch[ok] = _wrap(np.asarray(pitch_e) - pitch_r)
    return d_roll, d_pitch


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Wrap to (−π, π]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def rms(values: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root mean square of the finite ``values`` (inside ``mask`` if given); NaN if none."""
    values = np.asarray(values, dtype=np.float64)
    keep = np.isfinite(values) if mask is None else np.isfinite(values) & mask
    if not keep.any():
        return float("nan")
    return float(np.sqrt(np.mean(values[keep] ** 2)))


@dataclass
class TrialMetrics:
    """Errors of one estimate against a recording's reference (angles in degrees).

    Attributes:
        inclination_rmse_deg: RMS inclination error over scored samples.
        samples: IMU samples in the recording (= estimate rows).
        scored_samples: samples that entered the RMS (in ``movement``, both quaternions valid).
        coverage: ``scored_samples`` / samples inside ``movement``.
        roll_rms_deg, pitch_rms_deg: RMS roll / pitch difference (estimate references only:
            PX4, ``Imu`` orientation).
        roll_pitch_rms_deg: ``√(mean(Δroll² + Δpitch²) / 2)`` (estimate references only).
        heading_rmse_deg, total_rmse_deg: BROAD's heading / total RMSE over the same samples
            (9D only: ``None`` unless scored with ``heading=True``).
    """

    inclination_rmse_deg: float
    samples: int
    scored_samples: int
    coverage: float
    roll_rms_deg: float | None = None
    pitch_rms_deg: float | None = None
    roll_pitch_rms_deg: float | None = None
    heading_rmse_deg: float | None = None
    total_rmse_deg: float | None = None

    def as_dict(self) -> dict:
        """Plain dict without the ``None`` entries (for JSON)."""
        return {k: v for k, v in asdict(self).items() if v is not None}


def score_mask(recording: Recording) -> np.ndarray:
    """(N,) bool: samples that count (``movement``, or all if the recording has none)."""
    if recording.movement is None:
        return np.ones(len(recording), dtype=bool)
    return np.asarray(recording.movement, dtype=bool)


def evaluate_trial(estimate: np.ndarray, recording: Recording, heading: bool = False
                   ) -> TrialMetrics:
    """Score an (N, 4) estimate (w, x, y, z, sensor → ENU) against ``recording.reference``;
    with ``heading`` (a 9D estimate: magnetometer used) also BROAD's heading and total RMSE.

    Raises:
        ValueError: the recording has no reference or the shapes differ.
    """
    if recording.reference is None:
        raise ValueError(f"{recording.name}: recording has no reference attitude")
    estimate = np.asarray(estimate, dtype=np.float64)
    if estimate.shape != recording.reference.shape:
        raise ValueError(
            f"{recording.name}: estimate {estimate.shape} vs reference {recording.reference.shape}"
        )
    mask = score_mask(recording)
    e = error_quaternion(estimate, recording.reference)  # once, for every metric below
    error = _inclination(e)
    scored = mask & np.isfinite(error)
    result = TrialMetrics(
        inclination_rmse_deg=float(np.degrees(rms(error, mask))),
        samples=len(recording),
        scored_samples=int(scored.sum()),
        coverage=float(scored.sum() / max(int(mask.sum()), 1)),
    )
    if heading:
        result.heading_rmse_deg = float(np.degrees(rms(_heading(e), mask)))
        result.total_rmse_deg = float(np.degrees(rms(_total(e), mask)))
    if recording.reference_is_estimate:
        d_roll, d_pitch = roll_pitch_difference(estimate, recording.reference)
        both = np.concatenate([d_roll[mask], d_pitch[mask]])
        result.roll_rms_deg = float(np.degrees(rms(d_roll, mask)))
        result.pitch_rms_deg = float(np.degrees(rms(d_pitch, mask)))
        result.roll_pitch_rms_deg = float(np.degrees(rms(both)))
    return result

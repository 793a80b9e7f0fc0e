"""Attitude error metrics against a reference, vectorised over samples, ROS-free.

Inclination error (BROAD's 6D metric, Laidig et al. 2021): with both quaternions sensor → world
(w, x, y, z), the error quaternion ``e = q_est ⊗ q_ref⁻¹`` is a rotation in the world frame.
Splitting it into a rotation about the vertical ``z`` (heading, unobservable without a
magnetometer) and the rest, the remaining tilt angle is ``2·arccos(√(e_w² + e_z²))`` (rad):
a pure heading offset gives 0, a tilt of θ about a horizontal axis gives θ.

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


def inclination_error(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-sample inclination error, rad: ``2·arccos(√(e_w² + e_z²))``, ``e = q_est ⊗ q_ref⁻¹``.

    Args:
        estimate, reference: (N, 4) quaternions (w, x, y, z), sensor → world; need not be
            exactly unit (both are normalised); NaN rows allowed.

    Returns:
        (N,) error in [0, π], NaN where either row is missing.
    """
    estimate = np.asarray(estimate, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    if estimate.shape != reference.shape or estimate.ndim != 2 or estimate.shape[1] != 4:
        raise ValueError(f"need two (N, 4) arrays, got {estimate.shape} and {reference.shape}")
    ok = _valid_rows(estimate, reference)
    error = np.full(len(estimate), np.nan)
    if ok.any():
        q_est, q_ref = quat.normalise(estimate[ok]), quat.normalise(reference[ok])
        e = quat.multiply(q_est, quat.conjugate(q_ref))
        error[ok] = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    return error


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
    """

    inclination_rmse_deg: float
    samples: int
    scored_samples: int
    coverage: float
    roll_rms_deg: float | None = None
    pitch_rms_deg: float | None = None
    roll_pitch_rms_deg: float | None = None

    def as_dict(self) -> dict:
        """Plain dict without the ``None`` entries (for JSON)."""
        return {k: v for k, v in asdict(self).items() if v is not None}


def score_mask(recording: Recording) -> np.ndarray:
    """(N,) bool: samples that count (``movement``, or all if the recording has none)."""
    if recording.movement is None:
        return np.ones(len(recording), dtype=bool)
    return np.asarray(recording.movement, dtype=bool)


def evaluate_trial(estimate: np.ndarray, recording: Recording) -> TrialMetrics:
    """Score an (N, 4) estimate (w, x, y, z, sensor → ENU) against ``recording.reference``.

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
    error = inclination_error(estimate, recording.reference)
    scored = mask & np.isfinite(error)
    result = TrialMetrics(
        inclination_rmse_deg=float(np.degrees(rms(error, mask))),
        samples=len(recording),
        scored_samples=int(scored.sum()),
        coverage=float(scored.sum() / max(int(mask.sum()), 1)),
    )
    if recording.reference_is_estimate:
        d_roll, d_pitch = roll_pitch_difference(estimate, recording.reference)
        both = np.concatenate([d_roll[mask], d_pitch[mask]])
        result.roll_rms_deg = float(np.degrees(rms(d_roll, mask)))
        result.pitch_rms_deg = float(np.degrees(rms(d_pitch, mask)))
        result.roll_pitch_rms_deg = float(np.degrees(rms(both)))
    return result

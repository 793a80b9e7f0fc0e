"""Put a quaternion series (a reference attitude, captured estimates) onto the IMU stamps.

Stamps are integer nanoseconds (as bags and PX4 logs hold them), so matching is exact:

* :func:`match_exact` — the same stamp or nothing (BROAD bags, whose reference shares the IMU
  clock; estimates captured from a replay);
* :func:`interpolate_reference` — slerp between the two neighbouring samples (PX4's EKF2
  attitude at its own rate), used alike for PX4 bags and for PX4 ``.ulg`` logs;
* :func:`shift_reference` — a recording whose reference is moved earlier in time by its lag
  behind the gyro (re-stamped, then interpolated to the IMU stamps again).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording, stamp_order

MAX_REFERENCE_GAP = 1.0  # s: no interpolation across longer reference dropouts


def match_exact(stamps_ns: np.ndarray, ref_ns: np.ndarray, ref_q: np.ndarray) -> np.ndarray:
    """(N, 4) ``ref_q`` rows at exactly the stamps ``stamps_ns`` (ns); NaN rows where none.

    Args:
        stamps_ns: (N,) int64 target stamps, ns.
        ref_ns: (M,) int64 stamps of ``ref_q``, ns, any order.
        ref_q: (M, 4) quaternions (w, x, y, z).
    """
    out = np.full((len(stamps_ns), 4), np.nan)
    if len(ref_ns) == 0:
        return out
    order = np.argsort(ref_ns, kind="stable")
    ref_ns, ref_q = ref_ns[order], ref_q[order]
    idx = np.clip(np.searchsorted(ref_ns, stamps_ns), 0, len(ref_ns) - 1)
    hit = ref_ns[idx] == stamps_ns
    out[hit] = ref_q[idx[hit]]
    return out


def interpolate_reference(
    stamps_ns: np.ndarray, ref_ns: np.ndarray, ref_q: np.ndarray
) -> np.ndarray:
    """(N, 4) reference slerped to the IMU stamps ``stamps_ns`` (ns).

    For ``t_i ≤ t < t_{i+1}``: ``q(t) = q_i ⊗ exp(u · log(q_i⁻¹ ⊗ q_{i+1}))`` with
    ``u = (t − t_i)/(t_{i+1} − t_i)``, the shorter arc (``q_{i+1}`` sign-flipped if needed).
    NaN outside ``[t_0, t_last]`` and strictly inside gaps ``t_{i+1} − t_i > MAX_REFERENCE_GAP``.
    Non-finite or near-zero reference rows are dropped first, then equal stamps (first kept).
    """
    out = np.full((len(stamps_ns), 4), np.nan)
    ok = np.all(np.isfinite(ref_q), axis=1) & (np.linalg.norm(ref_q, axis=1) > 0.5)
    ref_ns, ref_q = ref_ns[ok], ref_q[ok]
    if len(ref_ns) == 0:
        return out
    first = stamp_order(ref_ns)
    ref_ns, ref_q = ref_ns[first], quat.normalise(ref_q[first])
    if len(ref_ns) == 1:
        out[stamps_ns == ref_ns[0]] = ref_q[0]
        return out
    inside = (stamps_ns >= ref_ns[0]) & (stamps_ns <= ref_ns[-1])
    t = stamps_ns[inside]
    i = np.clip(np.searchsorted(ref_ns, t, side="right") - 1, 0, len(ref_ns) - 2)
    span = ref_ns[i + 1] - ref_ns[i]
    u = ((t - ref_ns[i]) / span)[:, None]
    q0, q1 = ref_q[i], ref_q[i + 1]
    q1 = np.where((np.sum(q0 * q1, axis=1) < 0)[:, None], -q1, q1)
    delta = quat.log(quat.multiply(quat.conjugate(q0), q1))
    q = quat.normalise(quat.multiply(q0, quat.exp(u * delta)))
    on_sample = (t == ref_ns[i]) | (t == ref_ns[i + 1])
    q[(span > MAX_REFERENCE_GAP * 1e9) & ~on_sample] = np.nan
    out[inside] = q
    return out


def shift_reference(recording: Recording, lag: float) -> Recording:
    """``recording`` with its reference moved ``lag`` s earlier: a reference that shows at
    stamp ``t`` the attitude of ``t − lag`` (it lags the gyro by ``lag``) is re-stamped to
    ``t − lag`` and slerped to the IMU stamps again (:func:`interpolate_reference`).

    The reference samples are taken at their own stamps (``reference_stamps_ns``) when the
    recording has them, else the finite rows of ``reference`` at the IMU stamps (rounded to
    the nanosecond when the recording has float times only). Every other field is unchanged;
    ``lag = 0`` returns ``recording`` itself.

    Raises:
        ValueError: the recording has no reference.
    """
    if recording.reference is None:
        raise ValueError(f"{recording.name}: no reference to shift")
    if lag == 0.0:
        return recording
    target = (recording.stamps_ns if recording.stamps_ns is not None
              else np.round(recording.stamps * 1e9).astype(np.int64))
    if recording.reference_stamps_ns is not None:
        ref_ns, ref_q = recording.reference_stamps_ns, recording.reference_samples
    else:
        finite = np.all(np.isfinite(recording.reference), axis=1)
        ref_ns, ref_q = target[finite], recording.reference[finite]
    shifted = ref_ns - np.int64(round(lag * 1e9))
    changes = {"reference": interpolate_reference(target, shifted, ref_q)}
    if recording.reference_stamps_ns is not None:
        changes["reference_stamps_ns"] = shifted
    return dataclasses.replace(recording, **changes)

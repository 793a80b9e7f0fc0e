"""Exact orientation of synthetic motions, vectorised.

``q_{k+1} = q_k ⊗ exp(½ ω_k Δt_k)`` chained over a fine grid is what
:func:`attitude_estimator.core.quaternion.integrate_exponential_batch` computes one step at a
time in Python (seconds for the 10⁵ steps of a test's truth). The chain is an inclusive scan
of the associative Hamilton product, done here in ⌈log₂ N⌉ vectorised passes (Hillis–Steele):
the same product of the same step quaternions, grouped differently, so equal to the core's to
rounding (``test_helpers.py`` checks it to 1e-12).
"""

from __future__ import annotations

import numpy as np

from attitude_estimator.core import quaternion as quat


def chain(steps: np.ndarray) -> np.ndarray:
    """``(N, 4)`` running products ``s₀ ⊗ s₁ ⊗ … ⊗ s_k`` of the unit quaternions ``steps``."""
    q = np.array(steps, dtype=np.float64)
    shift = 1
    while shift < len(q):
        q[shift:] = quat.multiply(q[:-shift], q[shift:])  # right side: the later steps
        shift *= 2
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def integrate_exponential(q0: np.ndarray, omegas: np.ndarray, dts: np.ndarray) -> np.ndarray:
    """As ``quaternion.integrate_exponential_batch(q0, omegas, dts)``: row ``k`` the
    orientation after step ``k``, vectorised."""
    steps = quat.exp(0.5 * np.asarray(omegas, dtype=np.float64) * np.asarray(dts)[:, None])
    return chain(np.vstack([quat.normalise(q0), steps]))[1:]

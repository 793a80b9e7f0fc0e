"""World frames of the output orientation: one table, set once on the estimator.

The estimator's state is always ENU (REP-103: x east, y north, z up; gravity reaction along
+z). A world frame ``W`` is one entry of :data:`WORLD_FRAMES` holding the rotation
``r = q_{W←ENU}``; the reported orientation is ``q_{W←S} = r ⊗ q_{ENU←S}`` and the world-frame
error covariance is ``C_W = R(r) C_ENU R(r)ᵀ``. Adding a frame (e.g. NWU: ``r`` = 90° about
z, ``(√½, 0, 0, −√½)``) is one entry here; the parameter's choices, the node, the batch API and
the evaluation all read this table. :func:`world_frame` raises on a name that is not in it.
``yaw_offset`` turns the output about the frame's own z (:meth:`WorldFrame.turned`): the
estimator reports in ``world_frame(world_frame).turned(yaw_offset)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from attitude_estimator.core.scalar import multiply

_SQRT_HALF = math.sqrt(0.5)


def _rotation_matrix(w: float, x: float, y: float, z: float) -> NDArray[np.float64]:
    """R(q) of a unit quaternion (w, x, y, z): ``v ↦ q v q*``."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class WorldFrame:
    """One output world frame: ``from_enu`` = ``r = q_{W←ENU}`` (w, x, y, z), unit."""

    name: str
    description: str
    from_enu: tuple[float, float, float, float]
    matrix: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        matrix = _rotation_matrix(*self.from_enu)
        for exact in (-1.0, 0.0, 1.0):  # axis permutations exactly (√½² is not exactly ½)
            matrix[np.abs(matrix - exact) < 1e-12] = exact
        object.__setattr__(self, "matrix", matrix)

    @property
    def is_enu(self) -> bool:
        """True when the frame is ENU itself (the state is reported unchanged)."""
        return self.from_enu == (1.0, 0.0, 0.0, 0.0)

    def orientation(self, w: float, x: float, y: float, z: float
                    ) -> tuple[float, float, float, float]:
        """``r ⊗ q`` for one sensor → ENU quaternion (scalar maths; ENU returns ``q`` as is)."""
        if self.is_enu:
            return (w, x, y, z)
        rw, rx, ry, rz = self.from_enu
        return multiply(rw, rx, ry, rz, w, x, y, z)

    def orientations(self, q_enu: NDArray[np.float64]) -> NDArray[np.float64]:
        """``r ⊗ q`` row-wise for (N, 4) sensor → ENU quaternions (NaN rows stay NaN)."""
        q = np.asarray(q_enu, dtype=float)
        if self.is_enu:
            return q
        return np.stack(self.orientation(*q.T), axis=-1)

    def orientations_to_enu(self, q_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """The inverse of :meth:`orientations`: ``r* ⊗ q`` row-wise."""
        q = np.asarray(q_world, dtype=float)
        if self.is_enu:
            return q
        rw, rx, ry, rz = self.from_enu
        inverse = WorldFrame(self.name, self.description, (rw, -rx, -ry, -rz))
        return inverse.orientations(q)

    def turned(self, yaw: float) -> WorldFrame:
        """This frame with the output turned by ``yaw`` (rad) about its own z axis
        (``yaw_offset``): ``r' = R_z(yaw) ⊗ r``, ``R_z(yaw) = (cos ½yaw, 0, 0, sin ½yaw)``;
        ``yaw == 0`` returns the frame itself."""
        if yaw == 0.0:
            return self
        c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        rw, rx, ry, rz = self.from_enu
        return WorldFrame(self.name, f"{self.description}, turned by {yaw:g} rad about z",
                          (c * rw - s * rz, c * rx - s * ry, c * ry + s * rx, c * rz + s * rw))

    def covariance(self, cov_enu: NDArray[np.float64]) -> NDArray[np.float64]:
        """``R C Rᵀ`` for one 3×3 world-frame covariance or a stack (N, 3, 3) (rad²)."""
        if self.is_enu:
            return cov_enu
        return self.matrix @ cov_enu @ self.matrix.T


WORLD_FRAMES: dict[str, WorldFrame] = {
    frame.name: frame for frame in (
        WorldFrame("enu", "REP-103 east-north-up", (1.0, 0.0, 0.0, 0.0)),
        WorldFrame("ned", "north-east-down (aerospace, PX4/ArduPilot)",
                   (0.0, _SQRT_HALF, _SQRT_HALF, 0.0)),
    )
}
"""Every supported world frame by parameter value."""


def world_frame(name: str) -> WorldFrame:
    """The :class:`WorldFrame` called ``name``; ``ValueError`` if there is none."""
    try:
        return WORLD_FRAMES[name]
    except KeyError:
        raise ValueError(f"unknown world frame {name!r} (known: "
                         f"{', '.join(WORLD_FRAMES)})") from None

"""Shock and sustained-acceleration episodes, taken out of the gravity low-pass.

A sample whose specific-force norm deviates from ``g`` by more than ``shock_threshold`` opens
an episode. While it lasts, the velocity change ``v = ∫ (a_w − ĝ₀) dt`` (world frame, m/s,
``ĝ₀`` = the low-passed gravity before the episode) is integrated over every sample, and the
episode's shock samples (their deviation ``a_w − ĝ₀``) also drive a copy of the gravity
low-pass, the episode's *response*.

* Motion that averages out (handheld shaking, taps, vibration) brings ``v`` back: once
  ``|v| < ¼ shock_max_velocity`` the episode closes and its samples stay in the low-pass.
* If ``|v|`` is still above ``shock_max_velocity`` :data:`QUIET_TIME` s after the last shock
  sample, the episode was a sustained acceleration: its response joins the *rejected* one,
  which is subtracted from the gravity measurement and decays like the low-pass itself.
* Corrections wait (``hold``) while an open episode has ``|v| ≥ shock_max_velocity``.

Episodes in between close and keep their samples. The estimator rotates both responses with
its corrections, exactly like the low-pass stages (:meth:`ShockEpisodes.rotate`).
"""

from __future__ import annotations

from attitude_estimator.core.interval import LowPass, low_pass_step
from attitude_estimator.core.scalar import rotate

QUIET_TIME = 0.25
"""s without shock samples before an open episode is judged."""
DECAYED = 1e-8
"""(m/s²)²: a rejected response whose squared size falls below this is dropped."""


class ShockEpisodes:
    """Episode tracker of the gravity low-pass (see module docstring)."""

    def __init__(self, threshold: float, max_velocity: float) -> None:
        self.configure(threshold, max_velocity)
        self.restart()

    def configure(self, threshold: float, max_velocity: float) -> None:
        """``threshold`` = ``||a| − g|`` (m/s²) opening an episode; ``max_velocity`` (m/s)."""
        self.threshold = threshold
        self._sustained_v2 = max_velocity ** 2
        self._settled_v2 = self._sustained_v2 / 16.0

    def restart(self) -> None:
        """No episode open, nothing rejected (on reset and re-alignment)."""
        self.in_episode = False
        self.hold = False
        self.episode: LowPass | None = None
        self.rejected: LowPass | None = None
        self._velocity = (0.0, 0.0, 0.0)
        self._quiet = 0.0
        self._reference = (0.0, 0.0, 0.0)

    def step(self, shock: bool, awx: float, awy: float, awz: float, dt: float, k: float,
             averaging: bool, gx: float, gy: float, gz: float, feedback: float) -> None:
        """One sample while ``shock`` or an episode is open: world-frame specific force
        ``a_w`` (m/s²), ``dt`` (s), the low-pass gain ``k`` / ``averaging`` / ``feedback`` κ of
        this sample (:func:`.interval.low_pass_step`) and the low-passed gravity ``(gx, gy,
        gz)`` after it (the episode reference when it opens)."""
        if not self.in_episode:
            self.in_episode = True
            self._velocity = (0.0, 0.0, 0.0)
            self._quiet = 0.0
            self._reference = (gx, gy, gz)  # gravity before the episode
        rx, ry, rz = self._reference
        ex = awx - rx
        ey = awy - ry
        ez = awz - rz
        vx, vy, vz = self._velocity
        vx += ex * dt
        vy += ey * dt
        vz += ez * dt
        self._velocity = (vx, vy, vz)
        v2 = vx * vx + vy * vy + vz * vz
        if shock:
            self.episode = low_pass_step(self.episode, k, averaging, ex, ey, ez, feedback)
            self._quiet = 0.0
        else:
            self.episode = low_pass_step(self.episode, k, averaging, 0.0, 0.0, 0.0, feedback)
            self._quiet += dt
            if v2 < self._settled_v2:
                self.in_episode = False
                self.episode = None
            elif self._quiet >= QUIET_TIME:
                if v2 >= self._sustained_v2:
                    old = self.rejected
                    new = self.episode
                    self.rejected = new if old is None else LowPass(
                        *(u + w for u, w in zip(old, new, strict=True)))
                self.in_episode = False
                self.episode = None
        self.hold = self.in_episode and v2 >= self._sustained_v2

    def decay(self, k: float, averaging: bool, feedback: float) -> None:
        """Let the rejected response decay like the low-pass (same ``k``, ``averaging`` and
        ``feedback`` κ; call while it exists)."""
        d = self.rejected = low_pass_step(self.rejected, k, averaging, 0.0, 0.0, 0.0, feedback)
        if (d.x1 * d.x1 + d.y1 * d.y1 + d.z1 * d.z1 + d.x2 * d.x2 + d.y2 * d.y2
                + d.z2 * d.z2) < DECAYED:
            self.rejected = None

    def gravity(self, gravity: LowPass) -> tuple[float, float, float]:
        """The gravity measurement: the low-pass output without the rejected response."""
        d = self.rejected
        if d is None:
            return (gravity.x2, gravity.y2, gravity.z2)
        return (gravity.x2 - d.x2, gravity.y2 - d.y2, gravity.z2 - d.z2)

    def rotate(self, stage1: tuple[float, float, float, float],
               stage2: tuple[float, float, float, float]) -> None:
        """Rotate both responses' stages by the correction quaternions of the low-pass."""
        d = self.rejected
        if d is not None:
            self.rejected = LowPass(*rotate(*stage1, d.x1, d.y1, d.z1),
                                    *rotate(*stage2, d.x2, d.y2, d.z2))
        e = self.episode
        if e is not None:
            self.episode = LowPass(*rotate(*stage1, e.x1, e.y1, e.z1),
                                   *rotate(*stage2, e.x2, e.y2, e.z2))

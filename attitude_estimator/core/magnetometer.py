"""Magnetometer: what depends on the field alone (disturbance detection, latency, status).

ROS-free, pure-Python scalar maths, one call per magnetometer sample. The estimator's
:mod:`.heading` matches each sample to the state by stamp, rotates it into the world frame and
turns the trusted samples into one heading measurement of the EKF per correction interval;
this module holds the parts that only look at the world-frame field.

Units and frames
----------------
Field in tesla (``sensor_msgs/MagneticField``), sensor frame, the IMU's axes. The hard-iron
offset ``(mag_bias_x, mag_bias_y, mag_bias_z)`` (T) is subtracted first. ``declination`` D
(rad, positive east) is the azimuth of magnetic north east of true north; after it the state's
world y axis is true north, so the expected azimuth of the horizontal field, measured from
world +y towards +x (clockwise seen from above), is ``α₀ = D`` (:func:`expected_azimuth`). A
``yaw_offset`` ψ₀ (imu_filter_madgwick's name, the output frame turned about z for every
orientation, ``R_z(ψ₀) ⊗ q``) then puts the field at ``D − ψ₀`` in the published frame.

Disturbance detection (after VQF, Laidig & Seel 2023)
----------------------------------------------------
Per sample the norm ``|m|`` and the dip ``δ = −asin(m_w,z / |m|)`` of the world-frame field
(both independent of the heading) are low-passed with ``mag_current_tau``
(:class:`DisturbanceDetector`):

* first reference: the first field whose (norm, dip) stays within the thresholds of its own
  running value for ``mag_min_undisturbed_time`` (no motion needed; this is when the heading is
  first aligned);
* *disturbed* while ``||m| − n_ref| > mag_norm_threshold · n_ref`` or ``|δ − δ_ref| >
  mag_dip_threshold``; *trusted* again after ``mag_min_undisturbed_time`` inside both; while
  trusted the reference follows the field with ``mag_reference_tau``;
* new field: a candidate (norm, dip) follows the field while it stays within the thresholds of
  it. It becomes the reference once it has been steady for ``mag_new_time`` of *rotation*
  (counted only while the rate exceeds ``mag_new_min_rate``: a field that rotates with the body,
  a magnet on the board, changes its world-frame dip as the body turns and cannot pass), or for
  ``mag_new_time`` of any motion after ``mag_max_rejection_time`` of continuous rejection.

Unlike VQF a disturbed field is never fused, however long the rejection lasts (VQF falls back
to half its gain): the heading is carried by the gyro and its variance grows honestly.

Magnetometer latency (:class:`LatencyEstimator`)
------------------------------------------------
A field measured ``L`` late but rotated with the orientation at its stamp reads
``m_w ≈ m_w,true + L u`` with ``u = ω_w × m_w`` (``ω_w`` the world-frame rate). A high-pass
(:data:`LATENCY_HIGH_PASS_TAU`) on both removes the slowly varying true field; ``L̂`` is the
least-squares coefficient ``Σ hp(m_w)·hp(u) / Σ |hp(u)|²`` over trusted samples (at most one
per :data:`LATENCY_PERIOD`), forgotten over :data:`LATENCY_MEMORY`, applied (clipped to
``[0, LATENCY_MAX]``) once its standard error is below :data:`LATENCY_STANDARD_ERROR`; until
then ``mag_latency``.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

from attitude_estimator.core.parameters import EstimatorParameters

LATENCY_HIGH_PASS_TAU = 1.0
"""s: high-pass of the latency regression (removes the slowly varying true field)."""
LATENCY_MEMORY = 100.0
"""s: forgetting time of the latency regression's sums."""
LATENCY_STANDARD_ERROR = 0.002
"""s: the online latency is applied once its standard error is below this."""
LATENCY_MAX = 0.05
"""s: largest latency the online estimate may take."""
LATENCY_PERIOD = 0.01
"""s: the regression takes at most one sample per this period (100 Hz is plenty for a
parameter that changes over minutes; the rest cost nothing)."""


class MagState(str, enum.Enum):
    """What the magnetometer is doing now (``/diagnostics``); ``value`` is the text shown."""

    OFF = "off"  # use_mag (or use_ekf) is false
    MISSING = "missing"  # no sample for mag_timeout of IMU time: 6D, the gyro carries the heading
    STALE = "stale"  # samples arrive but none can be matched to the IMU by stamp
    INVALID = "invalid"  # samples arrive but fail the checks (non-finite, zero, range, stamp)
    LEARNING = "learning"  # matched, but no reference field learnt yet (or no IMU state)
    DISTURBED = "disturbed"  # field off the learnt reference: not fused
    USED = "used"  # trusted and fused: the heading is absolute


class MagnetometerStatus(NamedTuple):
    """The magnetometer now, for diagnostics (``AttitudeEstimator.magnetometer_status()``).

    ``field_norm`` (T) and ``dip`` (rad) are the low-passed current world-frame field,
    ``reference_norm`` / ``reference_dip`` the learnt reference (NaN before any), ``latency``
    (s) the magnetometer latency applied, ``fusions`` the heading updates so far,
    ``innovation`` (rad) the last heading innovation, ``counts`` the
    :class:`~.outcome.MagOutcome` counters (a copy).
    """

    state: MagState
    field_norm: float
    dip: float
    reference_norm: float
    reference_dip: float
    latency: float
    fusions: int
    innovation: float
    counts: dict[str, int]


def expected_azimuth(params: EstimatorParameters) -> float:
    """``α₀ = declination``: azimuth (rad) of the horizontal field in the state's world frame,
    from +y (true north) towards +x (east)."""
    return params.declination


def wrap_angle(a: float) -> float:
    """``a`` (rad) wrapped to (−π, π]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


class DisturbanceDetector:
    """Learnt reference (norm, dip) and the trusted / disturbed decision (module docstring)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.configure(params)
        self.reset()

    def configure(self, p: EstimatorParameters) -> None:
        """Thresholds and time constants from validated parameters."""
        self._tau_current = p.mag_current_tau
        self._tau_reference = p.mag_reference_tau
        self._norm_threshold = p.mag_norm_threshold
        self._dip_threshold = p.mag_dip_threshold
        self._min_clean = p.mag_min_undisturbed_time
        self._new_time = p.mag_new_time
        self._new_rate2 = p.mag_new_min_rate ** 2
        self._max_rejection = p.mag_max_rejection_time

    def reset(self) -> None:
        """Nothing learnt (on an estimator reset)."""
        self.last_stamp: float | None = None
        self.norm = math.nan  # low-passed current norm (T) and dip (rad)
        self.dip = math.nan
        self.reference_norm = 0.0  # 0: no reference learnt yet
        self.reference_dip = 0.0
        self.trusted = False
        self._clean_time = 0.0  # time inside the thresholds of the reference
        self._rejection_time = 0.0  # time of continuous rejection
        self._candidate_norm = -1.0  # a steady field that may become the reference
        self._candidate_dip = 0.0
        self._candidate_rotation_time = 0.0  # its steady time while turning
        self._candidate_time = 0.0  # its steady time, any motion
        self.new_references = 0

    @property
    def learnt(self) -> bool:
        """True once a reference field exists."""
        return self.reference_norm > 0.0

    def step(self, stamp: float, norm: float, dip: float, rate2: float) -> float:
        """Feed one sample: stamp (s), field norm (T), dip (rad), squared body rate (rad/s)².

        Returns the time (s) since the previous sample (0 for the first, or a stamp that is not
        newer); :attr:`trusted` then says whether this sample may be fused.
        """
        dt = self._follow(stamp, norm, dip)
        k_ref = dt / self._tau_reference if self._tau_reference > dt else 1.0
        self._follow_candidate(dt, rate2, k_ref)
        if self.reference_norm <= 0.0:  # first reference: the first field steady long enough
            if self._candidate_time < self._min_clean:
                self.trusted = False
                return dt
            self._accept_candidate()
        self._judge(dt, k_ref)
        if self.trusted:
            self._rejection_time = 0.0
        else:  # new-field acceptance
            self._rejection_time += dt
            if self._candidate_rotation_time >= self._new_time or (
                    self._rejection_time >= self._max_rejection
                    and self._candidate_time >= self._new_time):
                self._accept_candidate()
        return dt

    def _follow(self, stamp: float, norm: float, dip: float) -> float:
        """Low-pass the current norm and dip (``mag_current_tau``); the time (s) since the last
        sample."""
        last = self.last_stamp
        if last is None:
            self.last_stamp = stamp
            self.norm = norm
            self.dip = dip
            return 0.0
        if stamp <= last:  # repeated or older stamp: counts no time
            return 0.0
        self.last_stamp = stamp
        dt = stamp - last
        k = dt / self._tau_current if self._tau_current > dt else 1.0
        self.norm += k * (norm - self.norm)
        self.dip += k * (dip - self.dip)
        return dt

    def _follow_candidate(self, dt: float, rate2: float, k_ref: float) -> None:
        """Any steady field is a candidate: it follows the current field while that stays within
        the thresholds of it (first a running mean, then the reference's τ), and counts its
        steady time, and its steady time while turning faster than ``mag_new_min_rate``."""
        n = self.norm
        d = self.dip
        cn = self._candidate_norm
        if cn > 0.0 and abs(n - cn) < self._norm_threshold * cn and abs(
                d - self._candidate_dip) < self._dip_threshold:
            self._candidate_time += dt
            if rate2 >= self._new_rate2:
                self._candidate_rotation_time += dt
            t = self._candidate_time
            kc = k_ref if t > self._tau_reference else (dt / t if t > 0.0 else 1.0)
            self._candidate_norm = cn + kc * (n - cn)
            self._candidate_dip += kc * (d - self._candidate_dip)
        else:
            self._candidate_norm = n
            self._candidate_dip = d
            self._candidate_rotation_time = 0.0
            self._candidate_time = 0.0

    def _judge(self, dt: float, k_ref: float) -> None:
        """Disturbed or trusted against the reference; a trusted field's reference follows it
        (``mag_reference_tau``)."""
        n = self.norm
        d = self.dip
        rn = self.reference_norm
        if abs(n - rn) < self._norm_threshold * rn and abs(d - self.reference_dip) < (
                self._dip_threshold):
            self._clean_time += dt
            if self._clean_time >= self._min_clean:
                self.trusted = True
                self.reference_norm = rn + k_ref * (n - rn)
                self.reference_dip += k_ref * (d - self.reference_dip)
        else:
            self._clean_time = 0.0
            self.trusted = False

    def _accept_candidate(self) -> None:
        self.reference_norm = self._candidate_norm
        self.reference_dip = self._candidate_dip
        self.trusted = True
        self._clean_time = self._min_clean
        self._rejection_time = 0.0
        self.new_references += 1


class LatencyEstimator:
    """Online magnetometer latency by least squares (module docstring)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.configure(params)
        self.reset()

    def configure(self, p: EstimatorParameters) -> None:
        """``mag_latency`` is the fixed latency, or the start value of the estimate."""
        self.enabled = p.mag_latency_estimate
        self._initial = p.mag_latency
        if not self.enabled:
            self.latency = p.mag_latency

    def reset(self) -> None:
        """Forget the regression; back to ``mag_latency``."""
        self.latency = self._initial
        """Applied latency (s)."""
        self._high_pass: tuple[float, ...] | None = None  # low-passed m_w, u and their stamp
        self.next_stamp = -math.inf
        """The regression's next sample is the first trusted one at or after this stamp (s)."""
        self._sums = (0.0, 0.0, 0.0, 0.0)  # Σ hp_m·hp_u, Σ |hp_u|², Σ |hp_m|², n (forgetting)

    def step(self, stamp: float, mx: float, my: float, mz: float,
             ux: float, uy: float, uz: float) -> None:
        """One trusted sample: uncompensated world-frame field ``m_w`` (T) and ``u = ω_w × m_w``
        (T/s) at ``stamp`` (s); updates :attr:`latency` once the estimate is confident."""
        self.next_stamp = stamp + LATENCY_PERIOD
        hp = self._high_pass
        if hp is None or stamp <= hp[6]:
            self._high_pass = (mx, my, mz, ux, uy, uz, stamp)
            return
        dt = stamp - hp[6]
        k = dt / LATENCY_HIGH_PASS_TAU if dt < LATENCY_HIGH_PASS_TAU else 1.0
        a0 = hp[0] + k * (mx - hp[0])
        a1 = hp[1] + k * (my - hp[1])
        a2 = hp[2] + k * (mz - hp[2])
        b0 = hp[3] + k * (ux - hp[3])
        b1 = hp[4] + k * (uy - hp[4])
        b2 = hp[5] + k * (uz - hp[5])
        self._high_pass = (a0, a1, a2, b0, b1, b2, stamp)
        hx, hy, hz = mx - a0, my - a1, mz - a2
        vx, vy, vz = ux - b0, uy - b1, uz - b2
        f = 1.0 - dt / LATENCY_MEMORY if dt < LATENCY_MEMORY else 0.0
        sn, sd, se, count = self._sums
        sn = f * sn + hx * vx + hy * vy + hz * vz
        sd = f * sd + vx * vx + vy * vy + vz * vz
        se = f * se + hx * hx + hy * hy + hz * hz
        count = f * count + 1.0
        self._sums = (sn, sd, se, count)
        if sd > 0.0 and count > 10.0:
            estimate = sn / sd
            # residual variance per component; the estimate's variance is that / Σ|hp_u|²
            variance = max(se - sn * estimate, 0.0) / (3.0 * count - 1.0)
            if variance <= LATENCY_STANDARD_ERROR * LATENCY_STANDARD_ERROR * sd:
                self.latency = min(LATENCY_MAX, max(0.0, estimate))

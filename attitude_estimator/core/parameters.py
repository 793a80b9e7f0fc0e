"""Estimator parameters: one frozen, validated dataclass.

Every field carries metadata ``description``, ``unit``, ``min``, ``max`` (and ``choices`` for
strings), which :meth:`EstimatorParameters.field_metadata` exposes so the ROS node can turn them
into parameter descriptors (and the YAML and README table). Construction validates every
field and raises :class:`ValueError` naming the field and the reason;
:meth:`EstimatorParameters.replace` returns a validated copy.

The defaults work for a drone IMU sampled at 200–1000 Hz (and for the BROAD handheld IMU at
285.7 Hz): they describe physical quantities (noise densities, time constants, thresholds),
not values fitted to one recording.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from attitude_estimator.core.frames import WORLD_FRAMES

STANDARD_GRAVITY = 9.80665
"""m/s², the conventional value (ISO 80000-3)."""


def _field(default: Any, description: str, unit: str = "", minimum: float | None = None,
           maximum: float | None = None, choices: tuple[str, ...] | None = None) -> Any:
    """A dataclass field with the descriptor metadata the node publishes."""
    meta = {"description": description, "unit": unit, "min": minimum, "max": maximum,
            "choices": choices}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class EstimatorParameters:
    """Configuration of :class:`attitude_estimator.core.estimator.AttitudeEstimator`.

    Bounds are inclusive. Angles are radians, rates rad/s, times seconds.
    """

    # --- mode -------------------------------------------------------------------------------
    use_ekf: bool = _field(True, "Fuse the accelerometer with an error-state EKF; "
                                 "false integrates the gyro only")
    integrator: str = _field("exponential", "Gyro integrator: 'exponential' q⊗exp(½ωΔt) "
                             "(eq 1.10) or 'first_order' q+½q⊗ωΔt normalised (eq 1.9)",
                             choices=("exponential", "first_order"))
    world_frame: str = _field("enu", "World frame of the output orientation (REP-103 ENU, "
                              "or NED)", choices=tuple(WORLD_FRAMES))
    yaw_offset: float = _field(0.0, "imu_filter_madgwick's name: rotation about the world z "
                               "axis (up in ENU, down in NED) applied to the output "
                               "orientation, q_out = R_z(yaw_offset) ⊗ r ⊗ q (e.g. a known "
                               "initial heading: without a magnetometer the heading starts at "
                               "0); the state is not turned, so the tools and the node report "
                               "alike", "rad", -2.0 * math.pi, 2.0 * math.pi)
    gyro_sampling: str = _field("instantaneous", "How the IMU samples the rate: "
                                "'instantaneous' (the rate at the stamp; the step from the "
                                "previous stamp integrates the mean of both ends) or "
                                "'interval_mean' (each sample is already the mean rate over the "
                                "interval ending at its stamp, e.g. PX4 delta angles)",
                                choices=("instantaneous", "interval_mean"))
    gyro_interpolation: str = _field("parabolic", "Rate between two instantaneous samples: "
                                     "'linear' (trapezoid, the mean of both ends) or "
                                     "'parabolic' (also the curvature through the sample "
                                     "before: exact for quadratic rates, removes the "
                                     "trapezoid's (ωΔt)²/12 error at low sample rates)",
                                     choices=("linear", "parabolic"))
    gyro_coning: bool = _field(True, "Second-order rotation of each step: add "
                               "(Δt/12) ω_k−1 × ω_k (bias-corrected) to the integrated rate, "
                               "the coning term of the rotation vector (Bortz equation; exact "
                               "to second order for a rate linear between samples; for "
                               "interval means the two-sample (1/12) Δθ_k−1 × Δθ_k). It "
                               "matters at low rates in fast rotation; `evaluate` gives it to "
                               "the peers too")
    gyro_latency: float = _field(0.004, "Delay of the IMU behind the true motion (its "
                                 "filter group delay; `evaluate` measures it against a "
                                 "reference): the output orientation is predicted this far "
                                 "ahead with the latest bias-corrected rate, "
                                 "q ⊗ exp(½ (ω_k − b) τ_lat); the internal state is not",
                                 "s", 0.0, 0.05)
    # --- time handling ----------------------------------------------------------------------
    max_dt: float = _field(0.1, "Shortest forward stamp gap that re-initialises: a confirmed "
                           "jump longer than max(max_dt, gap_intervals × the observed sample "
                           "interval) re-aligns the tilt from the accelerometer (gyro bias and "
                           "heading kept)", "s", 1e-4, 10.0)
    gap_intervals: float = _field(5.0, "A confirmed forward stamp jump longer than this many "
                                  "observed sample intervals (and longer than max_dt) "
                                  "re-initialises instead of stepping across", "", 2.0, 1000.0)
    time_jump_threshold: float = _field(1.0, "Backward stamp jump above which the estimator "
                                        "resets; smaller backward steps or equal stamps are "
                                        "dropped as stale", "s", 0.0, 1e6)
    # --- input validation -------------------------------------------------------------------
    min_accel: float = _field(0.01, "Accelerometer norm below which a sample is rejected "
                              "(zero / broken reading)", "m/s²", 0.0, 50.0)
    max_accel: float = _field(16.0 * STANDARD_GRAVITY, "Accelerometer norm above which a "
                              "sample is rejected (beyond a 16 g sensor range)", "m/s²",
                              1.0, 2000.0)
    max_rate: float = _field(35.0, "Angular-rate norm above which a sample is rejected "
                             "(beyond a 2000 °/s sensor range)", "rad/s", 0.1, 200.0)
    gravity: float = _field(STANDARD_GRAVITY, "Local gravity magnitude", "m/s²", 9.7, 9.9)
    # --- EKF noise model --------------------------------------------------------------------
    gyro_noise_density: float = _field(0.005, "Gyro angle random walk (white rate noise "
                                       "density) driving the attitude error", "rad/s/√Hz",
                                       1e-6, 1.0)
    gyro_rotation_noise: float = _field(0.005, "Attitude random walk per radian turned (about "
                                        "any axis: gyro scale-factor and misalignment "
                                        "errors grow with the rotation, not with time), "
                                        "added to the gyro noise of the tilt axes (the "
                                        "heading has heading_rotation_noise, of the same "
                                        "size, for turns about the vertical)",
                                        "rad/√rad", 0.0, 1.0)
    gyro_bias_random_walk: float = _field(2e-5, "Gyro bias random walk", "rad/s²/√Hz",
                                          0.0, 0.1)
    gyro_bias_initial_sigma: float = _field(0.05, "Initial standard deviation of each gyro "
                                            "bias component", "rad/s", 1e-6, 1.0)
    gyro_bias_max: float = _field(0.1, "Clip of each gyro bias component", "rad/s",
                                  1e-4, 2.0)
    init_tilt_sigma: float = _field(0.1, "Roll/pitch standard deviation after aligning from "
                                    "the first accelerometer sample", "rad", 1e-4, 3.2)
    accel_lowpass_tau: float = _field(3.0, "Time constant of the low-pass filter applied to "
                                      "the accelerometer rotated into the (almost inertial) "
                                      "world frame: cancels linear accelerations that average "
                                      "out", "s", 0.0, 60.0)
    accel_lowpass_damping: float = _field(math.sqrt(0.5), "Damping ratio ζ of the "
                                          "second-order gravity low-pass (poles at "
                                          "ω_c = 2ζ / accel_lowpass_tau, so its DC delay stays "
                                          "accel_lowpass_tau): 1/√2 is Butterworth (as VQF; "
                                          "half the leakage of fast linear accelerations of "
                                          "ζ = 1 at the same delay), 1 two cascaded "
                                          "first-order stages of accel_lowpass_tau / 2", "",
                                          0.5, 1.0)
    shock_threshold: float = _field(0.5, "Accelerometer-norm deviation ||a|-g| that opens a "
                                    "shock / acceleration episode", "g", 0.01, 100.0)
    shock_max_velocity: float = _field(8.0, "Velocity change of an episode (integrated "
                                       "non-gravitational acceleration) that marks a sustained "
                                       "acceleration: if it has not fallen back below a "
                                       "quarter of this within 0.25 s after the last shock "
                                       "sample, the episode's samples are taken out of the "
                                       "gravity low-pass; corrections wait while it is above "
                                       "this", "m/s", 0.0, 1000.0)
    gravity_direction_noise: float = _field(0.006, "Noise density of the filtered gravity "
                                            "direction at rest", "rad/√Hz", 1e-5, 10.0)
    gate_accel_deviation: float = _field(1.0, "Deviation ||ā|-g|/g of the mean specific "
                                         "force ā of one correction interval above which the "
                                         "gravity correction is skipped", "", 0.0, 20.0)
    innovation_gate: float = _field(3.0, "Mahalanobis distance of the gravity innovation "
                                    "above which its noise is inflated so the correction "
                                    "stays at the gate (soft gating)", "σ", 0.5, 100.0)
    correction_rate: float = _field(25.0, "Rate of the Kalman predict/update (the gyro is "
                                    "integrated at the IMU rate in between)", "Hz", 1.0, 1000.0)
    init_time: float = _field(3.0, "Fast-convergence phase after (re)initialisation: the "
                              "gravity low-pass is a running mean of all samples so far "
                              "until its own time constant takes over (when the mean's "
                              "weight 1/n falls below the low-pass's, after "
                              "accel_lowpass_tau / (2 accel_lowpass_damping), 2.1 s at the "
                              "defaults); a shorter value cuts the mean off early and "
                              "over-weights its first samples. Also the time in which a "
                              "gross tilt error re-aligns at once", "s", 0.0, 60.0)
    # --- rest detection ---------------------------------------------------------------------
    rest_rate_threshold: float = _field(math.radians(2.0), "Rest if the angular rate "
                                        "deviates less than this from its mean (and the "
                                        "mean is below gyro_bias_max)", "rad/s", 0.0, 1.0)
    rest_accel_threshold: float = _field(0.5, "Rest if the accelerometer deviates less than "
                                         "this from its mean", "m/s²", 0.0, 10.0)
    rest_min_time: float = _field(1.0, "Time the rest conditions must hold before and after "
                                  "an interval for its mean rate to be taken as the gyro bias "
                                  "(so that a motion's slow start or end is not); the bias is "
                                  "learnt from twice this into a rest on", "s", 0.0, 60.0)
    rest_rate_sigma: float = _field(math.radians(0.05), "Allowance for residual motion in "
                                    "the rest bias measurement (added to the gyro noise)",
                                    "rad/s", 0.0, 1.0)

    # --- gross-error recovery ---------------------------------------------------------------
    realign_angle: float = _field(math.radians(30.0), "Gross-error recovery: while the sensor "
                                  "is quasi-static, a disagreement between its specific force "
                                  "and the estimated vertical larger than this means the "
                                  "estimate is wrong (e.g. started upside down, garbage in)",
                                  "rad", math.radians(10.0), math.pi)
    realign_time: float = _field(0.5, "Gross-error recovery: how long the disagreement must "
                                 "persist before the tilt is re-aligned from the "
                                 "accelerometer (heading kept, bias re-learnt)",
                                 "s", 0.05, 60.0)

    # --- magnetometer (9D heading: core/heading.py, core/magnetometer.py) -------------------
    use_mag: bool = _field(True, "Use magnetometer samples when they arrive (a heading-only "
                           "measurement: never tilts roll/pitch); the estimator never waits "
                           "for them, and without them it is exactly the 6D one")
    mag_bias_x: float = _field(0.0, "Hard-iron offset subtracted from the magnetometer's x "
                               "reading (sensor frame)", "T", -0.01, 0.01)
    mag_bias_y: float = _field(0.0, "Hard-iron offset subtracted from the magnetometer's y "
                               "reading (sensor frame)", "T", -0.01, 0.01)
    mag_bias_z: float = _field(0.0, "Hard-iron offset subtracted from the magnetometer's z "
                               "reading (sensor frame)", "T", -0.01, 0.01)
    declination: float = _field(0.0, "Magnetic declination, positive east of true north: "
                                "after it the world y axis is true north", "rad",
                                -math.pi, math.pi)
    mag_min_field: float = _field(5e-6, "Calibrated field norm below which a magnetometer "
                                  "sample is rejected (broken sensor or unit error; Earth's "
                                  "field is 22–67 µT)", "T", 0.0, 1e-3)
    mag_max_field: float = _field(1e-3, "Calibrated field norm above which a magnetometer "
                                  "sample is rejected (saturation, or µT / gauss passed as "
                                  "tesla)", "T", 1e-5, 1.0)
    mag_max_offset: float = _field(0.02, "Matching window: a magnetometer sample whose stamp "
                                   "is within max(this, the observed IMU sample interval) of "
                                   "the state's stamp is used, the orientation taken to its "
                                   "stamp by the current rate; a farther one is stale or ahead",
                                   "s", 0.0, 1.0)
    mag_hold: float = _field(0.01, "A magnetometer sample waits until the IMU stream is this "
                             "far past its stamp, then it is matched at that IMU sample: its "
                             "place among the IMU samples follows from the stamps alone, so "
                             "live equals offline whenever it arrives within this of the IMU "
                             "sample stamped like it (below mag_max_offset)", "s", 0.0, 0.5)
    mag_latency: float = _field(0.0, "Delay of the magnetometer behind its stamps (its own "
                                "filtering); with mag_latency_estimate, the value used until "
                                "the online estimate is confident", "s", 0.0, 0.2)
    mag_latency_estimate: bool = _field(True, "Estimate the magnetometer's delay online (least "
                                        "squares of the world-frame field's fast changes on "
                                        "ω × m while the field is trusted)")
    mag_heading_noise: float = _field(0.05, "Noise density of the heading the magnetometer "
                                      "measures (its slow part: residual calibration, indoor "
                                      "field gradients); sets the heading time constant",
                                      "rad/√Hz", 1e-4, 10.0)
    heading_rotation_noise: float = _field(0.005, "Heading random walk per radian turned about "
                                           "the vertical (gyro scale-factor and misalignment "
                                           "errors), added to the heading variance once the "
                                           "magnetometer has aligned it (assumes the "
                                           "magnetometer's delay is compensated: "
                                           "mag_latency_estimate or mag_latency)", "rad/√rad",
                                           0.0, 1.0)
    mag_innovation_gate: float = _field(3.0, "Mahalanobis distance of the heading innovation "
                                        "above which its noise is inflated so the correction "
                                        "stays at the gate (soft gating)", "σ", 0.5, 100.0)
    mag_current_tau: float = _field(0.05, "Time constant of the low-pass on the field's norm "
                                    "and dip that is compared with the reference", "s",
                                    0.0, 10.0)
    mag_reference_tau: float = _field(20.0, "Time constant with which the reference norm and "
                                      "dip follow a trusted field", "s", 0.1, 1000.0)
    mag_norm_threshold: float = _field(0.1, "Relative deviation of the field norm from the "
                                       "reference above which the field is disturbed", "",
                                       0.001, 10.0)
    mag_dip_threshold: float = _field(math.radians(10.0), "Deviation of the dip angle from the "
                                      "reference above which the field is disturbed", "rad",
                                      1e-4, math.pi)
    mag_min_undisturbed_time: float = _field(0.5, "Time the field must stay within the "
                                             "thresholds before it is trusted (again); also "
                                             "the steady time of the first field before the "
                                             "heading is aligned from it", "s", 0.0, 60.0)
    mag_new_time: float = _field(20.0, "A disturbed but steady field becomes the new reference "
                                 "after this much time turning faster than mag_new_min_rate",
                                 "s", 0.1, 3600.0)
    mag_new_min_rate: float = _field(math.radians(20.0), "Rate above which time counts towards "
                                     "accepting a new field (a field that stays steady while "
                                     "the body turns is not fixed to the body)", "rad/s",
                                     0.0, 35.0)
    mag_max_rejection_time: float = _field(60.0, "After this much continuous rejection, a field "
                                           "steady for mag_new_time (any motion) becomes the "
                                           "new reference", "s", 1.0, 1e6)
    mag_timeout: float = _field(1.0, "Magnetometer status 'missing' (6D fallback) after this "
                                "long without a sample, in IMU time", "s", 0.01, 3600.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_field(f, getattr(self, f.name))
        if self.min_accel >= self.max_accel:
            raise ValueError("min_accel must be below max_accel")
        if self.rest_rate_threshold > self.gyro_bias_max + self.max_rate:
            raise ValueError("rest_rate_threshold is larger than any admissible rate")
        if self.mag_min_field >= self.mag_max_field:
            raise ValueError("mag_min_field must be below mag_max_field")
        if self.mag_hold >= self.mag_max_offset and self.mag_hold > 0.0:
            raise ValueError("mag_hold must be below mag_max_offset (a held sample must still "
                             "match)")

    def replace(self, **changes: Any) -> EstimatorParameters:
        """A validated copy with ``changes`` applied (unknown names → ValueError)."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_metadata(cls) -> dict[str, dict[str, Any]]:
        """``{name: {"description", "unit", "min", "max", "choices", "default"}}``."""
        return {f.name: {**f.metadata, "default": f.default} for f in dataclasses.fields(cls)}


def _check_field(f: dataclasses.Field[Any], value: Any) -> None:
    """Raise :class:`ValueError` naming ``f`` and the reason if ``value`` is not admissible:
    the field's type, its ``choices``, finiteness and its inclusive ``[min, max]``."""
    meta = f.metadata
    if isinstance(f.default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{f.name}: expected a bool, got {value!r}")
        return
    if meta["choices"] is not None:
        if value not in meta["choices"]:
            raise ValueError(f"{f.name}: {value!r} is not one of {meta['choices']}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{f.name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{f.name}: must be finite, got {value!r}")
    lo, hi = meta["min"], meta["max"]
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{f.name}: {value!r} {meta['unit']} outside "
                         f"[{lo}, {hi}]".replace("  ", " "))


def low_pass_constants(p: EstimatorParameters) -> tuple[float, float]:
    """``(τ_s, κ)`` of the gravity low-pass (:func:`.gravity.low_pass_step`), s and 1.

    The low-pass ``τ_s ṡ₁ = u − s₂ − κ (s₁ − s₂)``, ``τ_s ṡ₂ = s₁ − s₂`` has the transfer
    function ``s₂/u = 1 / (τ_s² s² + (1 + κ) τ_s s + 1)``: natural frequency ``ω_c = 1/τ_s``,
    damping ``ζ = (1 + κ) / 2`` and DC group delay ``2ζ/ω_c``. With
    ``τ_s = accel_lowpass_tau / (2ζ)`` and ``κ = 2ζ − 1`` the delay is ``accel_lowpass_tau``
    for every ζ; ζ = 1 gives two cascaded first-order stages of ``τ/2``, ζ = 1/√2 the
    Butterworth filter of VQF (``ω_c = √2/τ``), whose high-frequency gain ``1/(τ_s ω)²`` is
    half the cascade's.
    """
    zeta = p.accel_lowpass_damping
    return p.accel_lowpass_tau / (2.0 * zeta), 2.0 * zeta - 1.0

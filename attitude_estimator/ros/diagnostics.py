"""The node's ``/diagnostics`` status, built from a plain snapshot (no node access).

Two ``diagnostic_msgs/DiagnosticStatus`` entries, both with ``hardware_id`` = the IMU frame:

* ``attitude_estimator: IMU input`` — arrival rate (Hz, over the last period, arrival clock),
  received / used / published counts, rejections by reason, time resets and gaps. WARN when no
  message arrived for more than ``stale_input_timeout`` s, or when every message of the last
  period was rejected.
* ``attitude_estimator: filter`` — initialised, EKF on, gating active, at rest, gyro bias
  (rad/s), attitude standard deviation about the world x, y, z axes (degrees, the square root
  of the diagonal of the world-frame error covariance) and roll/pitch/yaw (degrees). WARN while
  not initialised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from attitude_estimator.core.outcome import REJECTION_REASONS

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN


@dataclass
class DiagnosticsSnapshot:
    """What the status reports; filled by the node once per diagnostics period."""

    frame_id: str
    counts: dict[str, int]  # cumulative, keys as AttitudeEstimatorNode.counts
    input_rate_hz: float  # Hz, messages received in the last period / its length
    received_in_period: int
    rejected_in_period: int
    seconds_since_input: float | None  # s; None: nothing received yet
    stale_input_timeout: float  # s
    initialised: bool
    use_ekf: bool
    gating_active: bool
    at_rest: bool
    gyro_bias: tuple[float, float, float]  # rad/s
    std_dev_deg: tuple[float, float, float]  # degrees, about the world x, y, z axes
    roll_pitch_yaw_deg: tuple[float, float, float]  # degrees


def _kv(key: str, value: object) -> KeyValue:
    if isinstance(value, float):
        value = f"{value:.6g}"
    return KeyValue(key=key, value=str(value))


def input_status(s: DiagnosticsSnapshot) -> DiagnosticStatus:
    """Status of the IMU stream (see module docstring)."""
    c = s.counts
    rejected = sum(c.get(r, 0) for r in REJECTION_REASONS)
    level, message = OK, "receiving"
    if s.seconds_since_input is None:
        level, message = WARN, "no IMU message received yet"
    elif s.seconds_since_input > s.stale_input_timeout:
        level, message = WARN, f"no IMU message for {s.seconds_since_input:.1f} s"
    elif s.received_in_period > 0 and s.rejected_in_period == s.received_in_period:
        level, message = WARN, "every IMU message of the last period was rejected"
    elif s.rejected_in_period:
        message = f"receiving, {s.rejected_in_period} rejected in the last period"
    values = [
        _kv("input rate [Hz]", s.input_rate_hz),
        _kv("received", c.get("received", 0)),
        _kv("used", c.get("used", 0)),
        _kv("published", c.get("published", 0)),
        _kv("rejected", rejected),
        *(_kv(f"rejected: {r}", c.get(r, 0)) for r in REJECTION_REASONS),
        _kv("time resets (backward jump)", c.get("reset", 0)),
        _kv("re-initialised after gap", c.get("gap", 0)),
        _kv("initialised", c.get("initialised", 0)),
        _kv("invalid output suppressed", c.get("invalid_output", 0)),
        _kv("seconds since last input",
            "never" if s.seconds_since_input is None else f"{s.seconds_since_input:.3f}"),
    ]
    return DiagnosticStatus(level=level, name="attitude_estimator: IMU input", message=message,
                            hardware_id=s.frame_id, values=values)


def filter_status(s: DiagnosticsSnapshot) -> DiagnosticStatus:
    """Status of the estimator state (see module docstring)."""
    level, message = OK, "tracking"
    if not s.initialised:
        level, message = WARN, "not initialised (waiting for a valid IMU sample)"
    elif s.gating_active:
        message = "tracking, accelerometer correction gated (high dynamics)"
    elif s.at_rest:
        message = "tracking, at rest"
    bx, by, bz = s.gyro_bias
    sx, sy, sz = s.std_dev_deg
    roll, pitch, yaw = s.roll_pitch_yaw_deg
    values = [
        _kv("initialised", s.initialised),
        _kv("use_ekf", s.use_ekf),
        _kv("gating active", s.gating_active),
        _kv("at rest", s.at_rest),
        _kv("gyro bias x [rad/s]", bx), _kv("gyro bias y [rad/s]", by),
        _kv("gyro bias z [rad/s]", bz),
        _kv("attitude std dev x [deg]", sx), _kv("attitude std dev y [deg]", sy),
        _kv("attitude std dev z [deg]", sz),
        _kv("roll [deg]", roll), _kv("pitch [deg]", pitch), _kv("yaw [deg]", yaw),
    ]
    return DiagnosticStatus(level=level, name="attitude_estimator: filter", message=message,
                            hardware_id=s.frame_id, values=values)


def diagnostics_array(s: DiagnosticsSnapshot, stamp: object) -> DiagnosticArray:
    """Both statuses in one array stamped ``stamp`` (a builtin_interfaces/Time)."""
    msg = DiagnosticArray(status=[input_status(s), filter_status(s)])
    msg.header.stamp = stamp
    return msg


def std_dev_deg(covariance_diagonal: tuple[float, float, float]) -> tuple[float, float, float]:
    """√(variance) in degrees per axis; NaN for a negative or non-finite variance."""
    out = []
    for v in covariance_diagonal:
        out.append(math.degrees(math.sqrt(v)) if math.isfinite(v) and v >= 0 else math.nan)
    return out[0], out[1], out[2]

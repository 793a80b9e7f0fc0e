"""The node's ``/diagnostics`` status, built from a plain snapshot (no node access).

The node fills a :class:`DiagnosticsSnapshot` once per period from its counters
(:func:`merged_counts`), the period's increases (:class:`DiagnosticsPeriod`), the estimator
(:func:`estimator_fields`) and its own settings.

Three ``diagnostic_msgs/DiagnosticStatus`` entries, all with ``hardware_id`` = the IMU frame:

* ``attitude_estimator: IMU input`` — arrival rate (Hz, over the last period, arrival clock),
  received / used / published counts, rejections by reason, resets, gaps, re-alignments,
  source switches, the IMU source used and the others seen, the last rejection's reason, and
  what happened over the last ``degradation_window`` s. Its level says whether the output can
  be trusted (``OK`` means it can); every problem found is named in the message, the worst
  first:

  * ERROR — messages of another IMU (``frame_id``) on the topic were rejected in the window
    (two sources on one topic); more than ``degradation_threshold`` stamp outliers while the
    topic has several publishers (two drivers with one ``frame_id`` on different clocks: the
    stamp gate keeps one stream, the other's samples are outliers); more than
    ``degradation_threshold`` re-initialisations (time reset, gap, gross-error re-alignment,
    source switch) in the window; every message of the last period was rejected (nothing
    published);
  * WARN — no message yet, or none for more than ``stale_input_timeout`` s; more than
    ``degradation_threshold`` rejected messages (held stamps that turned out to be outliers
    included, held ones not) or degraded samples (gyro only, gyro saturated) in the window.

* ``attitude_estimator: filter`` — initialised, EKF on, gating active, at rest, gyro bias
  (rad/s), attitude standard deviation about the world x, y, z axes (degrees, the square root
  of the diagonal of the world-frame error covariance) and roll/pitch/yaw (degrees). WARN while
  not initialised.
* ``attitude_estimator: magnetometer`` — the 9D heading's input (:func:`magnetometer_status`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.magnetometer import MagnetometerStatus, MagState
from attitude_estimator.core.outcome import (
    MAG_CORE_OUTCOMES,
    REJECTION_REASONS,
    MagOutcome,
    Outcome,
)
from attitude_estimator.ros.source_lock import OTHER_SOURCE

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR

REASONS: tuple[str, ...] = REJECTION_REASONS
"""Every reason the node drops a message for (core/outcome.py: the core's and the node's)."""
REINITIALISATIONS = ("reset", "gap", "realigned", "source_switch")
"""Counter keys of the events that restart (part of) the filter state."""
DEGRADED = ("gyro_only", "gyro_saturated")
"""Counter keys of accepted samples that carried less information than a normal one."""
_NOT_PILING = {Outcome.HELD.value, OTHER_SOURCE}
"""Reasons not counted as rejections piling up: held stamps are decided by the next sample
(an outlier is counted as ``stamp_outlier``), another source is reported on its own."""
PILING = (*(r for r in REASONS if r not in _NOT_PILING), "stamp_outlier")
"""Counter keys of the rejections that pile up into a WARN."""
WINDOW_KEYS = (*REASONS, *REINITIALISATIONS, *DEGRADED, "stamp_outlier", "received")
"""Counters the degradation window follows."""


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
    topic: str = "imu/data_raw"
    window_s: float = 10.0  # s, degradation_window
    threshold: int = 3  # degradation_threshold
    in_window: dict[str, int] = field(default_factory=dict)  # counter increase in the window
    in_period: dict[str, int] = field(default_factory=dict)  # counter increase, last period
    other_frames: list[str] = field(default_factory=list)  # rejected in the window
    expected_frame_id: str = ""
    publishers: int = 1  # on the input topic
    last_rejection: str = ""
    mag: MagnetometerStatus | None = None  # the estimator's magnetometer_status()
    mag_topic: str = "imu/mag"


class EventWindow:
    """Counter increases over the last ``window`` s, from one counter snapshot per period."""

    def __init__(self, window: float) -> None:
        self.window = window  # s
        self._last: dict[str, int] = {}
        self._periods: deque[tuple[float, dict[str, int]]] = deque()

    def update(self, now: float, counts: Mapping[str, int]) -> tuple[dict[str, int],
                                                                      dict[str, int]]:
        """Record ``counts`` at ``now`` (s); returns the increases over the window and over
        the period since the previous call (keys with an increase only)."""
        delta = {k: v - self._last.get(k, 0) for k, v in counts.items()
                 if v != self._last.get(k, 0)}
        self._last = dict(counts)
        self._periods.append((now, delta))
        while self._periods and self._periods[0][0] < now - self.window:
            self._periods.popleft()
        total: dict[str, int] = {}
        for _, d in self._periods:
            for k, v in d.items():
                total[k] = total.get(k, 0) + v
        return total, delta


class DiagnosticsPeriod:
    """What the input did in one diagnostics period: arrival rate, messages received and
    rejected, and the counter increases over the period and over :attr:`window`."""

    def __init__(self, window: float, now: float) -> None:
        self.window = EventWindow(window)  # degradation_window
        self._received = self._rejected = 0  # counts at the start of the period
        self._start = now  # s, time.monotonic() at the start of the period

    def advance(self, now: float, counts: Mapping[str, int]) -> dict[str, Any]:
        """End the period at ``now`` (s) with ``counts`` (:func:`merged_counts`) and start the
        next one; returns the period's fields of a :class:`DiagnosticsSnapshot` by name."""
        elapsed = max(now - self._start, 1e-9)
        received = counts["received"] - self._received
        rejected = counts["rejected"] - self._rejected
        self._received, self._rejected = counts["received"], counts["rejected"]
        self._start = now
        in_window, in_period = self.window.update(now, {k: counts[k] for k in WINDOW_KEYS})
        return {"input_rate_hz": received / elapsed, "received_in_period": received,
                "rejected_in_period": rejected, "window_s": self.window.window,
                "in_window": in_window, "in_period": in_period}


def merged_counts(estimator: Any, *own: Mapping[str, int],
                  source_switches: int) -> dict[str, int]:
    """Every counter the node reports: the ``estimator``'s outcome and magnetometer counts
    plus the node's ``own`` counters (added up), every outcome and reason present (0 if never
    seen), re-alignments, source switches and ``rejected``, the sum over :data:`REASONS`."""
    merged = dict.fromkeys(REASONS, 0)
    merged.update({o.value: 0 for o in Outcome})
    merged.update(estimator.counts)
    merged.update(estimator.mag_counts)
    for counts in own:
        for key, n in counts.items():
            merged[key] = merged.get(key, 0) + n
    merged["stamp_outlier"] = getattr(estimator, "stamp_outliers", 0)
    merged["realigned"] = estimator.realignments
    merged["source_switch"] = source_switches
    merged["rejected"] = sum(merged[r] for r in REASONS)
    return merged


def estimator_fields(estimator: Any) -> dict[str, Any]:
    """The ``estimator``'s fields of a :class:`DiagnosticsSnapshot` by name (state flags, gyro
    bias in rad/s, attitude standard deviation and roll/pitch/yaw in degrees, magnetometer)."""
    cov = estimator.covariance()
    roll, pitch, yaw = quat.to_euler(estimator.quaternion)
    return {
        "initialised": bool(estimator.initialised),
        "gating_active": bool(estimator.gating_active), "at_rest": bool(estimator.at_rest),
        "gyro_bias": tuple(float(b) for b in estimator.gyro_bias),
        "std_dev_deg": std_dev_deg((float(cov[0, 0]), float(cov[1, 1]), float(cov[2, 2]))),
        "roll_pitch_yaw_deg": (math.degrees(roll), math.degrees(pitch), math.degrees(yaw)),
        "mag": estimator.magnetometer_status(),
    }


def _kv(key: str, value: object) -> KeyValue:
    if isinstance(value, float):
        value = f"{value:.6g}"
    return KeyValue(key=key, value=str(value))


def _breakdown(counts: Mapping[str, int], keys: tuple[str, ...]) -> tuple[int, str]:
    """(sum, 'key n, key n') of the non-zero ``keys`` of ``counts``, largest first."""
    items = sorted(((counts.get(k, 0), k) for k in keys if counts.get(k, 0) > 0), reverse=True)
    return sum(n for n, _ in items), ", ".join(f"{k} {n}" for n, k in items)


def input_problems(s: DiagnosticsSnapshot) -> list[tuple[bytes, str]]:
    """``(level, text)`` of every problem of the input (module docstring), worst first."""
    w, window = s.in_window, f"in the last {s.window_s:g} s"
    problems: list[tuple[bytes, str]] = []
    others = w.get(OTHER_SOURCE, 0)
    if others:
        choose = ("expected_frame_id" if s.expected_frame_id else
                  "the first one seen; set expected_frame_id to choose")
        problems.append((ERROR, f"two IMU sources on {s.topic}: {others} messages of "
                         f"{', '.join(repr(f) for f in s.other_frames) or 'another frame'} "
                         f"rejected {window}, using only '{s.frame_id}' ({choose})"))
    outliers = w.get("stamp_outlier", 0)
    if outliers > s.threshold and s.publishers > 1:
        problems.append((ERROR, f"two IMU sources on {s.topic} with the same frame_id? "
                         f"{outliers} messages stamped off the stream dropped {window} "
                         f"({s.publishers} publishers on the topic, clocks differ): give each "
                         "IMU its own frame_id or topic"))
    n, which = _breakdown(w, REINITIALISATIONS)
    if n > s.threshold:
        text = f"{n} filter re-initialisations {window} ({which}): attitude not trustworthy"
        if s.publishers > 1:
            text += (f"; {s.publishers} publishers on {s.topic}: two drivers on different "
                     "clocks?")
        problems.append((ERROR, text))
    if s.received_in_period > 0 and s.rejected_in_period == s.received_in_period:
        _, why = _breakdown(s.in_period, REASONS)
        problems.append((ERROR, f"every IMU message of the last period was rejected ({why}): "
                         "nothing published"))
    if s.seconds_since_input is None:
        problems.append((WARN, "no IMU message received yet"))
    elif s.seconds_since_input > s.stale_input_timeout:
        problems.append((WARN, f"no IMU message for {s.seconds_since_input:.1f} s"))
    n, which = _breakdown(w, PILING)
    if n > s.threshold:
        problems.append((WARN, f"{n} IMU messages rejected {window} ({which})"))
    n, which = _breakdown(w, DEGRADED)
    if n > s.threshold:
        problems.append((WARN, f"{n} samples degraded {window} ({which})"))
    return sorted(problems, key=lambda p: p[0], reverse=True)  # levels are bytes; stable


def input_status(s: DiagnosticsSnapshot) -> DiagnosticStatus:
    """Status of the IMU stream (see module docstring)."""
    c = s.counts
    problems = input_problems(s)
    if problems:
        level, message = problems[0][0], "; ".join(text for _, text in problems)
    else:
        level, message = OK, "receiving"
        if s.rejected_in_period:
            message = f"receiving, {s.rejected_in_period} rejected in the last period"
    window = f"in the last {s.window_s:g} s"
    values = [
        _kv("input rate [Hz]", s.input_rate_hz),
        _kv("received", c.get("received", 0)),
        _kv("used", c.get("used", 0)),
        _kv("published", c.get("published", 0)),
        _kv("rejected", sum(c.get(r, 0) for r in REASONS)),
        *(_kv(f"rejected: {r}", c.get(r, 0)) for r in REASONS),
        _kv("stamp outliers (held, then dropped)", c.get("stamp_outlier", 0)),
        _kv("time resets (backward jump)", c.get("reset", 0)),
        _kv("re-initialised after gap", c.get("gap", 0)),
        _kv("re-aligned (gross error)", c.get("realigned", 0)),
        _kv("source switches", c.get("source_switch", 0)),
        _kv("gyro only (accelerometer out of range)", c.get("gyro_only", 0)),
        _kv("gyro saturated", c.get("gyro_saturated", 0)),
        _kv("initialised", c.get("initialised", 0)),
        _kv("invalid output suppressed", c.get("invalid_output", 0)),
        _kv("seconds since last input",
            "never" if s.seconds_since_input is None else f"{s.seconds_since_input:.3f}"),
        _kv("source (frame_id)", s.frame_id or "none yet"),
        _kv(f"other sources {window}", ", ".join(s.other_frames) or "none"),
        _kv("publishers on the input topic", s.publishers),
        _kv(f"re-initialisations {window}", _breakdown(s.in_window, REINITIALISATIONS)[0]),
        _kv(f"rejected {window}", _breakdown(s.in_window, REASONS)[0]),
        _kv("last rejection", s.last_rejection or "none"),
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


_MAG_MESSAGES = {
    MagState.OFF: (OK, "off (use_mag false): 6D, the heading drifts with the gyro"),
    MagState.STALE: (WARN, "samples arrive but their stamps do not match the IMU's (clock "
                     "offset?): heading from the gyro"),
    MagState.INVALID: (WARN, "samples arrive but fail the checks (see the counts): heading "
                       "from the gyro"),
    MagState.LEARNING: (OK, "learning the reference field (hold still or turn slowly)"),
    MagState.DISTURBED: (WARN, "field disturbed (norm or dip off the reference): heading from "
                         "the gyro until it is trusted again"),
    MagState.USED: (OK, "fused: the heading is absolute"),
}


def magnetometer_status(s: DiagnosticsSnapshot) -> DiagnosticStatus:
    """Status of the magnetometer input (``imu/mag``): OK when it is off, absent from the
    start (6D) or fused; WARN when samples arrive but cannot be used, or stopped arriving."""
    m = s.mag
    c = s.counts
    if m is None:
        return DiagnosticStatus(level=OK, name="attitude_estimator: magnetometer",
                                message="not available", hardware_id=s.frame_id)
    if m.state is MagState.MISSING:
        level, message = ((OK, f"no magnetometer on {s.mag_topic}: 6D, the heading drifts "
                           "with the gyro") if not c.get("mag_received", 0) else
                          (WARN, "no magnetometer sample for mag_timeout: 6D fallback"))
    else:
        level, message = _MAG_MESSAGES[m.state]
    values = [
        _kv("state", m.state.value), _kv("received", c.get("mag_received", 0)),
        *(_kv(o.value, c.get(o.value, 0)) for o in (*MAG_CORE_OUTCOMES, MagOutcome.MALFORMED)),
        _kv("heading fusions", m.fusions), _kv("last heading innovation [deg]",
                                               math.degrees(m.innovation)),
        _kv("field norm [uT]", m.field_norm * 1e6), _kv("dip [deg]", math.degrees(m.dip)),
        _kv("reference norm [uT]", m.reference_norm * 1e6),
        _kv("reference dip [deg]", math.degrees(m.reference_dip)),
        _kv("latency applied [s]", m.latency),
    ]
    return DiagnosticStatus(level=level, name="attitude_estimator: magnetometer",
                            message=message, hardware_id=s.frame_id, values=values)


def diagnostics_array(s: DiagnosticsSnapshot, stamp: object) -> DiagnosticArray:
    """The three statuses in one array stamped ``stamp`` (a builtin_interfaces/Time)."""
    msg = DiagnosticArray(status=[input_status(s), filter_status(s), magnetometer_status(s)])
    msg.header.stamp = stamp
    return msg


def std_dev_deg(covariance_diagonal: tuple[float, float, float]) -> tuple[float, float, float]:
    """√(variance) in degrees per axis; NaN for a negative or non-finite variance."""
    out = []
    for v in covariance_diagonal:
        out.append(math.degrees(math.sqrt(v)) if math.isfinite(v) and v >= 0 else math.nan)
    return out[0], out[1], out[2]

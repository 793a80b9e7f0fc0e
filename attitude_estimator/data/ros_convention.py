"""The one place that converts between ROS conventions and the core's.

* Quaternion order: ROS messages carry ``(x, y, z, w)``; the core uses ``(w, x, y, z)``.
* Time: a ROS ``builtin_interfaces/Time`` is ``(sec, nanosec)``; the core uses float seconds.
  Every tool (node, bag reader, converters) converts stamps with these functions, so the live
  node and the offline tools compute bit-identical ``dt`` values.

Imports neither rclpy nor numpy: plain tuples in, plain tuples out.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

NANOSECONDS_PER_SECOND = 1_000_000_000


def quaternion_from_ros(xyzw: Sequence[float]) -> tuple[float, float, float, float]:
    """ROS ``(x, y, z, w)`` → core ``(w, x, y, z)``."""
    x, y, z, w = xyzw
    return (float(w), float(x), float(y), float(z))


def quaternion_to_ros(wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Core ``(w, x, y, z)`` → ROS ``(x, y, z, w)``."""
    w, x, y, z = wxyz
    return (float(x), float(y), float(z), float(w))


def stamp_to_seconds(sec: int, nanosec: int) -> float:
    """``builtin_interfaces/Time`` → seconds as float: ``sec + nanosec · 1e-9``."""
    return sec + nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> tuple[int, int]:
    """Seconds (≥ 0) → ``(sec, nanosec)``, rounded to the nearest nanosecond."""
    total = round(seconds * NANOSECONDS_PER_SECOND)
    sec, nanosec = divmod(total, NANOSECONDS_PER_SECOND)
    return int(sec), int(nanosec)


def nanoseconds_to_stamp(nanoseconds: int) -> tuple[int, int]:
    """Integer nanoseconds (as rosbag2 stores them) → ``(sec, nanosec)``."""
    sec, nanosec = divmod(int(nanoseconds), NANOSECONDS_PER_SECOND)
    return int(sec), int(nanosec)


def nanoseconds_to_seconds(stamps_ns: Iterable[int]) -> list[float]:
    """Integer-nanosecond stamps (rosbag2, ULog) → float seconds, each exactly as the node
    computes it from the message's ``(sec, nanosec)``: ``stamp_to_seconds`` of
    ``nanoseconds_to_stamp``."""
    return [stamp_to_seconds(*nanoseconds_to_stamp(t)) for t in stamps_ns]


def stamp_to_nanoseconds(sec: int, nanosec: int) -> int:
    """``builtin_interfaces/Time`` → integer nanoseconds (as rosbag2 stores times)."""
    return int(sec) * NANOSECONDS_PER_SECOND + int(nanosec)

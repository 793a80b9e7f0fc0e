"""IMU publisher shared by the benchmarks, the soak run and the DDS tests.

Publishes ``sensor_msgs/Imu`` on ``imu/data_raw`` (sensor-data QoS) at a fixed rate on an
absolute schedule: message k is due at ``t0 + k / rate`` (monotonic clock); each wake-up sends
every message that is due, so the mean rate is exact even when the OS wakes us late, and the
process sleeps between wake-ups instead of spinning (the consumers need the other core).
``--rate 0`` publishes back to back as fast as rclpy can.

Each message's ``header.stamp`` is the send time on CLOCK_REALTIME (``time.time_ns()``), so a
collector on the same machine gets the latency publisher → output as ``receive − stamp``.

Content (ENU/FLU sensor, SI units): the sensor sits level and turns slowly about the vertical,
gyro = (0, 0, 0.2) rad/s + 0.005 rad/s white noise, accel = (0, 0, 9.81) m/s² + 0.05 m/s²
noise (constant yaw rate keeps the specific force level), covariances on the diagonals,
orientation_covariance[0] = −1 (no orientation). Messages are serialized once (a ring of
templates) and only the stamp bytes are patched per send, so the publisher stays cheap.

Run ``python bench/imu_source.py --help``; at the end (SIGINT/SIGTERM or ``--duration``) it
prints a JSON summary and, with ``--stamps-out FILE``, writes every sent stamp (int64 ns).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import random
import signal
import struct
import sys
import time
from array import array
from collections.abc import Sequence

GRAVITY = 9.81  # m/s²
YAW_RATE = 0.2  # rad/s
_STAMP = struct.Struct("<iI")


def imu_message(
    stamp_ns: int,
    gyro: Sequence[float] = (0.0, 0.0, YAW_RATE),
    accel: Sequence[float] = (0.0, 0.0, GRAVITY),
    frame_id: str = "imu_link",
    gyro_covariance: Sequence[float] | None = None,
    accel_covariance: Sequence[float] | None = None,
    orientation_covariance: Sequence[float] | None = None,
) -> object:
    """A ``sensor_msgs/Imu`` (rclpy message) with the given stamp (ns), gyro and accel."""
    from sensor_msgs.msg import Imu

    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.orientation.w = 1.0
    msg.orientation_covariance = list(orientation_covariance or [-1.0] + [0.0] * 8)
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, gyro)
    msg.angular_velocity_covariance = list(gyro_covariance or _diagonal(2.5e-5))
    a = msg.linear_acceleration
    a.x, a.y, a.z = map(float, accel)
    msg.linear_acceleration_covariance = list(accel_covariance or _diagonal(2.5e-3))
    return msg


def _diagonal(value: float) -> list[float]:
    return [value, 0.0, 0.0, 0.0, value, 0.0, 0.0, 0.0, value]


def serialize_imu(stamp_ns: int, **fields: object) -> bytes:
    """Serialized (CDR) ``sensor_msgs/Imu``; keyword arguments as for :func:`imu_message`."""
    from rclpy.serialization import serialize_message

    return serialize_message(imu_message(stamp_ns, **fields))


class ImuTemplates:
    """A ring of pre-serialized noisy level Imu messages whose stamp is patched per send.

    The stamp (int32 sec, uint32 nanosec) sits at bytes 4..12, right after the CDR
    encapsulation header, so ``prefix + stamp + tail`` is a complete message.
    """

    def __init__(self, count: int = 256, seed: int = 1, frame_id: str = "imu_link") -> None:
        rng = random.Random(seed)
        self.tails: list[bytes] = []
        for _ in range(count):
            gyro = (rng.gauss(0, 0.005), rng.gauss(0, 0.005), YAW_RATE + rng.gauss(0, 0.005))
            accel = (rng.gauss(0, 0.05), rng.gauss(0, 0.05), GRAVITY + rng.gauss(0, 0.05))
            raw = serialize_imu(0, gyro=gyro, accel=accel, frame_id=frame_id)
            if raw[:2] != b"\x00\x01":
                raise RuntimeError("expected little-endian CDR from rmw")
            self.prefix = raw[:4]
            self.tails.append(raw[12:])
        self._index = 0

    def next(self, stamp_ns: int) -> bytes:
        """The next template with ``header.stamp`` = ``stamp_ns`` (ns since the epoch)."""
        tail = self.tails[self._index]
        self._index = (self._index + 1) % len(self.tails)
        return self.prefix + _STAMP.pack(*divmod(stamp_ns, 1_000_000_000)) + tail


def _lower_timer_slack() -> None:
    """Ask Linux for 10 µs timer slack (default 50 µs) so sleeps end closer to the deadline."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 10_000, 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, *_: object) -> None:
        self.requested = True


def run(args: argparse.Namespace) -> dict[str, object]:
    """Publish until ``args.duration`` passes or SIGINT/SIGTERM; returns the summary."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    _lower_timer_slack()
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_imu_source")
    publisher = node.create_publisher(Imu, args.topic, qos_profile_sensor_data)
    templates = ImuTemplates(frame_id=args.frame_id)
    deadline = time.monotonic() + args.match_timeout
    while publisher.get_subscription_count() < args.wait_subscribers and not stop.requested:
        if time.monotonic() > deadline:
            raise SystemExit(f"imu_source: no {args.wait_subscribers} subscriber(s) matched")
        time.sleep(0.01)
    print(json.dumps({"event": "started"}), flush=True)
    stamps = array("q")
    publish = publisher.publish
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    start = time.monotonic()
    end = start + args.duration if args.duration > 0 else math.inf
    sent = 0
    while not stop.requested:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - start) / period) + 1 if period else sent + 64
        while sent < due:
            stamp = time.time_ns()
            publish(templates.next(stamp))
            stamps.append(stamp)
            sent += 1
        if period:
            time.sleep(max(0.0, start + sent * period - time.monotonic()))
    elapsed = time.monotonic() - start
    if args.stamps_out:
        with open(args.stamps_out, "wb") as out:
            stamps.tofile(out)
    node.destroy_node()
    rclpy.try_shutdown()
    return {"event": "done", "sent": sent, "seconds": elapsed, "rate": sent / max(elapsed, 1e-9)}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="Hz; 0 = as fast as possible")
    parser.add_argument("--duration", type=float, default=0.0, help="s; 0 = until SIGINT/TERM")
    parser.add_argument("--topic", default="imu/data_raw")
    parser.add_argument("--frame-id", default="imu_link")
    parser.add_argument("--wait-subscribers", type=int, default=1)
    parser.add_argument("--match-timeout", type=float, default=20.0, help="s")
    parser.add_argument("--stamps-out", help="write sent stamps (int64 ns) to this file")
    summary = run(parser.parse_args(argv))
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

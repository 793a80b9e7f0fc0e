"""IMU publisher shared by the benchmarks, the soak run and the DDS tests.

Publishes ``sensor_msgs/Imu`` on ``imu/data_raw`` (sensor-data QoS) at a fixed rate on an
absolute schedule: message k is due at ``t0 + k / rate`` (monotonic clock); each wake-up sends
every message that is due, so the mean rate is exact even when the OS wakes us late, and the
process sleeps between wake-ups instead of spinning (the consumers need the other core). After
a stall longer than ``--max-burst`` (20 ms) the slots beyond that are skipped and counted
(``skipped``) instead of being flooded out back to back: the stamps then show the stall as a
gap, like a real driver that was descheduled.
``--rate 0`` publishes back to back as fast as rclpy can.

Each message's ``header.stamp`` is the send time on CLOCK_REALTIME (``time.time_ns()``), so a
collector on the same machine gets the latency publisher → output as ``receive − stamp``.

Content (ENU/FLU sensor, SI units): the sensor sits level and turns slowly about the vertical,
gyro = (0, 0, 0.2) rad/s + 0.005 rad/s white noise, accel = (0, 0, 9.81) m/s² + 0.05 m/s²
noise (constant yaw rate keeps the specific force level), covariances on the diagonals,
orientation_covariance[0] = −1 (no orientation). Messages are serialised once (a ring of
templates) and only the stamp bytes are patched per send, so the publisher stays cheap.

``--mag-rate HZ`` also publishes ``sensor_msgs/MagneticField`` on ``imu/mag`` (``--mag-topic``,
same QoS, same absolute schedule and send-time stamps): a constant Earth field of
:data:`MAG_FIELD` (ENU world: 20 µT north, 45 µT down, |B| ≈ 49 µT) seen by the turning sensor,
i.e. rotated by the source's yaw ``YAW_RATE · (stamp − first IMU stamp)`` (see
:class:`MagTemplate`), with no noise.

``--malformed F`` replaces a fraction F of the messages by a bad one (see :class:`Malformer`:
NaN / ±Inf / 1e30 in a random gyro or accel component, zero accel, a stale stamp) and
``--gap-every S`` pauses sending for ``--gap`` s about every S s (a forward stamp gap).

At the end (SIGINT/SIGTERM or ``--duration``) it prints a JSON summary and, with
``--stamps-out FILE``, writes every good message's stamp (int64 ns).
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

from attitude_estimator.data.ros_convention import nanoseconds_to_stamp

GRAVITY = 9.81  # m/s²
YAW_RATE = 0.2  # rad/s
MAG_FIELD = (0.0, 20e-6, -45e-6)
"""T, the Earth's field in the ENU world (east, north, up): 20 µT north, 45 µT down."""
_STAMP = struct.Struct("<iI")
_VECTOR = struct.Struct("<3d")
EXAMPLE = """\
example (inside scripts/isolated: DDS; 1 kHz IMU + 100 Hz magnetometer for 10 s):
  scripts/isolated .venv/bin/python bench/imu_source.py --rate 1000 --mag-rate 100 --duration 10
"""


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
    msg.header.stamp.sec, msg.header.stamp.nanosec = nanoseconds_to_stamp(stamp_ns)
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


def serialise_imu(stamp_ns: int, **fields: object) -> bytes:
    """Serialised (CDR) ``sensor_msgs/Imu``; keyword arguments as for :func:`imu_message`."""
    from rclpy.serialization import serialize_message

    return serialize_message(imu_message(stamp_ns, **fields))


class ImuTemplates:
    """A ring of pre-serialised noisy level Imu messages whose stamp is patched per send.

    The stamp (int32 sec, uint32 nanosec) sits at bytes 4..12, right after the CDR
    encapsulation header, so ``prefix + stamp + tail`` is a complete message.
    """

    def __init__(self, count: int = 256, seed: int = 1, frame_id: str = "imu_link") -> None:
        rng = random.Random(seed)
        self.tails: list[bytes] = []
        for _ in range(count):
            gyro = (rng.gauss(0, 0.005), rng.gauss(0, 0.005), YAW_RATE + rng.gauss(0, 0.005))
            accel = (rng.gauss(0, 0.05), rng.gauss(0, 0.05), GRAVITY + rng.gauss(0, 0.05))
            raw = serialise_imu(0, gyro=gyro, accel=accel, frame_id=frame_id)
            if raw[:2] != b"\x00\x01":
                raise RuntimeError("expected little-endian CDR from rmw")
            self.prefix = raw[:4]
            self.tails.append(raw[12:])
        self._index = 0

    def next(self, stamp_ns: int) -> bytes:
        """The next template with ``header.stamp`` = ``stamp_ns`` (ns since the epoch)."""
        tail = self.tails[self._index]
        self._index = (self._index + 1) % len(self.tails)
        return self.prefix + _STAMP.pack(*nanoseconds_to_stamp(stamp_ns)) + tail


class MagTemplate:
    """Serialised ``sensor_msgs/MagneticField`` messages of the turning sensor: one template,
    stamp and field patched per message.

    The sensor's yaw at stamp t is ``YAW_RATE · (t − t0)`` (t0: the first IMU stamp, the
    IMU's gyro integrates to the same), so the body-frame field is
    ``R_z(yaw)ᵀ · MAG_FIELD``; the covariance is diagonal (0.1 µT)².
    """

    def __init__(self, frame_id: str = "imu_link") -> None:
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import MagneticField

        msg = MagneticField()
        msg.header.frame_id = frame_id
        msg.magnetic_field_covariance = _diagonal(1e-14)
        self._buf = bytearray(serialize_message(msg))
        if self._buf[:2] != b"\x00\x01":
            raise RuntimeError("expected little-endian CDR from rmw")
        end = 16 + len(frame_id.encode()) + 1  # past the frame_id's NUL
        self._field_offset = end + (-(end - 4) % 8)  # first float64 (CDR alignment)

    def make(self, stamp_ns: int, t0_ns: int) -> bytes:
        """The message stamped ``stamp_ns`` for a yaw of ``YAW_RATE · (stamp − t0)``."""
        yaw = YAW_RATE * (stamp_ns - t0_ns) * 1e-9
        c, s = math.cos(yaw), math.sin(yaw)
        mx, my, mz = MAG_FIELD
        _STAMP.pack_into(self._buf, 4, *nanoseconds_to_stamp(stamp_ns))
        _VECTOR.pack_into(self._buf, self._field_offset, c * mx + s * my, c * my - s * mx, mz)
        return bytes(self._buf)


class Malformer:
    """Bad messages for the soak run, one kind chosen uniformly per call.

    Kinds: ``nan``, ``inf`` (±Inf) and ``huge`` (±1e30) in one random gyro/accel component,
    ``zero_accel`` (accel = 0), ``stale`` (stamp equal to the previous one or 1 µs … 50 ms
    older). The estimator rejects every one except a zero or huge acceleration with a valid
    gyro, which it uses for gyro propagation only (an impact, a broken accelerometer: the
    output stays valid); :attr:`degraded` says whether the last message was such a one, and
    :attr:`stale` its ``(stamp, good stamp it is stale against)`` (ns) if it was a stale one,
    else None: if the node never received that good one (lost on the way), the stale stamp is
    in sequence for the node.
    """

    KINDS = ("nan", "inf", "huge", "zero_accel", "stale")

    def __init__(self, seed: int = 2, frame_id: str = "imu_link") -> None:
        self.rng = random.Random(seed)
        self.frame_id = frame_id
        self.counts = dict.fromkeys(self.KINDS, 0)
        self.degraded = False
        self.stale: tuple[int, int] | None = None

    def make(self, stamp_ns: int, previous_stamp_ns: int) -> bytes:
        kind = self.rng.choice(self.KINDS)
        self.counts[kind] += 1
        values = [0.0, 0.0, YAW_RATE, 0.0, 0.0, GRAVITY]
        self.degraded = False
        self.stale = None
        if kind in ("nan", "inf", "huge"):
            sign = self.rng.choice((-1.0, 1.0))
            bad = {"nan": math.nan, "inf": sign * math.inf, "huge": sign * 1e30}[kind]
            index = self.rng.randrange(6)
            values[index] = bad
            self.degraded = kind == "huge" and index >= 3
        elif kind == "zero_accel":
            values[3:] = [0.0, 0.0, 0.0]
            self.degraded = True
        else:
            back = self.rng.choice((0, 1_000, 1_000_000, 50_000_000))
            stamp_ns = previous_stamp_ns - back
            self.stale = (stamp_ns, previous_stamp_ns)
        return serialise_imu(stamp_ns, gyro=values[:3], accel=values[3:], frame_id=self.frame_id)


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
    from sensor_msgs.msg import Imu, MagneticField

    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    _lower_timer_slack()
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_imu_source")
    publisher = node.create_publisher(Imu, args.topic, qos_profile_sensor_data)
    templates = ImuTemplates(frame_id=args.frame_id)
    mag = publish_mag = None
    if args.mag_rate > 0:
        mag = MagTemplate(args.frame_id)
        publish_mag = node.create_publisher(MagneticField, args.mag_topic,
                                            qos_profile_sensor_data).publish
    deadline = time.monotonic() + args.match_timeout
    while publisher.get_subscription_count() < args.wait_subscribers and not stop.requested:
        if time.monotonic() > deadline:
            raise SystemExit(f"imu_source: no {args.wait_subscribers} subscriber(s) matched")
        time.sleep(0.01)
    print(json.dumps({"event": "started"}), flush=True)
    stamps = array("q")
    degraded = array("q")  # stamps of the malformed messages usable for gyro propagation
    stale = array("q")  # (stale stamp, the good stamp it is stale against) pairs
    publish = publisher.publish
    malformer = Malformer(frame_id=args.frame_id) if args.malformed > 0 else None
    chance = random.Random(3).random
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    begin = start = time.monotonic()
    end = start + args.duration if args.duration > 0 else math.inf
    next_gap = start + args.gap_every if args.gap_every > 0 else math.inf
    sent = gaps = skipped = 0
    max_burst = max(1, round(args.max_burst * args.rate))
    stamp = 0
    mag_period = 1.0 / args.mag_rate if mag is not None else math.inf
    mag_start, mag_sent, t0_ns = start, 0, None  # t0_ns: first IMU stamp (yaw 0)
    while not stop.requested:
        now = time.monotonic()
        if now >= end:
            break
        if now >= next_gap:  # pause: the schedule's missed slots are dropped, not caught up
            time.sleep(args.gap)
            gaps += 1
            next_gap += args.gap_every
            now = time.monotonic()
            if period:
                start += max(int((now - start) / period) - sent, 0) * period
            if mag is not None:
                mag_start += max(int((now - mag_start) / mag_period) - mag_sent, 0) * mag_period
        due = int((now - start) / period) + 1 if period else sent + 64
        if period and due - sent > max_burst:  # woken very late: skip, don't flood
            skipped += due - sent - max_burst
            start += (due - sent - max_burst) * period
            due = sent + max_burst
        while sent < due:
            previous, stamp = stamp, time.time_ns()
            if malformer is not None and chance() < args.malformed:
                publish(malformer.make(stamp, previous))
                if malformer.degraded:
                    degraded.append(stamp)
                if malformer.stale is not None:
                    stale.extend(malformer.stale)
                stamp = previous  # the next stale message refers to the last good stamp
            else:
                publish(templates.next(stamp))
                stamps.append(stamp)
            if t0_ns is None:
                t0_ns = stamp
            sent += 1
        if mag is not None:  # the magnetometer's own schedule, checked at every wake-up
            mag_due = int((time.monotonic() - mag_start) / mag_period) + 1
            if mag_due - mag_sent > 1:  # late by more than one period: skip, don't flood
                mag_start += (mag_due - mag_sent - 1) * mag_period
                mag_due = mag_sent + 1
            while mag_sent < mag_due:
                publish_mag(mag.make(time.time_ns(), t0_ns or 0))
                mag_sent += 1
        if period:
            wake = min(start + sent * period, mag_start + mag_sent * mag_period)
            time.sleep(max(0.0, wake - time.monotonic()))
    elapsed = time.monotonic() - begin
    if args.stamps_out:
        with open(args.stamps_out, "wb") as out:
            stamps.tofile(out)
    if args.degraded_out:
        with open(args.degraded_out, "wb") as out:
            degraded.tofile(out)
    if args.stale_out:
        with open(args.stale_out, "wb") as out:
            stale.tofile(out)
    node.destroy_node()
    rclpy.try_shutdown()
    return {"event": "done", "sent": sent, "good": len(stamps), "seconds": elapsed,
            "rate": sent / max(elapsed, 1e-9), "gaps": gaps, "mag_sent": mag_sent,
            "skipped": skipped, "malformed": malformer.counts if malformer else {}}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=EXAMPLE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=1000.0, help="Hz; 0 = as fast as possible")
    parser.add_argument("--mag-rate", type=float, default=0.0, help="Hz of sensor_msgs/"
                        "MagneticField on --mag-topic (constant field turning with the "
                        "source's yaw); 0 = none")
    parser.add_argument("--mag-topic", default="imu/mag")
    parser.add_argument("--duration", type=float, default=0.0, help="s; 0 = until SIGINT/TERM")
    parser.add_argument("--topic", default="imu/data_raw")
    parser.add_argument("--frame-id", default="imu_link")
    parser.add_argument("--wait-subscribers", type=int, default=1)
    parser.add_argument("--match-timeout", type=float, default=20.0, help="s")
    parser.add_argument("--stamps-out", help="write good messages' stamps (int64 ns) here")
    parser.add_argument("--degraded-out", help="write the stamps (int64 ns) of the malformed "
                        "messages with a zero or huge acceleration (gyro-only) here")
    parser.add_argument("--stale-out", help="write (stale stamp, the good stamp it is stale "
                        "against) pairs (int64 ns) of the stale malformed messages here")
    parser.add_argument("--malformed", type=float, default=0.0, help="fraction of bad messages")
    parser.add_argument("--gap-every", type=float, default=0.0, help="s between pauses; 0 = none")
    parser.add_argument("--gap", type=float, default=0.15, help="pause length, s")
    parser.add_argument("--max-burst", type=float, default=0.02,
                        help="s of messages sent back to back after a late wake-up; slots "
                        "further behind are skipped (counted), not flooded")
    summary = run(parser.parse_args(argv))
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

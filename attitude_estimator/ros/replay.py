"""Play a rosbag2 bag into ROS 2, with its recorded timing, as ``ros2 bag play`` does.

``python -m attitude_estimator.ros.replay BAG [--rate R] [--loop [N]] [--topics T ...]
[--start S] [--duration D] [--wait-timeout T] [--delay D] [--imu-topic T] [--mag-topic T]``

Every chosen topic is published as raw CDR (no decode / encode), message ``k`` at wall time
``t0 + (bag_time_k − bag_time_first) / R``. Before the first message the player waits until
the IMU topic has at least one subscriber (error after ``--wait-timeout`` s), then ``--delay``
s more so the subscriber's side of the DDS match settles too. The IMU topic is
``--imu-topic`` where a bag holds several ``Imu`` topics (a MAVROS bag:
``/mavros/imu/data_raw``; default as :func:`attitude_estimator.data.bags.imu_topic` chooses);
``--topics`` plays only those (plus ``--mag-topic`` if given); without them every topic is
played. A progress bar (on a terminal) counts the published messages. ``--loop N`` plays N times,
``--loop`` alone forever: each pass repeats the same stamps, so a subscriber sees a backward
time jump at every restart, exactly as with a real bag loop.

QoS: every publisher is RELIABLE, VOLATILE, KEEP_LAST 1000. A reliable publisher matches
reliable and best-effort (sensor-data) subscribers alike, and the deep queue means the player
itself never drops a message locally.
"""

from __future__ import annotations

import argparse
import importlib
import re
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from attitude_estimator.data.bags import (
    BagError,
    bag_time_span,
    bag_topics,
    imu_topic,
    iter_raw,
    mag_topic,
    message_counts,
)

QUEUE_DEPTH = 1000
LINGER = 0.5  # s between the last message and destroying the publishers


@dataclass
class PlaybackSummary:
    """What a playback did: passes completed and messages published per topic."""

    loops: int = 0
    published: dict[str, int] = field(default_factory=dict)


_MSGTYPE = re.compile(r"(?P<package>[a-z][a-z0-9_]*)/msg/(?P<name>[A-Z][A-Za-z0-9]*)")


def message_class(msgtype: str) -> type:
    """``"sensor_msgs/msg/Imu"`` → the Python class ``sensor_msgs.msg.Imu``.

    Only names of the form ``<package>/msg/<Name>`` (identifiers) are accepted: the type comes
    from the bag file, and nothing but a ROS message module may be imported because of it.
    """
    match = _MSGTYPE.fullmatch(msgtype)
    if match is None:
        raise BagError(f"message type {msgtype!r} is not of the form <package>/msg/<Name>")
    package, name = f"{match['package']}.msg", match["name"]
    try:
        return getattr(importlib.import_module(package), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type {msgtype} is not installed ({package}.{name})") from None


def _topics(path: Path, requested: list[str] | None, imu_name: str | None = None,
            mag_name: str | None = None) -> tuple[dict[str, str], str]:
    """(``{topic: msgtype}`` to play, the IMU topic) of a bag."""
    available = bag_topics(path)
    imu = imu_topic(available, path, imu_name)
    mag = mag_topic(available, path, mag_name)
    if not requested:
        return available, imu
    chosen = {}
    for topic in [*requested, *([mag] if mag_name else [])]:
        name = topic if topic.startswith("/") else "/" + topic
        if name not in available:
            raise BagError(f"{path}: no topic {name} (bag has {', '.join(sorted(available))})")
        chosen[name] = available[name]
    return chosen, imu


def play(
    path: str | Path,
    node: object,
    *,
    rate: float = 1.0,
    loops: int | None = 1,
    topics: list[str] | None = None,
    start: float | None = None,
    duration: float | None = None,
    wait_timeout: float = 10.0,
    delay: float = 0.5,
    stop: Callable[[], bool] = lambda: False,
    ready: Callable[[], bool] = lambda: True,
    imu_topic: str | None = None,
    mag_topic: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> PlaybackSummary:
    """Publish the bag through publishers created on ``node`` (an ``rclpy.node.Node``).

    Args:
        rate: time scale, > 0 (2 → twice as fast).
        loops: passes, ``None`` → until ``stop()`` returns true.
        topics: topics to play (default: all).
        start, duration: window in s relative to the bag's first message.
        wait_timeout: s to wait for a subscriber on the IMU topic.
        delay: s to wait after that match before the first message.
        stop: polled between messages; true ends playback early.
        ready: polled (within ``wait_timeout``) after the subscriber matched, before
            ``delay``: lets an in-process caller wait until its subscriber has seen the
            publisher too.
        imu_topic: the IMU topic: the one whose subscriber is waited for (if played).
        mag_topic: a MagneticField topic played along with ``topics``.
        progress: called with 1 after every published message.

    Raises:
        BagError: unreadable bag, unknown topic, uninstalled message type, no subscriber.
    """
    if rate <= 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    path = Path(path)
    chosen, imu = _topics(path, topics, imu_topic, mag_topic)
    lo, hi = _window(path, start, duration)
    publishers = _create_publishers(node, chosen)
    try:
        _wait_for_subscriber(publishers.get(imu) or next(iter(publishers.values())),
                             wait_timeout, stop, ready)
        time.sleep(delay)
        summary = PlaybackSummary(published={t: 0 for t in chosen})
        while loops is None or summary.loops < loops:
            if not _one_pass(path, publishers, lo, hi, rate, summary, stop, progress):
                break
            summary.loops += 1
        _drain(publishers)
        return summary
    finally:
        for pub in publishers.values():
            node.destroy_publisher(pub)


def _window(path: Path, start: float | None, duration: float | None) -> tuple[int, int | None]:
    """``(lo, hi)`` bag times (ns, ``hi`` None: to the end) of the window that starts
    ``start`` s after the bag's first message and lasts ``duration`` s."""
    first, _ = bag_time_span(path)
    lo = first + round((start or 0.0) * 1e9)
    return lo, lo + round(duration * 1e9) if duration is not None else None


def _create_publishers(node: object, chosen: dict[str, str]) -> dict[str, object]:
    """Topic → publisher on ``node`` of each ``chosen`` topic (topic → message type), with the
    module docstring's QoS."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=QUEUE_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    return {t: node.create_publisher(message_class(m), t, qos) for t, m in chosen.items()}


def _wait_for_subscriber(gate: object, wait_timeout: float, stop: Callable[[], bool],
                         ready: Callable[[], bool]) -> None:
    """Wait until publisher ``gate`` has a subscriber and ``ready()`` is true; ``BagError``
    after ``wait_timeout`` s, or as soon as ``stop()`` is true."""
    deadline = time.monotonic() + wait_timeout
    while gate.get_subscription_count() < 1 or not ready():
        if time.monotonic() > deadline or stop():
            raise BagError(f"no subscriber on {gate.topic_name} after {wait_timeout:g} s")
        time.sleep(0.01)


def _drain(publishers: dict[str, object]) -> None:
    """Wait until reliable subscribers acknowledged every sample (≤ 5 s a publisher; at once
    for best-effort ones), then :data:`LINGER` s for DDS to send the last samples to
    best-effort subscribers too."""
    from rclpy.duration import Duration

    for pub in publishers.values():
        pub.wait_for_all_acked(Duration(seconds=5))
    time.sleep(LINGER)


def _one_pass(path: Path, publishers: dict, lo: int, hi: int | None, rate: float,
              summary: PlaybackSummary, stop: Callable[[], bool],
              progress: Callable[[int], None] | None = None) -> bool:
    """Publish one pass; False if ``stop()`` ended it early."""
    wall0 = bag0 = None
    for topic, _, bag_time, raw in iter_raw(path, list(publishers), lo, hi):
        if stop():
            return False
        if wall0 is None:
            wall0, bag0 = time.monotonic(), bag_time
        wait = wall0 + (bag_time - bag0) * 1e-9 / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        publishers[topic].publish(raw)
        summary.published[topic] += 1
        if progress is not None:
            progress(1)
    return True


def _parser() -> argparse.ArgumentParser:
    """The command line of :func:`main` (the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.ros.replay",
        description="Play a rosbag2 bag (MCAP / SQLite) into ROS 2 with its recorded timing.",
        epilog="example (keep DDS on loopback):\n"
               "  scripts/isolated .venv/bin/python -m attitude_estimator.ros.replay "
               "bags/px4_sample_log_small --rate 2 --loop 3",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("bag", help="bag folder or .mcap / .db3 file")
    parser.add_argument("--rate", type=float, default=1.0, help="time scale (default 1)")
    parser.add_argument("--loop", nargs="?", type=int, const=0, default=1, metavar="N",
                        help="play N times; without N: forever")
    parser.add_argument("--topics", nargs="+", help="topics to play (default: all)")
    parser.add_argument("--start", type=float, help="s after the bag's first message")
    parser.add_argument("--duration", type=float, help="s to play")
    parser.add_argument("--wait-timeout", type=float, default=10.0,
                        help="s to wait for a subscriber on the IMU topic (default 10)")
    parser.add_argument("--delay", type=float, default=0.5,
                        help="s to wait after the subscriber matched (default 0.5)")
    parser.add_argument("--imu-topic", metavar="TOPIC",
                        help="the Imu topic to wait for a subscriber on, where the bag has "
                             "several (default /imu/data_raw, else the only */data_raw one)")
    parser.add_argument("--mag-topic", metavar="TOPIC",
                        help="a MagneticField topic to play along with --topics")
    return parser


def main(argv: list[str] | None = None) -> int:
    """CLI: one-line error and exit status 1 on failure, 0 when done (or on Ctrl-C)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.rate <= 0 or args.loop < 0:
        parser.error("--rate must be > 0 and --loop N >= 1")
    try:  # fail on a bad bag or topic before starting ROS
        chosen, _ = _topics(Path(args.bag), args.topics, args.imu_topic, args.mag_topic)
        counts = message_counts(args.bag)
    except BagError as error:
        print(f"replay: error: {error}", file=sys.stderr)
        return 1
    whole = args.start is None and args.duration is None and args.loop
    total = sum(counts[t] for t in chosen) * args.loop if whole else None
    try:
        summary = _play_in_ros(args, total)
    except BagError as error:
        print(f"replay: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    counts = ", ".join(f"{t}: {n}" for t, n in summary.published.items())
    print(f"replay: {summary.loops} pass(es) of {args.bag} ({counts})")
    return 0


def _play_in_ros(args: argparse.Namespace, total: int | None) -> PlaybackSummary:
    """Start rclpy, :func:`play` as the command line ``args`` say (a progress bar of ``total``
    messages, None: unknown) until done, SIGTERM or Ctrl-C (``KeyboardInterrupt``), and shut
    rclpy down again."""
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from attitude_estimator.data.progress import progress_bar

    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: KeyboardInterrupt
    node = Node("bag_player")
    try:
        with progress_bar(f"replaying {args.bag}", total) as bar:
            return play(
                args.bag, node, rate=args.rate, loops=args.loop or None, topics=args.topics,
                start=args.start, duration=args.duration, wait_timeout=args.wait_timeout,
                delay=args.delay, stop=lambda: bool(stopping), imu_topic=args.imu_topic,
                mag_topic=args.mag_topic, progress=bar.update,
            )
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())

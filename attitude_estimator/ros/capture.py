"""Record the estimator's output to CSV (or to a bag), and summarise a recorded CSV.

Record (needs ROS 2)::

    python -m attitude_estimator.ros.capture OUTPUT.csv [--topics attitude imu/data] [--count N]
        [--timeout T] [--wait-timeout W]

writes ``t,qw,qx,qy,qz`` per message (``t`` = header stamp as ``sec.nanosec``, exact; the
quaternion sensor → world, core order w, x, y, z, full precision). ``attitude`` is a
``geometry_msgs/msg/QuaternionStamped``, ``imu/data`` a ``sensor_msgs/msg/Imu`` (its
orientation). With several topics the first goes to ``OUTPUT.csv``, each further one to
``OUTPUT_<topic>.csv``. An ``OUTPUT`` not ending in ``.csv`` is written as a rosbag2 MCAP bag
(raw messages, bag time = receive time). Recording ends after ``--count`` messages on the first
topic, after ``--timeout`` s without any message (once one arrived), or on Ctrl-C / SIGTERM;
with no message within ``--wait-timeout`` s it fails (exit 1). Subscriptions are reliable if
every publisher of the topic is, else best effort (as ``ros2 topic echo`` adapts), depth 100 000.

Summarise (ROS-free)::

    python -m attitude_estimator.ros.capture OUTPUT.csv --summarise BAG [--plot PNG]

prints roll / pitch / yaw over time and the accuracy against the bag's reference
(:func:`attitude_estimator.evaluation.metrics.evaluate_trial`, rows matched by exact stamp).
"""

from __future__ import annotations

import argparse
import csv
import signal
import sys
import time
from pathlib import Path

import numpy as np

from attitude_estimator.data.ros_convention import quaternion_from_ros

QUEUE_DEPTH = 100_000  # subscription history: nothing lost while the writer catches up
CSV_HEADER = ("t", "qw", "qx", "qy", "qz")
TOPIC_TYPES = {"attitude": "geometry_msgs/msg/QuaternionStamped", "imu/data": "sensor_msgs/msg/Imu"}


class RecordError(Exception):
    """Recording or summarising failed; one-line message."""


# --- CSV ------------------------------------------------------------------------------------


def csv_row(sec: int, nanosec: int, wxyz: tuple[float, float, float, float]) -> list[str]:
    """One CSV row: exact stamp text ``sec.nanosec`` and ``repr`` floats (round-trip exact)."""
    return [f"{sec}.{nanosec:09d}"] + [repr(float(v)) for v in wxyz]


def read_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a recorded CSV → (stamps in integer ns (M,), quaternions w, x, y, z (M, 4))."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as error:
        raise RecordError(f"{path}: cannot read ({error.strerror})") from None
    if not rows or tuple(rows[0]) != CSV_HEADER:
        raise RecordError(f"{path}: not a recorded CSV (header must be {','.join(CSV_HEADER)})")
    try:
        ns = [_text_to_ns(r[0]) for r in rows[1:]]
        q = [[float(v) for v in r[1:5]] for r in rows[1:]]
    except (ValueError, IndexError):
        raise RecordError(f"{path}: malformed row") from None
    return np.asarray(ns, dtype=np.int64), np.asarray(q, dtype=np.float64).reshape(-1, 4)


def _text_to_ns(text: str) -> int:
    sec, _, frac = text.partition(".")
    return int(sec) * 1_000_000_000 + int((frac + "000000000")[:9])


# --- summary (ROS-free) ---------------------------------------------------------------------


def align(stamps_ns: np.ndarray, recorded_ns: np.ndarray, recorded_q: np.ndarray) -> np.ndarray:
    """(N, 4) recorded quaternions at the IMU stamps (exact ns match), NaN where none."""
    from attitude_estimator.data.bags import match_exact

    return match_exact(stamps_ns, recorded_ns, recorded_q)


def summarise(csv_path: str | Path, bag: str | Path, rows: int = 12,
              plot: str | Path | None = None) -> str:
    """Text summary of a recorded CSV against the bag it was produced from."""
    from attitude_estimator.core import quaternion as quat
    from attitude_estimator.data.bags import BagError, load_bag
    from attitude_estimator.evaluation import metrics

    try:
        recording = load_bag(bag)
    except BagError as error:
        raise RecordError(str(error)) from None
    ns, q = read_csv(csv_path)
    estimate = align(recording.extra["stamps_ns"], ns, q)
    have = np.all(np.isfinite(estimate), axis=1)
    lines = [f"{len(ns)} estimates for {len(recording)} IMU samples of {recording.name} "
             f"({100.0 * have.mean():.1f} % covered)"]
    header = f"{'t [s]':>9} {'roll':>8} {'pitch':>8} {'yaw':>8}"
    if recording.reference is not None:
        header += f" | {'ref roll':>8} {'ref pitch':>9}"
    lines += [header + "   (degrees)"]
    t0 = recording.stamps[0]
    for i in np.linspace(0, len(recording) - 1, rows).astype(int):
        if not have[i]:
            continue
        r, p, y = np.degrees(quat.to_euler(estimate[i]))
        line = f"{recording.stamps[i] - t0:9.2f} {r:8.2f} {p:8.2f} {y:8.2f}"
        if recording.reference is not None and np.all(np.isfinite(recording.reference[i])):
            rr, rp, _ = np.degrees(quat.to_euler(recording.reference[i]))
            line += f" | {rr:8.2f} {rp:9.2f}"
        lines.append(line)
    if recording.reference is None:
        lines.append("bag has no reference attitude: no accuracy")
    else:
        scores = metrics.evaluate_trial(estimate, recording)
        what = "motion phases" if recording.movement is not None else "all samples"
        lines.append(f"inclination RMSE vs {recording.kind} reference over {what}: "
                     f"{scores.inclination_rmse_deg:.3f} deg ({scores.scored_samples} samples)")
        if scores.roll_rms_deg is not None:
            lines.append(f"roll / pitch RMS difference to PX4 EKF2: {scores.roll_rms_deg:.3f} / "
                         f"{scores.pitch_rms_deg:.3f} deg")
    if plot is not None:
        lines.append(f"plot: {_plot(recording, estimate, Path(plot))}")
    return "\n".join(lines)


def _plot(recording: object, estimate: np.ndarray, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from attitude_estimator.core import quaternion as quat

    t = recording.stamps - recording.stamps[0]
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 5))
    for ax, k, name in zip(axes, (0, 1), ("roll", "pitch"), strict=True):
        ok = np.all(np.isfinite(estimate), axis=1)
        ax.plot(t[ok], np.degrees(quat.to_euler(estimate[ok])[k]), label="attitude_estimator")
        if recording.reference is not None:
            ref_ok = np.all(np.isfinite(recording.reference), axis=1)
            ax.plot(t[ref_ok], np.degrees(quat.to_euler(recording.reference[ref_ok])[k]),
                    "--", label=f"reference ({recording.kind})")
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(True)
    axes[0].legend(loc="upper right")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(f"{recording.name}: live /attitude")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --- recording (rclpy) ----------------------------------------------------------------------


def _outputs(output: Path, topics: list[str]) -> list[Path]:
    if output.suffix != ".csv":
        return [output]
    return [output] + [
        output.with_name(f"{output.stem}_{t.strip('/').replace('/', '_')}.csv") for t in topics[1:]
    ]


def record(output: str | Path, topics: list[str], count: int | None, timeout: float,
           wait_timeout: float) -> dict[str, int]:
    """Record ``topics`` into ``output`` (see module doc); returns messages per topic."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from rclpy.signals import SignalHandlerOptions

    from attitude_estimator.ros.replay import message_class

    output = Path(output)
    unknown = [t for t in topics if t.strip("/") not in TOPIC_TYPES]
    if unknown:
        raise RecordError(f"cannot record {', '.join(unknown)} (known: {', '.join(TOPIC_TYPES)})")
    types = {t: TOPIC_TYPES[t.strip("/")] for t in topics}
    output.parent.mkdir(parents=True, exist_ok=True)
    stopping: list[bool] = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: KeyboardInterrupt
    node = Node("attitude_recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    counts = {t: 0 for t in topics}
    sink = _BagSink(output, types) if output.suffix != ".csv" else _CsvSink(output, topics)
    last = [0.0]

    def callback(topic: str, cls: type):
        def on_message(raw: bytes) -> None:
            last[0] = time.monotonic()
            counts[topic] += 1
            sink.write(topic, raw, cls, deserialize_message)

        return on_message

    try:
        subscribed: set[str] = set()
        start = time.monotonic()
        done_at = 0.0
        while not stopping:
            for topic in topics:
                if topic in subscribed:
                    continue
                infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
                if infos:
                    reliable = all(
                        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos
                    )
                    qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE
                                     if reliable else ReliabilityPolicy.BEST_EFFORT)
                    cls = message_class(types[topic])
                    node.create_subscription(cls, topic, callback(topic, cls), qos, raw=True)
                    subscribed.add(topic)
                    print(f"record: subscribed to {node.resolve_topic_name(topic)} "
                          f"({'reliable' if reliable else 'best effort'})", flush=True)
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if count is not None and counts[topics[0]] >= count:
                done_at = done_at or now  # let the other topics' last messages arrive
                if all(counts[t] >= count for t in topics) or now - done_at > 1.0:
                    break
            if last[0] == 0.0 and now - start > wait_timeout:
                raise RecordError(f"no message on {', '.join(topics)} within {wait_timeout:g} s")
            if last[0] and now - last[0] > timeout:
                break
    except KeyboardInterrupt:
        pass
    finally:
        sink.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return counts


class _CsvSink:
    def __init__(self, output: Path, topics: list[str]) -> None:
        self.files = {t: p.open("w", newline="") for t, p in zip(topics, _outputs(output, topics),
                                                                  strict=True)}
        self.writers = {t: csv.writer(f) for t, f in self.files.items()}
        for w in self.writers.values():
            w.writerow(CSV_HEADER)

    def write(self, topic: str, raw: bytes, cls: type, deserialize: object) -> None:
        msg = deserialize(raw, cls)
        q = msg.quaternion if hasattr(msg, "quaternion") else msg.orientation
        stamp = msg.header.stamp
        self.writers[topic].writerow(
            csv_row(stamp.sec, stamp.nanosec, quaternion_from_ros((q.x, q.y, q.z, q.w)))
        )

    def close(self) -> None:
        for f in self.files.values():
            f.close()


class _BagSink:
    def __init__(self, output: Path, types: dict[str, str]) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from attitude_estimator.data.bags import _typestore

        ts = _typestore()
        self.writer = Writer(output, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns = {t: self.writer.add_connection("/" + t.strip("/"), m, typestore=ts)
                      for t, m in types.items()}

    def write(self, topic: str, raw: bytes, cls: type, deserialize: object) -> None:
        self.writer.write(self.conns[topic], time.time_ns(), raw)

    def close(self) -> None:
        self.writer.close()


def main(argv: list[str] | None = None) -> int:
    """CLI: exit 0 when done, 1 with a one-line error."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.ros.capture",
        description="Record /attitude (and imu/data) into CSV t,qw,qx,qy,qz, or summarise one.",
    )
    parser.add_argument("output", help="CSV file (or bag folder if not ending in .csv)")
    parser.add_argument("--topics", nargs="+", default=["attitude"], help="default: attitude")
    parser.add_argument("--count", type=int, help="stop after N messages on the first topic")
    parser.add_argument("--timeout", type=float, default=5.0,
                        help="stop after T s without messages (default 5)")
    parser.add_argument("--wait-timeout", type=float, default=60.0,
                        help="fail if no message within W s (default 60)")
    parser.add_argument("--summarise", metavar="BAG",
                        help="do not record: summarise OUTPUT.csv against BAG")
    parser.add_argument("--plot", metavar="PNG", help="with --summarise: roll/pitch figure")
    args = parser.parse_args(argv)
    try:
        if args.summarise:
            print(summarise(args.output, args.summarise, plot=args.plot))
            return 0
        if Path(args.output).suffix != ".csv" and Path(args.output).exists():
            raise RecordError(f"{args.output}: exists already, not overwriting")
        counts = record(args.output, args.topics, args.count, args.timeout, args.wait_timeout)
    except RecordError as error:
        print(f"record: error: {error}", file=sys.stderr)
        return 1
    print("record: " + ", ".join(f"{t}: {n}" for t, n in counts.items()) + f" -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Bundled bags replayed over real DDS into the real node, in-process (no launch).

The node (:class:`AttitudeEstimatorNode`, default parameters but a reliable input) and a
collector of ``/attitude`` spin in an executor thread; :func:`replay.play` publishes the bag
from the test thread. The live outputs must equal the offline batch (``estimate_batch`` on
``bags.load_bag``) sample for sample, and score the same as ``evaluate``.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from helpers.cli import on_terminal, run_main
from helpers.user_bags import write_user_bag
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.data.bags import bag_time_span, load_bag, message_counts
from attitude_estimator.data.estimates_csv import read_estimates
from attitude_estimator.data.ros_convention import quaternion_from_ros, stamp_to_nanoseconds
from attitude_estimator.evaluation import metrics, trial
from attitude_estimator.evaluation.bag_summary import summarise
from attitude_estimator.ros import capture, replay
from attitude_estimator.ros.node import AttitudeEstimatorNode

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / "bags"
REPLAY_RATE = 4.0  # × real time
MAX_LEAD = 300  # IMU messages the player may run ahead of the node
INPUT_QUEUE_DEPTH = 100_000  # the node's input queue: no overflow while it catches up
TIMEOUT = 30.0


def wait_for(predicate: Callable[[], bool], timeout: float = TIMEOUT) -> bool:
    """Poll ``predicate`` (DDS work happens in the executor thread) until true or timeout."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return predicate()
        time.sleep(0.005)
    return True


class Live:
    """Node + ``/attitude`` collector spinning in a thread, and a player node."""

    def __init__(self, imu_topic: str | None = None, use_mag: bool = False) -> None:
        # a reliable input (the player publishes reliably; best effort lost 3 % of a bag on a
        # loaded CI host, and bit-for-bit needs every sample) with a queue deep enough for the
        # executor to catch up;
        # `imu_topic` remaps the node's input as a user would for a MAVROS bag. The bags carry
        # /imu/mag: `use_mag` false compares the 6D estimate that evaluate scores.
        remap = ["--ros-args", "-r", f"imu/data_raw:={imu_topic}"] if imu_topic else None
        self.node = AttitudeEstimatorNode(
            parameter_overrides=[Parameter("qos_depth", value=INPUT_QUEUE_DEPTH),
                                 Parameter("qos_reliability", value="reliable"),
                                 Parameter("use_mag", value=use_mag)],
            cli_args=remap)
        self.imu_topic = imu_topic or "/imu/data_raw"
        self.collector = Node("replay_test_collector")
        self.raw: list[bytes] = []
        self.collector.create_subscription(
            QuaternionStamped, "/attitude", self.raw.append,
            QoSProfile(depth=200_000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.player = Node("replay_test_player")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.executor.add_node(self.collector)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        assert wait_for(lambda: self.node.attitude_publisher.get_subscription_count() >= 1
                        and self.collector.count_publishers("/attitude") >= 1)

    def play(self, bag: Path, **kwargs: object) -> replay.PlaybackSummary:
        """Replay at REPLAY_RATE, but never more than MAX_LEAD IMU messages ahead of what the
        node has received (a loaded host slows the node below 4× real time: both best effort
        and the player's 1000-deep reliable history then lost messages, 3–25 % of a bag)."""
        counts = message_counts(bag)
        played = kwargs.get("topics") or list(counts)
        imu_share = counts.get(self.imu_topic, 0) / max(sum(counts[t] for t in played), 1)
        published = 0

        def keep_pace(n: int) -> None:
            nonlocal published
            published += n
            deadline = time.monotonic() + TIMEOUT
            while (published * imu_share - self.node.counts["received"] > MAX_LEAD
                   and time.monotonic() < deadline):
                time.sleep(0.001)

        return replay.play(bag, self.player, rate=REPLAY_RATE, delay=0.0,
                           ready=self.matched, progress=keep_pace, **kwargs)

    def matched(self) -> bool:
        """The node sees the player's IMU publisher (and, when it uses the magnetometer, the
        player's /imu/mag publisher sees the node's subscription): no first message lost."""
        imu = self.node.count_publishers(self.imu_topic) >= 1
        if not self.node.estimator_parameters.use_mag:
            return imu
        return (imu and self.node.count_publishers("/imu/mag") >= 1
                and self.player.count_subscribers("/imu/mag") >= 1)

    def outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps ns (M,), quaternions w, x, y, z (M, 4)) received on /attitude."""
        msgs = [deserialize_message(b, QuaternionStamped) for b in list(self.raw)]
        ns = np.array([stamp_to_nanoseconds(m.header.stamp.sec, m.header.stamp.nanosec)
                       for m in msgs], dtype=np.int64)
        q = np.array([quaternion_from_ros((m.quaternion.x, m.quaternion.y, m.quaternion.z,
                                           m.quaternion.w)) for m in msgs]).reshape(-1, 4)
        return ns, q

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=10)
        for node in (self.node, self.collector, self.player):
            node.destroy_node()


@pytest.fixture
def live(rclpy_context: object) -> Live:
    session = Live()
    yield session
    session.close()


BUNDLED = ["px4_sample_log_small", "px4_sample_appended_multiple", "broad_09_breaks_clip"]


@pytest.mark.dds
@pytest.mark.parametrize("name", BUNDLED)
def test_live_replay_equals_offline_batch_and_evaluate(live: Live, name: str) -> None:
    bag = BAGS / name
    rec = load_bag(bag)
    params = live.node.estimator_parameters
    offline = estimate_batch(rec.stamps, rec.gyro, rec.accel, params)
    accepted = np.array([o.accepted for o in offline.outcomes])
    assert accepted.all(), "bundled bags hold only valid samples"

    summary = live.play(bag)
    assert summary.loops == 1 and summary.published["/imu/data_raw"] == len(rec)
    wait_for(lambda: len(live.raw) >= len(rec))
    counts = live.node.counts
    assert counts["received"] == len(rec), counts  # nothing lost on the way in
    assert counts["invalid_output"] == 0
    ns, q = live.outputs()
    assert len(ns) == len(rec)  # every IMU message produced an output
    np.testing.assert_array_equal(ns, rec.stamps_ns)
    max_diff = float(np.max(np.abs(q - offline.quaternions)))
    print(f"{name}: {len(ns)} outputs, live vs offline max |Δq| = {max_diff:.3g}")
    assert max_diff <= 1e-9

    offline_result = trial.evaluate_recording(rec, params, [], "auto")  # as evaluate does
    live_scores = metrics.evaluate_trial(q, offline_result.recording)  # (reference shifted)
    assert live_scores.scored_samples == offline_result.scores.scored_samples > 0
    assert live_scores.inclination_rmse_deg == pytest.approx(
        offline_result.scores.inclination_rmse_deg, abs=1e-9)
    if rec.kind == "px4":
        assert live_scores.roll_rms_deg == pytest.approx(offline_result.scores.roll_rms_deg,
                                                         abs=1e-9)
        print(f"{name}: roll / pitch RMS vs EKF2 {live_scores.roll_rms_deg:.3f} / "
              f"{live_scores.pitch_rms_deg:.3f} deg")


@pytest.mark.dds
def test_loop_replay_resets_once_per_restart(live: Live) -> None:
    bag = BAGS / "px4_sample_log_small"
    rec = load_bag(bag)
    n = len(rec)
    passes = 3
    looped = estimate_batch(np.tile(rec.stamps, passes), np.tile(rec.gyro, (passes, 1)),
                            np.tile(rec.accel, (passes, 1)), live.node.estimator_parameters)
    outputs = sum(o.accepted for o in looped.outcomes)  # what the core accepts of the loops
    summary = live.play(bag, loops=passes, topics=["/imu/data_raw"])
    assert summary.loops == passes and summary.published == {"/imu/data_raw": passes * n}
    wait_for(lambda: len(live.raw) >= outputs)
    counts = live.node.counts
    assert counts["received"] == passes * n
    assert counts["reset"] == passes - 1  # one backward jump per restart, same stamps
    assert counts["invalid_output"] == 0
    ns, q = live.outputs()
    assert len(ns) == outputs >= passes * (n - 1)
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    np.testing.assert_array_equal(ns[:len(ns) // passes], rec.stamps_ns[:len(ns) // passes])
    assert np.count_nonzero(np.diff(ns) < 0) == passes - 1  # the same stamps again


@pytest.mark.dds
def test_start_and_duration_select_a_window(live: Live) -> None:
    bag = BAGS / "px4_sample_log_small"
    ns = load_bag(bag).stamps_ns
    lo = bag_time_span(bag)[0] + 2_000_000_000  # relative to the bag's first message
    expected = int(np.sum((ns >= lo) & (ns < lo + 1_000_000_000)))
    summary = live.play(bag, start=2.0, duration=1.0)
    assert summary.published["/imu/data_raw"] == expected > 150
    wait_for(lambda: len(live.raw) >= expected)
    out_ns, _ = live.outputs()
    assert out_ns[0] >= lo and len(out_ns) == expected


@pytest.mark.dds
def test_replay_cli_and_capture_in_subprocesses(live: Live, tmp_path: Path) -> None:
    """`python -m ...replay` and `...capture` as a user runs them, against the in-process node."""
    bag = BAGS / "px4_sample_appended_multiple"
    n = len(load_bag(bag))
    csv_path = tmp_path / "attitude.csv"
    capture = subprocess.Popen(
        [sys.executable, "-m", "attitude_estimator.ros.capture", str(csv_path), "--count", str(n),
         "--wait-timeout", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: live.node.attitude_publisher.get_subscription_count() >= 2)
        player = subprocess.run(
            [sys.executable, "-m", "attitude_estimator.ros.replay", str(bag), "--rate", "4",
             "--wait-timeout", "30"], capture_output=True, text=True, timeout=120)
        assert player.returncode == 0, player.stderr
        out, err = capture.communicate(timeout=60)
    finally:
        capture.kill()
    assert capture.returncode == 0, err
    assert f"capture: attitude: {n} -> {csv_path}" in out
    ns, q = read_estimates(csv_path)
    live_ns, live_q = live.outputs()
    assert len(ns) == n
    np.testing.assert_array_equal(ns, live_ns)
    np.testing.assert_array_equal(q, live_q)  # CSV round-trips the floats exactly
    text = summarise(csv_path, bag)
    assert "100.0 % covered" in text and "PX4 EKF2" in text
    cli = subprocess.run([sys.executable, "-m", "attitude_estimator.ros.capture", str(csv_path),
                          "--summarise", str(bag)], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0 and cli.stdout.strip() == text


@pytest.mark.dds
def test_capture_records_the_inputs_into_a_bag_the_tools_read(rclpy_context: object,
                                                              tmp_path: Path) -> None:
    """`capture BAG --topics imu/data_raw imu/mag attitude` beside the running node: the bag
    holds the IMU and magnetometer samples as sent and the estimate, and reads back as a
    recording (the estimate as its reference) — what a drone engineer records in flight."""
    bag = BAGS / "px4_sample_appended_multiple"
    source = load_bag(bag)
    out = tmp_path / "flight"
    session = Live(use_mag=True)
    capture = subprocess.Popen(
        [sys.executable, "-m", "attitude_estimator.ros.capture", str(out), "--topics",
         "imu/data_raw", "imu/mag", "attitude", "--timeout", "3", "--wait-timeout", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: session.node.attitude_publisher.get_subscription_count() >= 2)
        player = session.player  # capture subscribes to the inputs once their publishers exist

        def all_matched() -> bool:  # the node's and capture's readers on both inputs
            inputs = [pub for pub in player.publishers
                      if pub.topic_name in ("/imu/data_raw", "/imu/mag")]
            return len(inputs) == 2 and all(p.get_subscription_count() >= 2 for p in inputs)

        replay.play(bag, player, rate=REPLAY_RATE, delay=0.0, ready=all_matched)
        assert wait_for(lambda: len(session.raw) >= len(source))
        _, err = capture.communicate(timeout=90)  # ends 3 s after the last message
        published = len(session.raw)
    finally:
        capture.kill()
        session.close()
    assert capture.returncode == 0, err
    captured = load_bag(out, reference_topic="/attitude")
    np.testing.assert_array_equal(captured.stamps_ns, source.stamps_ns)
    np.testing.assert_array_equal(captured.gyro, source.gyro)
    np.testing.assert_array_equal(captured.mag_stamps_ns, source.mag_stamps_ns)
    np.testing.assert_array_equal(captured.mag, source.mag)
    assert len(captured.reference_stamps_ns) == published


@pytest.mark.dds
def test_replay_cli_errors_are_one_line(rclpy_context: object, tmp_path: Path) -> None:
    cut = tmp_path / "cut"
    cut.mkdir()
    src = next((BAGS / "px4_sample_log_small").glob("*.mcap"))
    (cut / "metadata.yaml").write_text((BAGS / "px4_sample_log_small/metadata.yaml").read_text())
    (cut / src.name).write_bytes(src.read_bytes()[:4000])
    cases = [
        ([str(tmp_path / "missing")], "no such bag"),
        ([str(cut)], "truncated"),
        ([str(BAGS / "px4_sample_log_small"), "--topics", "/nope"], "no topic /nope"),
        ([str(BAGS / "px4_sample_log_small"), "--wait-timeout", "0.5",
          "--topics", "/ground_truth/attitude"], "no subscriber"),
        ([str(BAGS / "px4_sample_log_small"), "--imu-topic", "/imu/mag"], "not a Imu"),
    ]
    for args, text in cases:
        if "no subscriber" in text:  # past the bag checks, into ROS: its own process
            result = subprocess.run([sys.executable, "-m", "attitude_estimator.ros.replay",
                                     *args], capture_output=True, text=True, timeout=60)
        else:  # refused before rclpy starts: in-process
            result = run_main(replay.main, *args)
        assert result.returncode == 1, (args, result.stderr)
        assert "Traceback" not in result.stderr
        assert text in result.stderr
        assert result.stderr.strip().startswith("replay: error:")


def test_capture_cli_errors_are_one_line(tmp_path: Path) -> None:
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("a,b\n1,2\n")
    cases = [
        ([str(tmp_path / "missing.csv"), "--summarise", str(BAGS / "px4_sample_log_small")],
         "cannot read"),
        ([str(bad_csv), "--summarise", str(BAGS / "px4_sample_log_small")],
         "not an estimates CSV"),
        ([str(bad_csv), "--summarise", str(tmp_path / "nobag")], "no such bag"),
        ([str(tmp_path / "x.csv"), "--topics", "odom"], "cannot capture odom"),
        ([str(tmp_path / "x.csv"), "--topics", "imu/mag"], "into a bag"),
    ]
    for args, text in cases:
        result = run_main(capture.main, *args)  # refused before rclpy starts: in-process
        assert result.returncode == 1, (args, result.stderr)
        assert "Traceback" not in result.stderr and text in result.stderr
        assert result.stderr.startswith("capture: error:")
        assert len(result.stderr.strip().splitlines()) == 1


def test_message_types_from_a_bag_only_import_ros_message_modules():
    """The type names come from the bag file: only <package>/msg/<Name> may be imported."""
    from sensor_msgs.msg import Imu

    assert replay.message_class("sensor_msgs/msg/Imu") is Imu
    for bad in ("os.path/msg/X", "subprocess/Popen", "../x/msg/Y", "os/msg/system; rm",
                "sensor_msgs/srv/SetCameraInfo"):
        with pytest.raises(replay.BagError):
            replay.message_class(bad)


@pytest.mark.dds
def test_bag_with_several_imu_topics_replayed_on_the_chosen_one(rclpy_context: object,
                                                               tmp_path: Path) -> None:
    """A bag with two Imu topics (neither the default name): the player needs --imu-topic
    and waits for that topic's subscriber; the node, remapped onto it, estimates what the
    offline batch does."""

    bag = write_user_bag(tmp_path / "two", raw_topic="/drone/imu_a",
                         reference_topic="/drone/imu_b")
    rec = load_bag(bag, imu_topic="/drone/imu_a")
    session = Live(imu_topic="/drone/imu_a")
    try:
        with pytest.raises(replay.BagError, match="several Imu topics"):
            session.play(bag)
        summary = session.play(bag, imu_topic="/drone/imu_a", wait_timeout=20.0)
        assert summary.published["/drone/imu_a"] == len(rec)
        wait_for(lambda: len(session.raw) >= len(rec))
        ns, q = session.outputs()
        offline = estimate_batch(rec.stamps, rec.gyro, rec.accel,
                                 session.node.estimator_parameters)
        np.testing.assert_array_equal(ns, rec.stamps_ns)
        assert float(np.max(np.abs(q - offline.quaternions))) <= 1e-9
    finally:
        session.close()


@pytest.mark.dds
def test_replay_cli_shows_progress_on_a_terminal(rclpy_context: object, tmp_path: Path
                                                 ) -> None:

    bag = write_user_bag(tmp_path / "mavros")
    session = Live(imu_topic="/mavros/imu/data_raw")
    try:
        status, shown = on_terminal([sys.executable, "-m", "attitude_estimator.ros.replay",
                                     str(bag), "--rate", "8", "--imu-topic",
                                     "/mavros/imu/data_raw", "--wait-timeout", "30"], 120)
        assert status == 0, shown
        assert "replaying" in shown and "%|" in shown  # a bar with its total
        assert re.search(r"\b[1-9][0-9]?%\|", shown), shown  # that advances
    finally:
        session.close()


@pytest.mark.dds
def test_live_replay_with_the_magnetometer_equals_the_offline_batch(rclpy_context: object
                                                                    ) -> None:
    """With use_mag (the node's default) the node fuses the bag's /imu/mag as the offline
    batch does when given the same magnetometer samples: bit for bit, whichever of the two
    subscriptions hands its message over first (:mod:`attitude_estimator.ros.mag_input`)."""
    from attitude_estimator.data.ros_convention import nanoseconds_to_stamp, stamp_to_seconds

    bag = BAGS / "px4_sample_appended_multiple"
    rec = load_bag(bag)
    session = Live(use_mag=True)
    try:
        session.play(bag)
        wait_for(lambda: len(session.raw) >= len(rec))
        ns, q = session.outputs()
        mag_stamps = [stamp_to_seconds(*nanoseconds_to_stamp(int(t))) for t in rec.mag_stamps_ns]
        offline = estimate_batch(rec.stamps, rec.gyro, rec.accel,
                                 session.node.estimator_parameters, mag_stamps, rec.mag)
        six_d = estimate_batch(rec.stamps, rec.gyro, rec.accel,
                               session.node.estimator_parameters)
        np.testing.assert_array_equal(ns, rec.stamps_ns)
        assert float(np.max(np.abs(offline.quaternions - six_d.quaternions))) > 1e-3  # used
        np.testing.assert_array_equal(q, offline.quaternions)  # bit for bit (mag_input order)
    finally:
        session.close()

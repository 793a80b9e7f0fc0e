"""The installed console script ``attitude_estimator`` as a separate process, over real DDS.

Black-box: the test only publishes ``sensor_msgs/Imu`` (best effort, as an IMU driver does)
and ``/clock``, calls the parameter services and reads ``/attitude`` and ``/diagnostics``; the
process runs :func:`attitude_estimator.ros.run.main` (the fast loop).
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import QuaternionStamped
from helpers.dds import spin_until
from helpers.node_harness import (
    STEP_NS,
    T0_NS,
    Sample,
    imu_message,
    inclination_deg,
    is_unit_finite,
    magnetic_field,
    stamp_ns,
    xyzw_to_wxyz,
)
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.ros_convention import nanoseconds_to_stamp

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = Path(sys.executable).parent / "attitude_estimator"
G = 9.81
_counter = itertools.count()


def test_console_script_is_installed() -> None:
    assert SCRIPT.exists(), f"{SCRIPT} missing: run scripts/setup (pip install -e .)"


class EstimatorProcess:
    """``attitude_estimator [args]`` in a subprocess with its output in files."""

    def __init__(self, args: list[str], log_dir: Path) -> None:
        self.stdout_path = log_dir / "stdout.txt"
        self.stderr_path = log_dir / "stderr.txt"
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1")
            self.proc = subprocess.Popen([str(SCRIPT), *args], stdout=out, stderr=err, env=env)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")


class Peer:
    """Test-side node: best-effort Imu publisher + /attitude and /diagnostics recorders."""

    def __init__(self, namespace: str = "") -> None:
        self.node = Node(f"process_peer{next(_counter)}", namespace=namespace or "/")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=qos_profile_sensor_data.history)
        self.publisher = self.node.create_publisher(Imu, "imu/data_raw", qos)
        self.attitudes: list[QuaternionStamped] = []
        self.diagnostics: list[DiagnosticArray] = []
        out_qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(QuaternionStamped, "attitude", self.attitudes.append,
                                      out_qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append,
                                      100)

    def wait_for_estimator(self, namespace: str, process: EstimatorProcess) -> None:
        """Until the process's node is on the graph and both topics are matched."""
        def ready() -> bool:
            assert process.proc.poll() is None, process.stderr
            names = self.node.get_node_names_and_namespaces()
            return (("attitude_estimator", namespace or "/") in names
                    and self.publisher.get_subscription_count() >= 1
                    and self.node.count_publishers(self.node.resolve_topic_name("attitude")) >= 1)
        assert spin_until(self.executor, ready, 30.0), "estimator never showed up on the graph"

    def send_paced(self, samples: list[Sample], rate_hz: float) -> None:
        """Publish at ``rate_hz`` (wall clock), spinning the executor in between."""
        period = 1.0 / rate_hz
        deadline = time.monotonic()
        for s in samples:
            self.publisher.publish(imu_message(s))
            deadline += period
            while (left := deadline - time.monotonic()) > 0:
                self.executor.spin_once(timeout_sec=left)

    def wait_for_stamp(self, stamp: int, timeout: float = 10.0) -> bool:
        return spin_until(self.executor,
                          lambda: any(stamp_ns(m) == stamp for m in self.attitudes[-50:]),
                          timeout)

    def destroy(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def run_estimator(rclpy_context, tmp_path) -> Iterator:
    started: list[tuple[EstimatorProcess, Peer]] = []

    def start(args: list[str], namespace: str = "") -> tuple[EstimatorProcess, Peer]:
        process = EstimatorProcess(args, tmp_path)
        peer = Peer(namespace)
        started.append((process, peer))
        peer.wait_for_estimator(namespace, process)
        return process, peer

    yield start
    for process, peer in started:
        if process.proc.poll() is None:
            process.proc.kill()
            process.proc.wait()
        peer.destroy()


def grid(start_ns: int, seconds: float, rate_hz: int = 200, **kwargs) -> list[Sample]:
    step = 1_000_000_000 // rate_hz
    return [Sample(start_ns + i * step, **kwargs) for i in range(round(seconds * rate_hz))]


@pytest.mark.dds
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_console_script_on_graph_processes_stream_and_exits_0(run_estimator, sig) -> None:
    namespace = f"/proc{next(_counter)}"
    process, peer = run_estimator(["--ros-args", "-r", f"__ns:={namespace}"], namespace)
    stream = grid(T0_NS, 1.0)
    peer.send_paced(stream, 200)
    assert peer.wait_for_stamp(stream[-1].stamp_ns)
    assert len(peer.attitudes) >= 0.8 * len(stream)  # best effort: a loaded host loses some
    assert all(is_unit_finite(m.quaternion) for m in peer.attitudes)
    assert spin_until(peer.executor, lambda: any(
        s.name == "attitude_estimator: IMU input" and s.hardware_id == "imu_link"
        for a in peer.diagnostics for s in a.status), 5.0)
    # the fast loop serves parameter requests between IMU messages
    client = peer.node.create_client(SetParameters,
                                     f"{namespace}/attitude_estimator/set_parameters")
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter("frame_id", value="base_imu").to_parameter_msg()]))
    assert spin_until(peer.executor, future.done, 10.0)
    assert future.result().results[0].successful
    more = grid(stream[-1].stamp_ns + 5_000_000, 0.2)
    peer.send_paced(more, 200)
    assert peer.wait_for_stamp(more[-1].stamp_ns)
    assert peer.attitudes[-1].header.frame_id == "base_imu"
    assert process.stop(sig) == 0, process.stderr
    assert "Traceback" not in process.stderr, process.stderr


@pytest.mark.dds
def test_invalid_parameters_exit_1_with_reason(tmp_path) -> None:
    process = EstimatorProcess(
        ["--ros-args", "-p", "min_accel:=45.0", "-p", "max_accel:=40.0"], tmp_path)
    assert process.proc.wait(30) == 1
    assert "min_accel" in process.stderr and "Traceback" not in process.stderr


@pytest.mark.dds
def test_black_box_turn_then_garbage_then_recovery(run_estimator) -> None:
    """The issue's acceptance scenario, with the console script started without arguments."""
    process, peer = run_estimator([])
    still1 = grid(T0_NS, 2.0)
    turn = grid(still1[-1].stamp_ns + STEP_NS, 2.0, gyro=(0.0, 0.0, math.radians(45.0)))
    still2 = grid(turn[-1].stamp_ns + STEP_NS, 1.0)
    phase1 = still1 + turn + still2
    peer.send_paced(phase1, 200)
    assert peer.wait_for_stamp(phase1[-1].stamp_ns)

    inputs = {s.stamp_ns for s in phase1}
    by_stamp = {stamp_ns(m): m for m in peer.attitudes}
    assert len(set(by_stamp) & inputs) >= 0.8 * len(phase1)  # best effort, as above
    assert set(by_stamp) <= inputs  # every output carries an input's stamp
    assert all(is_unit_finite(m.quaternion) for m in peer.attitudes)
    start = xyzw_to_wxyz(by_stamp[max(t for t in by_stamp if t <= still1[-1].stamp_ns)]
                         .quaternion)
    end = xyzw_to_wxyz(by_stamp[phase1[-1].stamp_ns].quaternion)
    world_rotation = quat.multiply(end, quat.inverse(start))  # q_end ⊗ q_start⁻¹
    rotation_vector = quat.to_rotation_vector(world_rotation)
    error = np.degrees(np.linalg.norm(rotation_vector - [0.0, 0.0, math.pi / 2]))
    delivered = len(set(by_stamp) & inputs) / len(phase1)
    print(f"black box: delivered {100 * delivered:.1f} %, turn {np.degrees(rotation_vector)} deg "
          f"(error {error:.3f} deg), final inclination {inclination_deg(end):.3f} deg")
    assert error < 1.0, (np.degrees(rotation_vector), error)
    assert inclination_deg(end) < 0.5

    t = phase1[-1].stamp_ns + STEP_NS
    burst: list[Sample] = []
    kinds = [
        {"gyro": (math.nan, 0.0, 0.0)}, {"accel": (0.0, math.inf, G)},
        {"accel": (0.0, 0.0, 0.0)}, {"stale": True},
        {"gyro": (1e6, 1e6, 1e6), "accel": (1e6, 1e6, 1e6)},
    ]
    for kind in kinds:
        for _ in range(20):
            if kind.get("stale"):
                burst.append(Sample(t - 5_000_000_000))
            else:
                burst.append(Sample(t, **kind))
            t += STEP_NS
    peer.send_paced(burst, 1000)
    clean = grid(t, 3.0)
    peer.send_paced(clean, 200)
    assert peer.wait_for_stamp(clean[-1].stamp_ns), "no output after the garbage burst"
    assert process.proc.poll() is None, process.stderr
    assert all(is_unit_finite(m.quaternion) for m in peer.attitudes)
    all_inputs = inputs | {s.stamp_ns for s in burst} | {s.stamp_ns for s in clean}
    assert {stamp_ns(m) for m in peer.attitudes} <= all_inputs
    final = xyzw_to_wxyz(peer.attitudes[-1].quaternion)
    assert stamp_ns(peer.attitudes[-1]) == clean[-1].stamp_ns
    print(f"black box: after the garbage burst + 3 s clean, inclination "
          f"{inclination_deg(final):.3f} deg, {len(peer.attitudes)} outputs in total")
    assert inclination_deg(final) < 1.0
    assert process.stop(signal.SIGINT) == 0, process.stderr
    assert "Traceback" not in process.stderr


PROBES = 5
"""IMU messages sent one at a time before the stream (the no-wait test)."""

SIM_T0_NS = 5_000 * 1_000_000_000
"""Origin of the simulated /clock, far from the wall clock (~1.7e9 s): a stamp tells which
clock the node used."""


@pytest.mark.dds
@pytest.mark.parametrize(("when", "clock"), [("at_start", False), ("at_start", True),
                                             ("at_runtime", False), ("at_runtime", True)],
                         ids=["at_start-no_clock", "at_start-clock", "at_runtime-no_clock",
                              "at_runtime-clock"])
def test_diagnostics_keep_coming_with_use_sim_time(run_estimator, when: str, clock: bool) -> None:
    """use_sim_time:=true (at start or set at runtime), with or without a /clock publisher:
    /diagnostics still arrive every diagnostics_period, stamped with the node's (simulated)
    clock: 0 while no /clock message arrived, the published sim time once one did; the IMU is
    used and the stale-input WARN comes when it stops; set back to false at runtime, the
    stamps are the wall clock's again."""
    namespace = f"/sim{next(_counter)}"
    frame_id = f"sim_imu{next(_counter)}"  # the diagnostics' hardware_id: only our node's
    args = ["--ros-args", "-r", f"__ns:={namespace}", "-p", "diagnostics_period:=0.2",
            "-p", f"frame_id:={frame_id}", "-p", "stale_input_timeout:=0.5"]
    if when == "at_start":
        args += ["-p", "use_sim_time:=true"]
    process, peer = run_estimator(args, namespace)
    clock_publisher = peer.node.create_publisher(Clock, "/clock", 10) if clock else None
    started = time.monotonic()

    def publish_clock() -> None:
        if clock_publisher is not None:
            elapsed_ns = round((time.monotonic() - started) * 1e9)
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = nanoseconds_to_stamp(SIM_T0_NS + elapsed_ns)
            clock_publisher.publish(msg)

    def ours() -> list:
        return [(stamp_ns(a), s) for a in peer.diagnostics for s in a.status
                if s.hardware_id == frame_id and s.name == "attitude_estimator: IMU input"]

    def wait_for_statuses(predicate, count: int, timeout: float = 15.0) -> bool:
        """Spin (publishing /clock at ~100 Hz) until ``count`` of our IMU-input statuses
        arrived for which ``predicate(stamp, status)`` holds."""
        deadline = time.monotonic() + timeout
        while sum(1 for t, st in ours() if predicate(t, st)) < count:
            if time.monotonic() > deadline:
                return False
            publish_clock()
            peer.executor.spin_once(timeout_sec=0.01)
        return True

    def wall(t: int, _=None) -> bool:
        return abs(t - time.time_ns()) < 60 * 1_000_000_000

    def simulated(t: int, _=None) -> bool:  # the published clock, not the wall clock
        return SIM_T0_NS <= t <= SIM_T0_NS + round((time.monotonic() - started + 1) * 1e9)

    def set_use_sim_time(value: bool) -> None:
        client = peer.node.create_client(SetParameters,
                                         f"{namespace}/attitude_estimator/set_parameters")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter("use_sim_time", value=value).to_parameter_msg()]))
        assert spin_until(peer.executor, future.done, 10.0)
        assert future.result().results[0].successful
        peer.node.destroy_client(client)

    if when == "at_runtime":
        assert wait_for_statuses(wall, 1), ours()
        set_use_sim_time(True)
    on_sim_clock = simulated if clock else (lambda t, _=None: t == 0)  # no /clock: 0
    assert wait_for_statuses(on_sim_clock, 3), (
        f"no /diagnostics on the {'simulated' if clock else 'unset sim'} clock: {ours()}")
    stream = grid(T0_NS, 0.5)  # the IMU is used in sim time, and its stopping is noticed
    peer.send_paced(stream, 200)
    assert peer.wait_for_stamp(stream[-1].stamp_ns)
    assert wait_for_statuses(lambda t, st: on_sim_clock(t) and st.level == DiagnosticStatus.WARN
                             and "no IMU message for" in st.message, 1), ours()[-3:]
    if when == "at_runtime":  # and back to the wall clock
        set_use_sim_time(False)
        assert wait_for_statuses(wall, 3 + sum(1 for t, _ in ours() if wall(t))), ours()[-3:]
    assert process.proc.poll() is None, process.stderr
    assert process.stop(signal.SIGINT) == 0, process.stderr


@pytest.mark.dds
def test_black_box_heading_from_imu_mag_and_no_wait_without_it(run_estimator) -> None:
    """Issue 12's black-box target, the console script with its defaults (use_mag on):
    with no imu/mag publisher on the graph, each of the first IMU messages sent alone gets its
    /attitude, the quickest within 1 s (the node never waits for a magnetometer); then, level
    and still, a field for a heading of 30° on imu/mag (100 Hz beside the 200 Hz IMU) brings
    /attitude's yaw within 2° of 30° after 5 s."""
    from sensor_msgs.msg import MagneticField

    namespace = f"/mag{next(_counter)}"
    process, peer = run_estimator(["--ros-args", "-r", f"__ns:={namespace}"], namespace)
    mag_topic = peer.node.resolve_topic_name("imu/mag")
    assert peer.node.count_publishers(mag_topic) == 0
    arrivals: dict[int, float] = {}  # stamp -> when its /attitude arrived
    peer.node.create_subscription(
        QuaternionStamped, "attitude",
        lambda m: arrivals.setdefault(stamp_ns(m), time.monotonic()),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    first = grid(T0_NS, 1.0)
    # The first samples one at a time, each sent once the one before was answered: every one
    # gets its /attitude with nothing sent after it (the node waits for no magnetometer and no
    # later sample), and the quickest answer comes within 1 s of its input (a loaded host can
    # hold one answer back for a second, not every one of them).
    latencies = []
    for s in first[:PROBES]:
        sent_at = time.monotonic()
        peer.publisher.publish(imu_message(s))
        assert peer.wait_for_stamp(s.stamp_ns, 30.0), f"no /attitude for {s.stamp_ns} alone"
        assert spin_until(peer.executor, lambda s=s: s.stamp_ns in arrivals, 5.0)
        latencies.append(arrivals[s.stamp_ns] - sent_at)
    print(f"first /attitude {latencies[0] * 1e3:.1f} ms after its IMU message; quickest of "
          f"{PROBES} lone samples {min(latencies) * 1e3:.1f} ms")
    assert min(latencies) < 1.0, latencies
    peer.send_paced(first[PROBES:], 200)
    assert peer.wait_for_stamp(first[-1].stamp_ns)

    mag = peer.node.create_publisher(MagneticField, "imu/mag", QoSProfile(
        depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
        history=qos_profile_sensor_data.history))
    assert spin_until(peer.executor, lambda: mag.get_subscription_count() >= 1, 30.0)
    heading = math.radians(30.0)
    still = grid(first[-1].stamp_ns + STEP_NS, 5.0)
    period = 1.0 / 200
    deadline = time.monotonic()
    for k, s in enumerate(still):  # as a driver: the field at every 2nd IMU stamp
        peer.publisher.publish(imu_message(s))
        if k % 2 == 0:
            mag.publish(magnetic_field(s.stamp_ns, heading))
        deadline += period
        while (left := deadline - time.monotonic()) > 0:
            peer.executor.spin_once(timeout_sec=left)
    assert peer.wait_for_stamp(still[-1].stamp_ns)
    last = next(m for m in reversed(peer.attitudes) if stamp_ns(m) == still[-1].stamp_ns)
    q = last.quaternion
    roll, pitch, yaw = quat.to_euler((q.w, q.x, q.y, q.z))
    print(f"yaw after 5 s of a 30° field: {math.degrees(yaw):.2f}°")
    assert abs(math.degrees(yaw) - 30.0) < 2.0
    assert max(abs(roll), abs(pitch)) < math.radians(0.5)  # the field never tilts
    assert process.stop() == 0, process.stderr

"""The node as its own process (the ``attitude_estimator`` console script) over real DDS,
with its default best-effort input as deployed, plus a peer node in the test process that
feeds it ``sensor_msgs/Imu`` (stamps = send time unless a test says otherwise) and records
``attitude`` and ``/diagnostics``: :class:`Rig`, made through the ``rig`` fixture
(``conftest.py``)."""

from __future__ import annotations

import itertools
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import QuaternionStamped
from imu_source import ImuTemplates  # bench/ (pythonpath in pyproject.toml)
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu

from helpers.dds import spin_until
from helpers.paths import ROOT

RATE_HZ = 200.0
INPUT = "attitude_estimator: IMU input"
_ids = itertools.count()


def node_command() -> list[str]:
    script = ROOT / ".venv" / "bin" / "attitude_estimator"
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "attitude_estimator.ros.run"]


def inclination_deg(msg: QuaternionStamped) -> float:
    """Tilt from level of an ENU attitude, degrees: 2·arccos(√(w² + z²))."""
    q = msg.quaternion
    return math.degrees(2.0 * math.acos(min(1.0, math.sqrt(q.w * q.w + q.z * q.z))))


def is_finite_unit(msg: QuaternionStamped) -> bool:
    v = (msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w)
    return all(math.isfinite(c) for c in v) and abs(math.sqrt(sum(c * c for c in v)) - 1) < 1e-6


class Rig:
    """The node process plus a peer node in this process that feeds and watches it."""

    def __init__(self, peer: object, tmp: Path) -> None:
        n = next(_ids)
        self.namespace = f"/faults{n}"
        self.frame_id = f"imu_fault_{n}_a"  # diagnostics hardware_id: tells our node apart
        self.peer = peer
        self.log = tmp / "node.log"
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(peer)
        self.publisher = peer.create_publisher(Imu, f"{self.namespace}/imu/data_raw",
                                               qos_profile_sensor_data)
        self.attitudes: list[QuaternionStamped] = []
        self.diagnostics: list[DiagnosticStatus] = []
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.subscriptions = [
            peer.create_subscription(QuaternionStamped, f"{self.namespace}/attitude",
                                     self.attitudes.append, qos),
            peer.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100),
        ]
        self.templates = ImuTemplates(frame_id=self.frame_id)
        self.process: subprocess.Popen | None = None
        self.sent = 0

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        # ours: the node reports the frame it locked onto (this rig's frames all start so)
        self.diagnostics += [s for s in msg.status if s.hardware_id.startswith(self.frame_id)]

    # ------------------------------------------------------------------ node process
    def start_node(self, *params: str) -> None:
        """Start the node with ``-p`` parameters; wait until it is matched both ways."""
        cmd = [*node_command(), "--ros-args", "-r", f"__ns:={self.namespace}",
               "-p", "diagnostics_period:=0.2", "-p", "stale_input_timeout:=0.5"]
        for p in params:
            cmd += ["-p", p]
        old = self._endpoints()  # a killed node's endpoints linger until their lease ends
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        sub = self.subscriptions[0]
        assert self.wait_for(lambda: all(new - o for new, o in zip(self._endpoints(), old,
                                                                    strict=True))
                             and self.publisher.get_subscription_count() >= 1
                             and sub.get_publisher_count() >= 1, 60.0), self.log.read_text()

    def _endpoints(self) -> tuple[set[bytes], set[bytes]]:
        """GIDs of the input subscriptions and attitude publishers in the ROS graph."""
        subs = self.peer.get_subscriptions_info_by_topic(f"{self.namespace}/imu/data_raw")
        pubs = self.peer.get_publishers_info_by_topic(f"{self.namespace}/attitude")
        return ({bytes(i.endpoint_gid) for i in subs}, {bytes(i.endpoint_gid) for i in pubs})

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def stop_node(self) -> int:
        assert self.process is not None
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    # ------------------------------------------------------------------ feeding
    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        return spin_until(self.executor, predicate, timeout)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.01))

    def stream(self, seconds: float, stamp_ns: Callable[[], int] = time.time_ns,
               publisher: object | None = None) -> None:
        """Publish at RATE_HZ for ``seconds`` (level, slow yaw), spinning in between."""
        publisher = publisher or self.publisher
        start = time.monotonic()
        for k in range(round(seconds * RATE_HZ)):
            publisher.publish(self.templates.next(stamp_ns()))
            self.sent += 1
            due = start + (k + 1) / RATE_HZ
            while (left := due - time.monotonic()) > 0:
                self.executor.spin_once(timeout_sec=left)

    # ------------------------------------------------------------------ reading
    def input_values(self) -> dict[str, str]:
        """Key/values of the latest IMU-input diagnostic status of our node."""
        for status in reversed(self.diagnostics):
            if status.name == INPUT:
                return {kv.key: kv.value for kv in status.values}
        raise AssertionError("no diagnostics from the node")

    def count(self, key: str) -> int:
        return int(self.input_values()[key])

    def wait_diagnostics(self, predicate: Callable[[dict[str, str]], bool],
                         timeout: float = 10.0) -> dict[str, str]:
        def ok() -> bool:
            try:
                return predicate(self.input_values())
            except AssertionError:
                return False
        assert self.wait_for(ok, timeout), self.input_values() if self.diagnostics else None
        return self.input_values()

    def check_outputs(self) -> None:
        """Every attitude so far valid, the node alive, the last attitude level within 1°."""
        assert self.attitudes
        bad = [m for m in self.attitudes if not is_finite_unit(m)]
        assert not bad, bad[:3]
        assert self.alive(), self.log.read_text()[-3000:]
        assert inclination_deg(self.attitudes[-1]) < 1.0

    def set_parameters(self, *params: Parameter) -> list:
        client = self.peer.create_client(
            SetParameters, f"{self.namespace}/attitude_estimator/set_parameters")
        try:
            assert client.wait_for_service(timeout_sec=10.0)
            future = client.call_async(SetParameters.Request(
                parameters=[p.to_parameter_msg() for p in params]))
            assert self.wait_for(future.done, 10.0)
            return future.result().results
        finally:
            self.peer.destroy_client(client)

    def close(self) -> None:
        if self.process is not None:
            self.stop_node()
        for sub in self.subscriptions:
            self.peer.destroy_subscription(sub)
        self.peer.destroy_publisher(self.publisher)
        self.executor.remove_node(self.peer)


class Clock:
    """Stamps on an exact 5 ms grid (so scheduling hiccups of this process cannot look like
    stamp gaps), which can be moved forward by real elapsed time."""

    def __init__(self, origin_ns: int | None = None) -> None:
        self.next_ns = time.time_ns() if origin_ns is None else origin_ns

    def __call__(self) -> int:
        stamp, self.next_ns = self.next_ns, self.next_ns + 5_000_000
        return stamp


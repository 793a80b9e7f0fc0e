"""Faults a drone will meet (issue 14), each against the node process over real DDS.

Run inside the private network namespace (``scripts/test``). Every case feeds the running
``attitude_estimator`` console script from this process (the
:class:`~helpers.fault_rig.Rig` that :mod:`test_faults` uses too) and reads ``attitude``,
``/diagnostics`` and the node's log; simulated time is in :mod:`test_node_process`. Cases:
two IMUs on one topic (different ``frame_id`` and clocks), degradation piling up, repeated and
early signals, wrong parameter types at start-up, invalid stamps, truncated messages.
"""

from __future__ import annotations

import contextlib
import math
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from helpers.fault_rig import (
    INPUT,
    RATE_HZ,
    ROOT,
    Clock,
    Rig,
    inclination_deg,
    is_finite_unit,
    node_command,
)
from imu_source import serialise_imu
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu

from attitude_estimator.data.ros_convention import nanoseconds_to_stamp

G = 9.81
ERROR = DiagnosticStatus.ERROR
WARN = DiagnosticStatus.WARN
OK = DiagnosticStatus.OK
_STAMP = struct.Struct("<iI")


def latest_input(r: Rig) -> DiagnosticStatus | None:
    return next((s for s in reversed(r.diagnostics) if s.name == INPUT), None)


def wait_level(r: Rig, level: int, text: str = "", timeout: float = 10.0) -> DiagnosticStatus:
    """Until the latest IMU-input status has ``level`` and ``text`` in its message."""
    def reached() -> bool:
        s = latest_input(r)
        return s is not None and s.level == level and text in s.message
    ok = r.wait_for(reached, timeout)
    assert ok, [(s.level, s.message) for s in r.diagnostics[-5:]]
    return latest_input(r)


def stream_until(r: Rig, level: int, clock: Clock, timeout: float = 15.0) -> DiagnosticStatus:
    """Keep the IMU streaming (``clock``) until the latest IMU-input status has ``level``."""
    deadline = time.monotonic() + timeout
    while True:
        r.stream(0.2, stamp_ns=clock)
        status = latest_input(r)
        if status is not None and status.level == level:
            return status
        assert time.monotonic() < deadline, [(s.level, s.message) for s in r.diagnostics[-5:]]


def interleave(r: Rig, seconds: float, sources: list[tuple[object, object]]) -> None:
    """Publish every ``(publisher, make(k) -> bytes)`` source once per tick at RATE_HZ."""
    start = time.monotonic()
    for k in range(round(seconds * RATE_HZ)):
        for publisher, make in sources:
            publisher.publish(make(k))
            r.sent += 1
        due = start + (k + 1) / RATE_HZ
        while (left := due - time.monotonic()) > 0:
            r.executor.spin_once(timeout_sec=left)


def second_publisher(r: Rig) -> object:
    publisher = r.peer.create_publisher(Imu, f"{r.namespace}/imu/data_raw",
                                        qos_profile_sensor_data)
    assert r.wait_for(lambda: publisher.get_subscription_count() >= 1, 20.0)
    return publisher


def rotated_imu(frame_id: str, clock: Clock):
    """Messages of a second IMU mounted rotated 90° about x (gravity reaction on its +y), on
    its own clock ``clock``."""
    def make(_: int) -> bytes:
        return serialise_imu(clock(), gyro=(0.0, 0.2, 0.0), accel=(0.0, G, 0.0),
                             frame_id=frame_id)
    return make


# ------------------------------------------------------------------------ two sources
@pytest.mark.dds
def test_two_imus_on_one_topic_lock_onto_the_first(rig: Rig) -> None:
    """A second IMU (other frame_id, mounted rotated 90°, another clock) joins the topic:
    its messages are rejected as other_source, the output stays level, the filter is never
    re-initialised, and /diagnostics say ERROR naming both frames."""
    rig.start_node("degradation_window:=2.0")
    clock_a = Clock()
    rig.stream(1.0, stamp_ns=clock_a)
    rig.wait_diagnostics(lambda v: int(v["received"]) > 0)  # best effort: some may be lost
    rig.spin_for(0.3)
    values = rig.input_values()
    resets, gaps = int(values["time resets (backward jump)"]), int(values["re-initialised "
                                                                          "after gap"])
    second = second_publisher(rig)
    b_frame = rig.frame_id + "_b"
    a = (rig.publisher, lambda k: rig.templates.next(clock_a()))
    b = (second, rotated_imu(b_frame, Clock(5 * 1_000_000_000)))  # simulated time from 5 s
    interleave(rig, 3.0, [a, b])
    status = wait_level(rig, ERROR, b_frame)
    print(f"two sources: {status.message!r}")
    assert rig.frame_id in status.message
    # Statuses lag by up to a period, more on a loaded host (two CPU burners: the first ERROR
    # counted 29), whose best effort also loses some (a CI run once delivered 86 %): most of
    # B's arrived, and each of them was rejected as other_source, for no other reason
    values = rig.wait_diagnostics(
        lambda v: int(v["rejected: other_source"]) >= 0.5 * 3.0 * RATE_HZ)
    assert int(values["rejected"]) == int(values["rejected: other_source"])
    assert int(values["time resets (backward jump)"]) == resets
    assert int(values["re-initialised after gap"]) == gaps
    assert {m.header.frame_id for m in rig.attitudes} == {rig.frame_id}
    rig.check_outputs()  # level within 1°: the rotated IMU was not fused
    stream_until(rig, OK, clock_a)  # the second IMU is gone: OK again after the window


@pytest.mark.dds
def test_two_drivers_with_one_frame_id_on_different_clocks_are_an_error(rig: Rig) -> None:
    """Two drivers publish the same IMU (same frame_id) on clocks 5 s apart: the stamp gate
    keeps the stream it has, the other's samples are dropped as stamp outliers, the filter is
    not re-initialised again and again, and /diagnostics say ERROR naming the cause."""
    rig.start_node("degradation_window:=2.0")
    clock_a = Clock()
    rig.stream(1.0, stamp_ns=clock_a)
    rig.wait_diagnostics(lambda v: int(v["received"]) > 0)
    values = rig.input_values()
    resets, gaps = int(values["time resets (backward jump)"]), int(values["re-initialised "
                                                                          "after gap"])
    second = second_publisher(rig)
    clock_b = Clock(5 * 1_000_000_000)
    interleave(rig, 3.0, [(rig.publisher, lambda k: rig.templates.next(clock_a())),
                          (second, lambda k: rig.templates.next(clock_b()))])
    status = wait_level(rig, ERROR, "same frame_id")
    values = {kv.key: kv.value for kv in status.values}
    print(f"two clocks: {status.message!r}")
    assert int(values["stamp outliers (held, then dropped)"]) >= 0.5 * 3.0 * RATE_HZ
    assert int(values["time resets (backward jump)"]) - resets <= 2
    assert int(values["re-initialised after gap"]) - gaps <= 2
    rig.check_outputs()


@pytest.mark.dds
def test_expected_frame_id_selects_the_source(rig: Rig) -> None:
    """With expected_frame_id, only that IMU is used even if another one comes first."""
    b_frame = rig.frame_id + "_b"
    rig.start_node(f"expected_frame_id:={b_frame}")
    second = second_publisher(rig)
    clock_a = Clock()
    a = (rig.publisher, lambda k: rig.templates.next(clock_a()))
    b = (second, rotated_imu(b_frame, Clock(5 * 1_000_000_000)))
    interleave(rig, 0.5, [a])  # the unwanted IMU first
    interleave(rig, 2.0, [a, b])
    status = wait_level(rig, ERROR, rig.frame_id)
    assert {m.header.frame_id for m in rig.attitudes} == {b_frame}
    assert all(is_finite_unit(m) for m in rig.attitudes)
    assert abs(inclination_deg(rig.attitudes[-1]) - 90.0) < 1.0  # B's own attitude
    assert status.level == ERROR

    # Statuses lag by up to a period, and best effort on a loaded host loses some (a CI run
    # once delivered 86 % of A's 500): most of A's arrived, each rejected as other_source only.
    values = rig.wait_diagnostics(
        lambda v: int(v["rejected: other_source"]) >= 0.5 * 2.5 * RATE_HZ)
    assert int(values["rejected"]) == int(values["rejected: other_source"]), values


# ------------------------------------------------------------------------ degradation
@pytest.mark.dds
def test_degradation_piling_up_is_visible(rig: Rig) -> None:
    """Gaps every 0.4 s → ERROR naming the re-initialisations; 10 % NaN → WARN naming the
    rejections; clean data for longer than degradation_window → OK again."""
    rig.start_node("degradation_window:=2.0")
    clock = Clock()
    stream_until(rig, OK, clock)
    for _ in range(8):  # a 0.3 s forward stamp jump every 0.4 s: each re-initialises
        rig.stream(0.4, stamp_ns=clock)
        clock.next_ns += 300_000_000
    status = wait_level(rig, ERROR, "gap")
    print(f"degradation (gaps): {status.message!r}")
    stream_until(rig, OK, clock)
    publish = rig.publisher.publish
    start = time.monotonic()
    for k in range(round(2.0 * RATE_HZ)):
        stamp = clock()
        if k % 10 == 5:
            publish(serialise_imu(stamp, gyro=(math.nan, 0.0, 0.0), frame_id=rig.frame_id))
        else:
            publish(rig.templates.next(stamp))
        while (left := start + (k + 1) / RATE_HZ - time.monotonic()) > 0:
            rig.executor.spin_once(timeout_sec=left)
    status = wait_level(rig, WARN, "non_finite")
    print(f"degradation (rejections): {status.message!r}")
    stream_until(rig, OK, clock)
    rig.check_outputs()


# ------------------------------------------------------------------------ signals
@pytest.mark.dds
@pytest.mark.parametrize(("first", "second", "delays"), [
    (signal.SIGINT, signal.SIGINT, (0.003, 0.02, 0.04, 0.08)),
    (signal.SIGTERM, signal.SIGTERM, (0.01, 0.05)),
    (signal.SIGINT, signal.SIGTERM, (0.005, 0.06))], ids=["INT-INT", "TERM-TERM", "INT-TERM"])
def test_second_signal_a_few_ms_later_exits_0(rig: Rig, first: int, second: int,
                                              delays: tuple[float, ...]) -> None:
    """Ctrl-C under a launch file often delivers two signals: whenever the second one lands
    (while the loop stops, during the teardown, after it), exit 0 and no traceback."""
    for delay in delays:
        rig.start_node()
        rig.stream(0.3)
        rig.process.send_signal(first)
        time.sleep(delay)
        if rig.process.poll() is None:
            rig.process.send_signal(second)
        code = rig.process.wait(15)
        log = rig.log.read_text()
        assert code == 0, (delay, code, log[-3000:])
        assert "Traceback" not in log and "InvalidHandle" not in log, log[-3000:]


def loaded(process: subprocess.Popen, library: str, timeout: float = 60.0) -> bool:
    """Until ``process`` has mapped a shared object whose name contains ``library`` (its
    ``/proc/PID/maps``: the import that loads it is under way); False if it exited first."""
    maps = Path(f"/proc/{process.pid}/maps")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        with contextlib.suppress(OSError):  # between fork and exec, or just exited
            if library in maps.read_text():
                return True
        time.sleep(0.001)
    return False


@pytest.mark.dds
@pytest.mark.parametrize("library", ["_rclpy_pybind11", "_flapack"],
                         ids=["importing-rclpy", "importing-scipy"])
def test_signal_during_start_up_exits_0_without_traceback(tmp_path: Path, library: str) -> None:
    """SIGINT while the node is still importing its modules: a clean exit 0. Sent once the
    process has loaded the extension of the stage meant (rclpy's, at the start of ``main``'s
    imports; scipy's LAPACK, under filterpy, half-way through them), not after a wall-clock
    delay that a loaded or an idle host turns into another stage."""
    log = tmp_path / "node.log"
    with open(log, "wb") as out:
        process = subprocess.Popen([*node_command(), "--ros-args", "-r", "__ns:=/early"],
                                   cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        assert loaded(process, library), log.read_text()
        process.send_signal(signal.SIGINT)
        code = process.wait(30)
    text = log.read_text()
    assert "estimating attitude" not in text, "the node was already up: not during start-up"
    assert code == 0, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text


def test_signal_before_main_runs_exits_0_without_traceback() -> None:
    """SIGINT after the console script's module loaded, before ``main`` (deterministic: the
    process signals itself there): exit 0, no KeyboardInterrupt traceback."""
    code = ("import os, signal, sys\n"
            "sys.argv[0] = 'attitude_estimator'\n"
            "import attitude_estimator.ros.run as run\n"
            "os.kill(os.getpid(), signal.SIGINT)\n"
            "sys.exit(run.main(['attitude_estimator']))\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and "estimating attitude" not in result.stderr


# ------------------------------------------------------------------------ parameters
@pytest.mark.dds
@pytest.mark.parametrize(("args", "name", "expected", "given"), [
    (["-p", "max_dt:=5"], "max_dt", "double", "5"),
    (["-p", "max_dt:=fast"], "max_dt", "double", "fast"),
    (["-p", "use_ekf:=3.5"], "use_ekf", "bool", "3.5"),
    (["-p", "qos_reliability:=bogus"], "qos_reliability", "best_effort", "bogus"),
    (["-p", "max_rate:=500.0"], "max_rate", "200", "500"),
    ("params_file", "max_dt", "double", "5"),
], ids=["int-for-double", "string-for-double", "double-for-bool", "bad-choice",
        "out-of-range", "params-file"])
def test_wrong_start_up_parameter_is_one_line(tmp_path: Path, args, name: str,
                                              expected: str, given: str) -> None:
    if args == "params_file":
        params = tmp_path / "params.yaml"
        params.write_text("/**:\n  ros__parameters:\n    use_ekf: true\n    max_dt: 5\n")
        args = ["--params-file", str(params)]
    result = subprocess.run([*node_command(), "--ros-args", "-r", "__ns:=/badparam", *args],
                            cwd=ROOT, capture_output=True, text=True, timeout=60)
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert result.returncode != 0, lines
    assert len(lines) == 1, lines
    assert name in lines[0] and expected in lines[0] and given in lines[0], lines[0]


# ------------------------------------------------------------------------ stamps
def with_stamp(buf: bytes, sec: int, nanosec: int) -> bytes:
    return buf[:4] + _STAMP.pack(sec, nanosec) + buf[12:]


@pytest.mark.dds
def test_invalid_stamps_are_rejected_never_published(rig: Rig) -> None:
    """Stamps that are no valid ROS time never reach an output (counted invalid_stamp):
    a driver that does not normalise (sec, nanosec ≥ 10⁹ — here the very next instants of the
    stream, so the stamp sequence itself looks fine), negative seconds, 2³²−1 ns."""
    rig.start_node()
    clock = Clock()
    rig.stream(1.0, stamp_ns=clock)
    sec, nanosec = nanoseconds_to_stamp(clock.next_ns)
    continuing = [(sec - 1, nanosec + 1_000_000_000 + k * 5_000_000) for k in range(5)]
    bad = [with_stamp(rig.templates.next(0), s, n) for s, n in [
        *continuing, (sec, 4_294_967_295), (-1, 0), (-sec, 5), (-2**31, 999_999_999)]]
    for buf in bad:
        rig.publisher.publish(buf)
        rig.sent += 1
        rig.spin_for(0.01)
    clock.next_ns += 30_000_000  # after the five continuing instants
    rig.stream(1.0, stamp_ns=clock)
    values = rig.wait_diagnostics(lambda v: int(v.get("rejected: invalid_stamp", 0))
                                  >= len(bad))
    assert int(values["rejected: invalid_stamp"]) == len(bad)
    rig.spin_for(0.3)
    invalid = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in rig.attitudes
               if m.header.stamp.sec < 0 or m.header.stamp.nanosec >= 1_000_000_000]
    assert not invalid
    assert int(values["time resets (backward jump)"]) == 0
    rig.check_outputs()


# ------------------------------------------------------------------------ malformed
@pytest.mark.dds
def test_truncated_message_is_reported_as_truncated(rig: Rig) -> None:
    """An Imu cut to 17–20 bytes (inside its frame_id) is 'truncated', in the log and in
    /diagnostics, not 'bad frame_id length'."""
    rig.start_node()
    clock = Clock()
    rig.stream(0.5, stamp_ns=clock)
    full = rig.templates.next(clock())
    for n, size in enumerate((17, 18, 19, 20, 40), start=1):
        rig.publisher.publish(full[:size])
        rig.sent += 1
        values = rig.wait_diagnostics(lambda v, n=n: int(v["rejected: malformed"]) >= n)
        assert "truncated" in values["last rejection"], values["last rejection"]
    log = rig.log.read_text()
    assert "truncated" in log and "bad frame_id length" not in log, log[-2000:]
    rig.stream(0.5, stamp_ns=clock)
    rig.check_outputs()

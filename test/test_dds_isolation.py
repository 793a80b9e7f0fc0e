"""DDS stays where it is meant to: inside this run's private network namespace (only
loopback), and under pytest-xdist inside this worker's own ROS domain, so that workers running
DDS tests side by side never discover each other's nodes; a test without the ``dds`` marker
gets no DDS at all (``conftest.py``)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from helpers.dds import spin_until, worker_domain_id
from helpers.paths import ROOT
from rclpy.executors import SingleThreadedExecutor

OUTSIDE_EVERY_RUN = 231
"""A domain no worker is given (they get at most 101 + 99 = 200): stands for any other one."""

PUBLISHER = textwrap.dedent("""
    import sys, rclpy
    from std_msgs.msg import Empty
    rclpy.init()
    node = rclpy.create_node(sys.argv[1])
    publisher = node.create_publisher(Empty, sys.argv[2], 10)
    node.create_timer(0.05, lambda: publisher.publish(Empty()))
    print("up", flush=True)
    rclpy.spin(node)
""")


@pytest.mark.dds
def test_inside_a_private_network_namespace_with_loopback_discovery() -> None:
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    isolation = os.environ.get("ATTITUDE_ESTIMATOR_ISOLATION")
    assert isolation in ("netns", "domain"), "run the DDS tests through scripts/test"
    if isolation == "netns":  # unshare -n: this namespace has no interface but lo
        assert [name for _, name in socket.if_nameindex()] == ["lo"]


@pytest.mark.dds
def test_an_xdist_worker_runs_in_a_domain_of_its_own() -> None:
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:  # one process: the run's own domain, nobody else's in this namespace
        assert "ATTITUDE_ESTIMATOR_RUN_DOMAIN" not in os.environ
        return
    base = os.environ["ATTITUDE_ESTIMATOR_RUN_DOMAIN"]
    assert os.environ["ROS_DOMAIN_ID"] == str(worker_domain_id(worker, base))


def _publisher(domain: str, name: str, topic: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=domain)
    return subprocess.Popen([sys.executable, "-c", PUBLISHER, name, topic], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.dds
def test_nodes_in_another_domain_are_never_discovered(rclpy_context: object) -> None:
    """Two publisher processes, one in this worker's domain and one in another (as another
    worker's nodes are): once the first is discovered (discovery works), 2 s more pass and the
    second never shows up, neither its node nor its topic."""
    import rclpy

    own = os.environ.get("ROS_DOMAIN_ID") or "0"
    assert int(own) != OUTSIDE_EVERY_RUN
    pid = os.getpid()
    same = _publisher(own, f"same_domain_{pid}", f"/isolation_same_{pid}")
    other = _publisher(str(OUTSIDE_EVERY_RUN), f"other_domain_{pid}", f"/isolation_other_{pid}")
    node = rclpy.create_node(f"isolation_probe_{pid}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        for process in (same, other):
            assert process.stdout.readline().strip() == "up", process.stdout.read()

        def names() -> set[str]:
            return ({n for n, _ in node.get_node_names_and_namespaces()}
                    | {t for t, _ in node.get_topic_names_and_types()})

        assert spin_until(executor, lambda: f"same_domain_{pid}" in names()
                          and f"/isolation_same_{pid}" in names(), 30.0), sorted(names())
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            assert not {f"other_domain_{pid}", f"/isolation_other_{pid}"} & names()
        assert other.poll() is None  # it was there all along, in its own domain
    finally:
        executor.shutdown()
        node.destroy_node()
        for process in (same, other):
            process.send_signal(signal.SIGINT)
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


INNER_TESTS = '''
import subprocess, sys
import pytest

def test_fixture_without_marker(rclpy_context):
    pass

def test_init_without_marker():
    import rclpy
    rclpy.init()

def test_node_process_without_marker():
    run = subprocess.run([sys.executable, "-m", "attitude_estimator.ros.run"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr

@pytest.mark.dds
def test_with_marker(rclpy_context):
    import rclpy
    rclpy.create_node("marked").destroy_node()

@pytest.mark.dds
def test_with_marker_first():
    pass

def test_node_without_marker_after_a_context_is_up():
    import rclpy
    rclpy.create_node("unmarked")
'''


@pytest.mark.dds
def test_dds_without_the_marker_fails_loudly(tmp_path: Path) -> None:
    """A test that starts rclpy or a node without ``@pytest.mark.dds`` fails: through the
    ``rclpy_context`` fixture, ``rclpy.init`` itself, a node process, or a node once an
    earlier test's context is up; with the marker the same works."""
    (tmp_path / "test_inner.py").write_text(INNER_TESTS)
    (tmp_path / "conftest.py").write_text((ROOT / "test" / "conftest.py").read_text())
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:xdist", "-rA",
         "-c", str(ROOT / "pyproject.toml"), "--rootdir", str(tmp_path),
         "-o", f"pythonpath={ROOT / 'test'} {ROOT / 'bench'}", str(tmp_path / "test_inner.py")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    out = result.stdout
    outcomes = dict(line.split(" ", 1)[::-1] for line in out.splitlines()
                    if line.startswith(("PASSED test_inner", "FAILED test_inner",
                                        "ERROR test_inner")))
    outcomes = {name.split(" - ")[0].split("::")[1]: kind for name, kind in outcomes.items()}
    assert outcomes == {"test_fixture_without_marker": "ERROR",  # refused at its set-up
                        "test_init_without_marker": "FAILED",
                        "test_node_process_without_marker": "FAILED",
                        "test_with_marker": "PASSED", "test_with_marker_first": "PASSED",
                        "test_node_without_marker_after_a_context_is_up": "FAILED"}, out
    assert "uses rclpy_context (DDS) without @pytest.mark.dds" in out, out
    assert ("test_node_without_marker_after_a_context_is_up starts rclpy without "
            "@pytest.mark.dds") in out, out
    assert "rclpy.init()" in out and "attitude_estimator: cannot start" in out, out
    assert out.count("ROS_DOMAIN_ID is not an integral number") >= 2, out  # init, process

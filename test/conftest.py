"""Shared pytest fixtures.

DDS isolation: tests that touch DDS must run inside the private network namespace that
``scripts/test`` sets up (``unshare -n`` + loopback, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
The ``rclpy_context`` fixture refuses to start otherwise, so DDS traffic never leaves loopback.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property-based tests on a fixed sequence of examples (reproducible: a red CI is
# a real failure, not a lucky draw); locally hypothesis keeps exploring new examples.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))  # the benchmarks' IMU source is shared with the tests

DATASETS = Path(
    os.environ.get(
        "ATTITUDE_ESTIMATOR_DATASETS", Path(__file__).resolve().parents[2] / "shared" / "datasets"
    )
)
"""The project's shared datasets (BROAD trials, PX4 logs): ``shared/datasets`` beside the
repository, as in the workspace and in CI; override with ``ATTITUDE_ESTIMATOR_DATASETS``."""


def _require_isolation() -> None:
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        pytest.fail(
            "DDS tests must run with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST inside a private "
            "network namespace: use scripts/test"
        )


@pytest.fixture(scope="session")
def rclpy_context() -> Iterator[object]:
    """rclpy initialised once for the session (default context); shut down at the end."""
    _require_isolation()
    import rclpy

    rclpy.init()
    try:
        yield rclpy.get_default_context()
    finally:
        rclpy.try_shutdown()


def spin_until(
    executor: object, predicate: Callable[[], bool], timeout: float, step: float = 0.01
) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` seconds pass.

    Returns the final value of the predicate. Never a fixed sleep: waits on DDS events.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return predicate()
        executor.spin_once(timeout_sec=step)
    return True


@pytest.fixture
def harness_factory(rclpy_context) -> Iterator[Callable[..., object]]:
    """Factory of ``test_node.Harness`` (estimator node + test node over DDS, arguments as for
    ``test_node.make_harness``); everything made is destroyed after the test."""
    from test_node import make_harness

    made = []

    def factory(*args: object, **kwargs: object) -> object:
        h = make_harness(*args, **kwargs)
        made.append(h)
        return h

    yield factory
    for h in made:
        h.executor.shutdown()
        h.node.destroy_node()
        h.peer.destroy_node()


@pytest.fixture(scope="module")
def peer(rclpy_context) -> Iterator[object]:
    """A test-side rclpy node shared by one module's ``rig`` fixtures."""
    import rclpy

    node = rclpy.create_node("fault_peer")
    yield node
    node.destroy_node()


@pytest.fixture
def rig(peer, tmp_path) -> Iterator[object]:
    """``test_faults.Rig``: the node as a process plus ``peer`` feeding and watching it."""
    from test_faults import Rig

    r = Rig(peer, tmp_path)
    yield r
    r.close()

"""Shared pytest fixtures, the hypothesis profiles and the rules that keep the markers true.

Markers (registered in ``pyproject.toml``):

* ``dds`` — the test starts DDS entities (an rclpy context, a node) or a node process. Only
  these may: a test without the marker runs with ``ROS_DOMAIN_ID`` set to a value rcl
  refuses and with rclpy's ``init`` and ``Node`` refusing, so a forgotten marker fails loudly
  (see :func:`_dds_only_when_marked`). ``-m "not dds"`` is the inner loop.
* ``ros`` — the test needs rclpy or ROS message packages (every ``dds`` test, and every test of
  a module importing them at its top, is marked automatically). Where rclpy is missing (the
  ROS-free run under the drone's Python, ``scripts/test``'s second venv) they are deselected,
  and modules that import ROS at their top are not even collected.
* ``slow`` — takes more than ~10 s on its own (soak, colcon build, long real-time streams,
  whole recordings, the 150-example fuzz runs): ``-m "not dds and not slow"`` is the quickest
  loop.

DDS isolation: DDS tests run inside the private network namespace that ``scripts/test`` sets up
(``unshare -n`` + loopback, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``); the ``rclpy_context``
fixture refuses to start otherwise, so DDS traffic never leaves loopback. Under pytest-xdist
every worker shares that namespace but has a ROS domain of its own
(:func:`helpers.dds.worker_domain_id`), set here before anything can start rclpy, and
inherited by the node processes it starts: the workers' nodes never discover each other
(``test_dds_isolation.py`` checks it).
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from helpers.dds import worker_domain_id
from hypothesis import settings

# CI runs the property-based tests on a fixed sequence of examples (reproducible: a red CI is
# a real failure, not a lucky draw); locally hypothesis keeps exploring new examples. Neither
# has a deadline: speed is for the benchmarks, and a loaded host once exceeded one.
settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE")
                      or ("ci" if os.environ.get("CI") else "dev"))

NOT_A_DDS_TEST = "no-DDS-in-a-test-without-the-dds-marker"
"""``ROS_DOMAIN_ID`` of the tests without the ``dds`` marker: rcl refuses it ("not an
integral number"), so neither rclpy here nor a node process started by the test gets DDS."""

RUN_DOMAIN = os.environ.get("ROS_DOMAIN_ID", "")
"""The domain the run was given (scripts/isolated's fallback sets one; "" for none)."""
try:
    _domain = worker_domain_id(base=RUN_DOMAIN)
except ValueError as error:
    raise pytest.UsageError(str(error)) from None
if _domain is not None:  # before anything here can start rclpy or a node process
    os.environ["ROS_DOMAIN_ID"] = str(_domain)
    os.environ["ATTITUDE_ESTIMATOR_RUN_DOMAIN"] = RUN_DOMAIN  # for test_dds_isolation.py


# ------------------------------------------------------------------------------- markers
ROS_MODULES = ("rclpy", "rcl_interfaces", "rosgraph_msgs", "builtin_interfaces",
               "attitude_estimator.ros", "helpers.node_harness", "helpers.fault_rig")
"""Imports that need ROS (besides every ``*_msgs`` package)."""


@functools.cache
def imports_ros_at_top(path: Path) -> bool:
    """Whether the module at ``path`` imports a ROS package at its top level."""
    names = []
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.append(node.module)
    return any(n.split(".")[0].endswith("_msgs") or n == m or n.startswith(m + ".")
               for n in names for m in ROS_MODULES)


ROS_AVAILABLE = importlib.util.find_spec("rclpy") is not None
_not_collected: list[str] = []


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """Without rclpy (the ROS-free venv) a module importing ROS at its top is not collected."""
    if (not ROS_AVAILABLE and collection_path.suffix == ".py"
            and collection_path.name.startswith("test_") and imports_ros_at_top(collection_path)):
        _not_collected.append(collection_path.name)
        return True
    return None


def pytest_report_collectionfinish(config: pytest.Config) -> str | None:
    if _not_collected:
        return (f"no rclpy here: {len(_not_collected)} modules that import ROS not collected "
                f"({', '.join(sorted(_not_collected))})")
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """``ros`` on every ``dds`` test and every test of a module importing ROS at its top;
    without rclpy (the ROS-free venv) the ``ros`` tests are deselected."""
    for item in items:
        if item.get_closest_marker("dds") or imports_ros_at_top(item.path):
            item.add_marker(pytest.mark.ros)
    if not ROS_AVAILABLE:
        deselected = [item for item in items if item.get_closest_marker("ros")]
        if deselected:
            config.hook.pytest_deselected(items=deselected)
            items[:] = [item for item in items if not item.get_closest_marker("ros")]


def pytest_runtest_setup(item: pytest.Item) -> None:
    if "rclpy_context" in item.fixturenames and not item.get_closest_marker("dds"):
        pytest.fail(f"{item.nodeid} uses rclpy_context (DDS) without @pytest.mark.dds",
                    pytrace=False)


class DdsMarkerMissingError(RuntimeError):
    """A test without the ``dds`` marker tried to start rclpy or a node."""


@pytest.fixture(autouse=True)
def _dds_only_when_marked(request: pytest.FixtureRequest,
                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Outside ``dds`` tests no DDS: an invalid ``ROS_DOMAIN_ID`` for this process and its
    children (rcl's init fails on it), and, once rclpy is imported (a context of an earlier
    ``dds`` test may be up), ``rclpy.init`` and every ``Node`` refuse to start."""
    if request.node.get_closest_marker("dds"):
        return
    monkeypatch.setenv("ROS_DOMAIN_ID", NOT_A_DDS_TEST)
    if "rclpy.node" in sys.modules:
        import rclpy
        import rclpy.node

        def refuse(*args: object, **kwargs: object) -> None:
            raise DdsMarkerMissingError(f"{request.node.nodeid} starts rclpy without "
                                   "@pytest.mark.dds")

        monkeypatch.setattr(rclpy, "init", refuse)
        monkeypatch.setattr(rclpy.node.Node, "__init__", refuse)


# ------------------------------------------------------------------------------- fixtures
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


@pytest.fixture
def harness_factory(rclpy_context) -> Iterator[Callable[..., object]]:
    """Factory of :class:`helpers.node_harness.Harness` (estimator node + test node over DDS,
    arguments as for ``make_harness``); everything made is destroyed after the test."""
    from helpers.node_harness import make_harness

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
    """:class:`helpers.fault_rig.Rig`: the node as a process plus ``peer`` feeding it."""
    from helpers.fault_rig import Rig

    r = Rig(peer, tmp_path)
    yield r
    r.close()

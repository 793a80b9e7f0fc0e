"""The rclpy internals this package relies on, in one place, checked once when imported.

The node and its fast loop skip parts of rclpy that cost more per message than the filter
(:mod:`.fast_loop`, :mod:`.imu_output`), and for that reach below rclpy's public API:

* ``rclpy.impl.implementation_singleton.rclpy_implementation`` (the C extension, ``_rclpy``):
  its ``WaitSet`` (:func:`wait_set`), the ``take_message`` and context-manager methods of its
  ``Subscription`` handle (:func:`message_taker`), the ``publish_raw`` of its ``Publisher``
  handle (:func:`raw_publish`);
* ``Subscription._callback_type``, rclpy's record of whether a callback takes the message info
  (:func:`takes_message_info`);
* ``Node._parameter_overrides``, the start-up values of the parameters (params files, ``-p``)
  before they are declared (:func:`parameter_overrides`).

Importing this module checks that rclpy is of the series these were written against
(:data:`SUPPORTED_SERIES`, ROS 2 Jazzy; tested with :data:`TESTED_VERSION`) and that every one
of them exists; otherwise it raises :class:`RclpyCompatError` with one line naming what is
missing and the rclpy found, instead of an ``AttributeError`` deep inside the node later. The
attributes that rclpy sets on instances are looked for in the code that sets them
(``Node.__init__``, the ``Subscription.callback`` setter). The accessors below are plain
attribute reads: the checks cost nothing per message.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable, Mapping
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

TESTED_VERSION = "7.1.6"
"""The rclpy release the package is tested with (``requirements.txt``)."""
SUPPORTED_SERIES = (7, 1)
"""(major, minor) of the rclpy releases accepted: ROS 2 Jazzy's."""
DISTRIBUTIONS = ("ros-rclpy", "rclpy")
"""Where rclpy's version is recorded: the PyPI wheel's distribution, then the ``rclpy``
egg-info of an apt / colcon install (the wheel ships a stale one too, hence the order)."""
WAIT_SET_METHODS = ("clear_entities", "add_subscription", "add_guard_condition", "add_timer",
                    "add_client", "add_service", "wait", "get_ready_entities")
"""What :mod:`.fast_loop` calls on a :func:`wait_set`."""
SUBSCRIPTION_HANDLE_METHODS = ("take_message", "__enter__", "__exit__")
"""What :mod:`.fast_loop` calls on a subscription's handle."""


class RclpyCompatError(ImportError):
    """rclpy is not one this package was written against (one-line message)."""


def installed_version() -> str | None:
    """The installed rclpy's version, None if no distribution records it."""
    for name in DISTRIBUTIONS:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def in_supported_series(version: str | None) -> bool:
    """Whether ``version`` (``"7.1.6"``) is of :data:`SUPPORTED_SERIES`; None (unrecorded)
    counts as supported, the attribute check alone then decides."""
    if version is None:
        return True
    return tuple(version.split(".")[:2]) == tuple(str(n) for n in SUPPORTED_SERIES)


def missing_internals(implementation: Any, node_class: type = Node,
                      subscription_class: type = Subscription) -> list[str]:
    """The internals of the module docstring that ``implementation`` (``_rclpy``, None if it
    did not import), ``node_class`` and ``subscription_class`` lack, by name."""
    missing = []
    if implementation is None:
        return ["rclpy.impl.implementation_singleton.rclpy_implementation"]
    for cls, methods in (("WaitSet", WAIT_SET_METHODS),
                         ("Subscription", SUBSCRIPTION_HANDLE_METHODS)):
        handle_class = getattr(implementation, cls, None)
        missing += [f"_rclpy.{cls}.{m}" for m in methods if not hasattr(handle_class, m)]
    if not hasattr(getattr(subscription_class, "CallbackType", None), "WithMessageInfo"):
        missing.append("Subscription.CallbackType.WithMessageInfo")
    setter = getattr(getattr(subscription_class, "callback", None), "fset", None)
    if not _assigns(setter, "_callback_type"):
        missing.append("Subscription._callback_type")
    if not _assigns(getattr(node_class, "__init__", None), "_parameter_overrides"):
        missing.append("Node._parameter_overrides")
    if not hasattr(node_class, "add_post_set_parameters_callback"):
        missing.append("Node.add_post_set_parameters_callback")
    return missing


def _assigns(function: Any, attribute: str) -> bool:
    """Whether the code of ``function`` names ``attribute`` (as ``self.<attribute> = ...``)."""
    code = getattr(function, "__code__", None)
    return code is not None and attribute in code.co_names


def check(version: str | None, missing: list[str], location: str = "") -> None:
    """Raise :class:`RclpyCompatError` unless ``version`` is supported and nothing is
    ``missing``; the message names both, and ``location`` (rclpy's folder)."""
    if in_supported_series(version) and not missing:
        return
    series = ".".join(map(str, SUPPORTED_SERIES))
    found = f"rclpy {version or '(version unrecorded)'}" + (f" at {location}" if location else "")
    problem = f"; it lacks {', '.join(missing)}" if missing else ""
    raise RclpyCompatError(
        f"{found} is not supported: attitude_estimator relies on internals of rclpy "
        f"{series}.x (ROS 2 Jazzy, tested with {TESTED_VERSION}){problem}", name="rclpy")


def _implementation() -> Any:
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation
    except (ImportError, AttributeError):
        return None
    return rclpy_implementation


_rclpy = _implementation()
check(installed_version(), missing_internals(_rclpy), str(rclpy.__path__[0]))


# ------------------------------------------------------------------ the accessors
def wait_set(context: Any, subscriptions: int = 0, guard_conditions: int = 0, timers: int = 0,
             clients: int = 0, services: int = 0, events: int = 0) -> Any:
    """A bare ``_rclpy.WaitSet`` of ``context`` (an ``rclpy.context.Context``) with room for
    that many entities of each kind; entities are added by their ``handle``
    (:data:`WAIT_SET_METHODS`), as rclpy's executor does."""
    return _rclpy.WaitSet(subscriptions, guard_conditions, timers, clients, services, events,
                          context.handle)


def message_taker(subscription: Any) -> Callable[[type, bool], tuple | None]:
    """``take(msg_type, raw)`` of ``subscription``'s handle: ``(message, info)`` of the next
    queued message (serialised bytes if ``raw``), or None. Call it with the handle entered
    (``with subscription.handle:``), as the executor does."""
    return subscription.handle.take_message


def takes_message_info(subscription: Subscription) -> bool:
    """Whether the callback of ``subscription`` takes ``(message, info)`` rather than the
    message alone: rclpy's own record of its signature, as its executor reads it."""
    return subscription._callback_type is Subscription.CallbackType.WithMessageInfo


def parameter_overrides(node: Node) -> Mapping[str, Any]:
    """Name → ``rclpy.parameter.Parameter`` of the start-up values given to ``node`` (params
    files, ``-p``, ``parameter_overrides``), declared or not."""
    return node._parameter_overrides


def raw_publish(publisher: Any) -> Callable[[bytes], None]:
    """How to publish serialised bytes on ``publisher`` at the least cost per message.

    For an rclpy ``Publisher``, the ``publish_raw`` of its handle: ``Publisher.publish`` adds a
    property lookup, the handle's context manager and two ``isinstance`` checks, 5.1 → 2.8 µs
    per call measured (twice per IMU message: ``attitude`` and ``imu/data``). A call after the
    publisher was destroyed raises rclpy's ``RCLError`` instead of publishing (the node only
    destroys ``imu/data`` from a parameter callback, never during a message callback of its
    own callback group). Anything else (a test's recorder), or a handle without
    ``publish_raw``, is called through ``publish`` (which takes bytes too).
    """
    publish_raw = getattr(getattr(publisher, "handle", None), "publish_raw", None)
    return publish_raw if callable(publish_raw) else publisher.publish

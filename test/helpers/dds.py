"""Waiting on DDS events: spin an executor until a condition holds (never a fixed sleep)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

DOMAINS_PER_RUN = 100
"""Domain ids one test run may use above its base; with ``scripts/isolated``'s fallback base
(1–101) the highest is 201, below 232, the last one Fast DDS can map to ports."""


def worker_domain_id(worker: str | None = None, base: str | None = None) -> int | None:
    """The ROS domain of a pytest-xdist worker: ``gw0`` → base + 1, ``gw1`` → base + 2, ...
    (base: the run's ``ROS_DOMAIN_ID``, 0 if none, so no worker shares the run's own domain);
    None outside xdist. ``worker`` and ``base`` default to the environment's."""
    worker = os.environ.get("PYTEST_XDIST_WORKER") if worker is None else worker
    if not worker:
        return None
    index = int(worker.removeprefix("gw"))
    if index + 1 >= DOMAINS_PER_RUN:
        raise ValueError(f"at most {DOMAINS_PER_RUN - 1} xdist workers (one DDS domain each)")
    base = os.environ.get("ROS_DOMAIN_ID", "") if base is None else base
    return int(base or 0) + 1 + index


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

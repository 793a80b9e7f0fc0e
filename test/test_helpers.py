"""The shared test helpers that compute something a test relies on (ROS-free)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.dds import DOMAINS_PER_RUN, worker_domain_id
from helpers.truth import chain, integrate_exponential

from attitude_estimator.core import quaternion as quat


@pytest.mark.parametrize("n", [1, 2, 3, 7, 64, 1000, 4097])
def test_vectorised_truth_equals_the_core_integration(n: int) -> None:
    """The scan of step products is the core's step-by-step chain, to rounding."""
    rng = np.random.default_rng(n)
    omegas, dts = rng.normal(0.0, 3.0, (n, 3)), rng.uniform(1e-4, 1e-2, n)
    q0 = quat.from_euler(0.3, -0.2, 1.1)
    expected = quat.integrate_exponential_batch(q0, omegas, dts)
    np.testing.assert_allclose(integrate_exponential(q0, omegas, dts), expected, atol=1e-12)
    steps = quat.exp(0.5 * omegas * dts[:, None])
    np.testing.assert_allclose(chain(steps)[-1], quat.integrate_exponential_batch(
        quat.IDENTITY, omegas, dts)[-1], atol=1e-12)


def test_each_xdist_worker_gets_a_domain_of_its_own() -> None:
    for base in ("", "0", "37", "101"):  # none, scripts/isolated's fallback (1–101)
        domains = [worker_domain_id(f"gw{i}", base) for i in range(DOMAINS_PER_RUN - 1)]
        assert len(set(domains)) == len(domains)
        assert int(base or 0) not in domains  # the run's own domain is no worker's
        assert min(domains) >= 1 and max(domains) <= 232  # Fast DDS maps these to ports
    assert worker_domain_id("", "5") is None  # not under xdist: the run's own domain
    with pytest.raises(ValueError, match="xdist workers"):
        worker_domain_id(f"gw{DOMAINS_PER_RUN}", "0")

"""30 s soak of the node process (``bench/soak.py``): invariants only, never timing.

1 kHz level input with ~3 % malformed messages (NaN, ±Inf, ±1e30, zero accel, stale stamps)
and a forward stamp gap every 10 s, then 3 s of clean level data. Asserts: the node stays
alive and exits cleanly, publishes no invalid quaternion and nothing for a malformed message
(but for a zero or huge acceleration, which is propagated with the gyro alone),
its RSS grows by less than 5 MB after the warm-up, and it ends within 1° of level.
"""

from __future__ import annotations

import pytest
from soak import run_soak  # bench/ (pythonpath in pyproject.toml)

pytestmark = [pytest.mark.dds, pytest.mark.slow]


def test_soak_30_s(rclpy_context, tmp_path) -> None:
    import rclpy

    node = rclpy.create_node("soak_test_collector")
    try:
        r = run_soak(node, seconds=30.0, namespace="/soak_test", log=tmp_path / "node.log",
                     progress=False)
    finally:
        node.destroy_node()
    log = (tmp_path / "node.log").read_text()[-3000:]
    assert r["alive"] and r["exit_code"] == 0, log
    assert sum(r["malformed_sent"].values()) > 0 and r["gaps"] > 0  # the abuse happened
    assert r["delivered_good"] > 0
    assert r["invalid_outputs"] == 0
    assert r["outputs_from_malformed"] == 0
    assert r["rss_growth_mib"] * 2**20 < 5e6, r
    assert r["recovery_outputs"] > 0 and r["recovery_s"] is not None, r
    assert r["final_tilt_deg"] < 1.0
    rejected = {k: int(v) for k, v in r["diagnostics"].items() if k.startswith("rejected: ")}
    for reason in ("non_finite", "stale_stamp", "rate_range"):
        assert rejected[f"rejected: {reason}"] > 0, rejected
    # zero or huge acceleration with a valid gyro: propagated with the gyro, output valid
    assert int(r["diagnostics"]["gyro only (accelerometer out of range)"]) > 0, r["diagnostics"]
    assert r["outputs_from_degraded"] > 0

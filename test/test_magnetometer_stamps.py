"""9D heading, continued: magnetometer stamps and latency (matching to the state, the window,
the online latency estimate, interleaving, mag_hold), the checks and the status (the streams
and helpers are in ``mag_streams.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.mag_streams import (
    DIP,
    FIELD,
    P0,
    RATE,
    B,
    G,
    field_in_sensor,
    judged,
    spin_truth,
    stand_still,
    tumble,
    wrapped_deg,
    yaw_error_deg,
    yaws,
)

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.batch import estimate_batch, interleave
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.magnetometer import MagState
from attitude_estimator.core.outcome import (
    MAG_CORE_OUTCOMES,
    MAG_REJECTION_REASONS,
    MagOutcome,
    Outcome,
)
from attitude_estimator.core.parameters import EstimatorParameters


# ------------------------------------------------------------------------ stamps, latency
def test_matching_takes_the_orientation_to_the_sample_stamp() -> None:
    """Turning at 4 rad/s with a 100 Hz IMU and magnetometer stamps 5 ms after the IMU's: the
    heading is right only if each sample is taken to its own stamp (20 mrad = 1.1° otherwise)."""
    imu_rate = 100.0
    t = np.arange(1, int(8.0 * imu_rate) + 1) / imu_rate
    spin = 4.0

    def rate(s):
        return np.column_stack([np.zeros_like(s), np.zeros_like(s), np.where(s > 1.0, spin, 0.0)])

    q = spin_truth(t, rate)
    tm = t[:-1] + 0.005
    qm = spin_truth(tm, rate)
    r = estimate_batch(t, rate(t), quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G])),
                       P0, tm, field_in_sensor(qm))
    assert set(r.mag_outcomes[50:-1]) == {MagOutcome.USED}
    assert r.mag_outcomes[-1] is MagOutcome.QUEUED  # the IMU stream ended before its hold
    assert wrapped_deg(yaws(r.quaternions[-300:]) - yaws(q[-300:])).max() < 0.3


def test_stale_and_ahead_samples_and_the_window_follows_the_imu_rate() -> None:
    est = AttitudeEstimator()
    stand_still(est, 0.0, 2.0)
    m = quat.rotate(quat.IDENTITY, FIELD)
    assert judged(est, est.stamp - 0.019, m) is MagOutcome.USED
    assert judged(est, est.stamp - 0.021, m) is MagOutcome.STALE
    assert judged(est, est.stamp + 0.021, m) is MagOutcome.AHEAD
    # a 10 Hz IMU: once its interval is seen, samples up to one interval ahead are matched
    slow = AttitudeEstimator()
    for k in range(1, 60):
        slow.update(k * 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, G)
        for j in range(1, 5):
            slow.update_magnetometer(k * 0.1 + 0.02 * j, *m)
    assert slow.mag_counts["mag_stale"] == 0
    assert slow.mag_counts["mag_ahead"] <= 4  # only before the first interval was seen
    assert slow.magnetometer_status().state is MagState.USED
    assert yaw_error_deg(slow.quaternion, 0.0) < 1.0


@pytest.mark.parametrize("estimate", [True, False])
def test_magnetometer_latency_is_estimated_online(estimate: bool) -> None:
    """The field lags its stamps by 12 ms. While the heading swings (±1.5 rad/s, 0–30 s) the
    online estimate converges to the lag; in the steady 2 rad/s spin that follows, the lag would
    otherwise turn the measured field by ω·L = 1.4°."""
    lag = 0.012
    t = np.arange(1, int(50.0 * RATE) + 1) / RATE

    def rate(s):
        wz = np.where(s < 30.0, 1.5 * np.sin(2.0 * np.pi * 0.4 * s) * (s > 2.0), 2.0)
        return np.column_stack([np.zeros_like(s), np.zeros_like(s), wz])

    q = spin_truth(t, rate)
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    m = field_in_sensor(spin_truth(np.maximum(t - lag, 0.0), rate))
    p = P0.replace(mag_latency_estimate=estimate, heading_rotation_noise=0.0)
    r = estimate_batch(t, rate(t), accel, p, t, m)
    late = t > 40.0
    rms = math.sqrt(np.mean(wrapped_deg(yaws(r.quaternions[late]) - yaws(q[late])) ** 2))
    est = AttitudeEstimator(p)
    for k in range(int(30.0 * RATE)):
        est.update(t[k], *rate(t[k:k + 1])[0], *accel[k])
        est.update_magnetometer(t[k], *m[k])
    latency = est.magnetometer_status().latency
    if estimate:
        assert latency == pytest.approx(lag, abs=0.0015)
        assert rms < 0.3
    else:
        assert latency == 0.0
        assert rms > 1.0
    fixed = P0.replace(mag_latency_estimate=False, mag_latency=lag, heading_rotation_noise=0.0)
    assert AttitudeEstimator(fixed).magnetometer_status().latency == lag


def test_batch_interleaves_by_stamp_imu_first_on_equal_stamps() -> None:
    assert interleave([1.0, 2.0, 3.0], [0.5, 1.0, 1.5, 3.0, 4.0]) == [1, 3, 3]
    assert interleave([1.0, 2.0], [math.nan, 1.5, math.inf]) == [1, 3]  # non-finite: at once
    t, q, gyro, accel = tumble(3.0, seed=6)
    m = field_in_sensor(q)
    tm = np.concatenate([t[::3], t[1::3] + 0.001])
    mm = np.concatenate([m[::3], m[1::3]])
    order = np.argsort(tm, kind="stable")
    tm, mm = tm[order], mm[order]
    r = estimate_batch(t, gyro, accel, P0, tm, mm)
    est = AttitudeEstimator(P0)
    j = 0
    for k in range(len(t)):  # the documented order, by hand
        while j < len(tm) and tm[j] < t[k]:
            assert est.update_magnetometer(tm[j], *mm[j]) is MagOutcome.QUEUED
            j += 1
        est.update(t[k], *gyro[k], *accel[k])
        assert np.array_equal(r.quaternions[k], est.quaternion)
    assert r.mag_outcomes.count(MagOutcome.USED) == est.mag_counts["mag_used"] > 0
    assert len(r.mag_outcomes) == len(tm)


def test_arrival_order_within_mag_hold_changes_nothing() -> None:
    """Live == offline with two subscriptions: the same samples handed over early (before the
    IMU samples stamped like them) or up to mag_hold late give bit for bit the same estimate,
    because a sample is matched where its stamp puts it, not where it arrives."""
    t, q, gyro, accel = tumble(3.0, seed=7)
    m = field_in_sensor(q)
    tm, mm = t[::2], m[::2]  # a 200 Hz magnetometer stamped like every second IMU sample
    reference = estimate_batch(t, gyro, accel, P0, tm, mm).quaternions
    hold = P0.mag_hold
    for lateness in (-0.004, 0.0, 0.5 * hold, 0.9 * hold):  # s after its own stamp
        est = AttitudeEstimator(P0)
        arrival = tm + lateness
        j = 0
        out = []
        for k in range(len(t)):
            while j < len(tm) and arrival[j] <= t[k]:  # handed over once "received"
                est.update_magnetometer(tm[j], *mm[j])
                j += 1
            est.update(t[k], *gyro[k], *accel[k])
            out.append(est.quaternion)
        assert np.array_equal(np.array(out), reference), lateness


# ------------------------------------------------------------------------ checks, status
def test_rejections_with_reasons() -> None:
    ok = (1e-5, 2e-5, -4e-5)
    est = AttitudeEstimator()
    assert judged(est, 0.001, ok) is MagOutcome.NO_ESTIMATE
    t = stand_still(est, 0.0, 1.0, start=est.stamp)
    assert est.update_magnetometer(t, math.nan, 0.0, 1e-5) is MagOutcome.NON_FINITE
    assert est.update_magnetometer(math.inf, *ok) is MagOutcome.NON_FINITE
    assert est.update_magnetometer(t, 0.0, 0.0, 0.0) is MagOutcome.ZERO
    assert est.update_magnetometer(0.0, *ok) is MagOutcome.ZERO_STAMP
    assert est.update_magnetometer(-t, *ok) is MagOutcome.INVALID_STAMP
    assert est.update_magnetometer(t, 20.0, 17.0, -46.0) is MagOutcome.RANGE  # µT as T
    assert est.update_magnetometer(t, 1e-7, 0.0, 0.0) is MagOutcome.RANGE
    assert judged(est, est.stamp - 0.5, ok) is MagOutcome.STALE
    assert judged(est, est.stamp + 0.5, ok) is MagOutcome.AHEAD
    assert est.update_magnetometer(est.stamp, *ok) is MagOutcome.QUEUED  # judged later
    for reason in MAG_CORE_OUTCOMES:
        if reason not in (MagOutcome.USED, MagOutcome.DISTURBED, MagOutcome.DISABLED):
            assert est.mag_counts[reason.value] >= 1, reason
    calibrated = AttitudeEstimator(EstimatorParameters(mag_bias_x=3e-4))
    calibrated.update(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    assert calibrated.update_magnetometer(0.01, 3e-4, 0.0, 0.0) is MagOutcome.RANGE  # 0 after
    off = AttitudeEstimator(EstimatorParameters(use_mag=False))
    assert off.update_magnetometer(1.0, *ok) is MagOutcome.DISABLED
    assert off.magnetometer_status().state is MagState.OFF
    assert set(MAG_REJECTION_REASONS).isdisjoint(o.value for o in Outcome)
    with pytest.raises(ValueError, match="mag_min_field"):
        EstimatorParameters(mag_min_field=1e-4, mag_max_field=1e-4)


def test_status_used_disturbed_missing_stale_invalid() -> None:
    est = AttitudeEstimator()
    assert est.magnetometer_status().state is MagState.MISSING
    t = stand_still(est, 0.0, 0.2)
    assert est.magnetometer_status().state is MagState.LEARNING
    t = stand_still(est, 0.0, 2.0, start=t)
    s = est.magnetometer_status()
    assert s.state is MagState.USED and s.fusions > 0
    assert s.field_norm == pytest.approx(B, rel=0.02)
    assert s.dip == pytest.approx(DIP, abs=0.02)
    assert s.reference_dip == pytest.approx(DIP, abs=0.02)
    t = stand_still(est, 0.0, 1.0, field=FIELD * 2.0, start=t)
    assert est.magnetometer_status().state is MagState.DISTURBED
    for k in range(1, 600):  # samples keep coming, stamped 1 s behind
        est.update(t + k / RATE, 0.0, 0.0, 0.0, 0.0, 0.0, G)
        est.update_magnetometer(t + k / RATE - 1.0, *FIELD)
    assert est.magnetometer_status().state is MagState.STALE
    t += 600 / RATE
    for k in range(1, 600):  # now they fail the checks
        est.update(t + k / RATE, 0.0, 0.0, 0.0, 0.0, 0.0, G)
        est.update_magnetometer(t + k / RATE, 0.0, 0.0, 0.0)
    assert est.magnetometer_status().state is MagState.INVALID
    assert est.magnetometer_status().counts["mag_zero"] == 599


def test_garbage_magnetometer_never_breaks_the_estimate() -> None:
    """NaN / Inf / huge / tiny / zero fields, repeated, old and future stamps, during motion:
    every output stays finite and unit, every sample gets an outcome."""
    rng = np.random.default_rng(11)
    est = AttitudeEstimator()
    t = 0.0
    values = [math.nan, math.inf, -math.inf, 1e308, 1e-320, 0.0, 5e-5, -5e-5, 1.0, 44.0]
    outcomes = set()
    for k in range(4000):
        t += 1.0 / RATE
        est.update(t, *rng.normal(0.0, 1.0, 3), *(np.array([0.0, 0.0, G]) + rng.normal(0, 2, 3)))
        if k % 3 == 0:
            m = rng.choice(values, 3) if rng.random() < 0.5 else rng.normal(0.0, 40e-6, 3)
            st = t + rng.choice([0.0, -0.001, 0.002, -0.5, 3.0, -1e9])
            est.update_magnetometer(float(st), *map(float, m))
        q = np.asarray(est.quaternion)
        assert np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-9
        assert np.all(np.isfinite(est.covariance()))
    outcomes = {MagOutcome(k) for k, n in est.mag_counts.items() if n}
    assert sum(est.mag_counts.values()) + est._heading.queued == len(range(0, 4000, 3))
    assert {MagOutcome.NON_FINITE, MagOutcome.RANGE, MagOutcome.STALE} <= outcomes
    assert outcomes & {MagOutcome.USED, MagOutcome.LEARNING, MagOutcome.DISTURBED}

"""Inputs a drone produces (issue 11 §4): impacts, saturation, bad stamps, low rates, jitter.

Each stream is synthetic with an exact truth: a turn about the vertical (and, for the impact,
a tilt) integrated at a fine step, sampled by an ideal instantaneous IMU.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.truth import integrate_exponential

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.outcome import Outcome
from attitude_estimator.core.parameters import STANDARD_GRAVITY, EstimatorParameters

G = STANDARD_GRAVITY


def _truth(t: np.ndarray, rate: callable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orientation at ``t`` for a body rate ``rate(t) -> (N, 3)`` (rad/s), from level, by
    integrating on a 0.1 ms grid; returns (q, gyro, accel) at ``t``."""
    fine = np.arange(0.0, t[-1] + 1e-4, 1e-4)
    w = rate(fine)
    q = integrate_exponential(quat.IDENTITY, 0.5 * (w[:-1] + w[1:]), np.diff(fine))
    q = np.vstack([quat.IDENTITY, q])
    idx = np.clip(np.round(t / 1e-4).astype(int), 0, len(fine) - 1)
    qt = q[idx]
    accel = quat.rotate(quat.conjugate(qt), np.array([0.0, 0.0, G]))
    return qt, rate(t), accel


def _bump(start: float, stop: float, axis_rates) -> callable:
    """A smooth rate pulse ``axis_rates · 2 sin²(π (s − start) / (stop − start))`` (rad/s) on
    ``[start, stop]``: its integral is ``axis_rates · (stop − start)`` (rad)."""
    peak = 2.0 * np.asarray(axis_rates, dtype=float)

    def rate(s: np.ndarray) -> np.ndarray:
        inside = (s > start) & (s < stop)
        shape = np.where(inside, np.sin(np.pi * (s - start) / (stop - start)) ** 2, 0.0)
        return shape[:, None] * peak

    return rate


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    e = quat.multiply(a, quat.conjugate(b))
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(e[..., 0]), 0.0, 1.0)))


def _inclination_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    e = quat.multiply(a, quat.conjugate(b))
    return np.degrees(2.0 * np.arccos(np.clip(np.hypot(e[..., 0], e[..., 3]), 0.0, 1.0)))


P0 = EstimatorParameters(gyro_latency=0.0)  # an ideal IMU has no delay


# ------------------------------------------------------------------------ impacts
def test_landing_impact_while_turning_loses_no_rotation() -> None:
    """20 ms over 16 g while yawing at 10 rad/s: the gyro carries on, < 1° after 1 s."""
    t = 1.0 + np.arange(0, 4000) / 1000.0
    q, g, a = _truth(t, _bump(2.0, 3.0, [0.0, 0.0, 5.0]))  # 10 rad/s at the impact
    impact = (t >= 2.5) & (t < 2.52)
    a[impact] += [0.0, 0.0, 17.0 * G]
    res = estimate_batch(t, g, a, P0)
    assert {res.outcomes[i] for i in np.flatnonzero(impact)} == {Outcome.GYRO_ONLY}
    after = t >= 3.52
    assert _angle_deg(res.quaternions[after], q[after]).max() < 1.0


def test_gyro_over_range_keeps_turning() -> None:
    """A 2000 °/s gyro at its limit on two axes (|ω| = 42 rad/s > max_rate) is integrated."""
    t = 1.0 + np.arange(0, 600) / 1000.0
    q, g, a = _truth(t, _bump(1.2, 1.3, [0.0, 15.0, 15.0]))  # peaks at (0, 30, 30) rad/s
    res = estimate_batch(t, g, a, P0)
    assert Outcome.GYRO_SATURATED in res.outcomes
    assert _angle_deg(res.quaternions[-1], q[-1]) < 1.0


# ------------------------------------------------------------------------ stamps
def _yaw_turn(rate_hz: float, seconds: float = 8.0, jitter: float = 0.0, seed: int = 0):
    """90° turn about the vertical between 2 s and 5 s, sampled at ``rate_hz`` (± jitter)."""
    n = int(seconds * rate_hz)
    rng = np.random.default_rng(seed)
    t = 1.0 + (np.arange(n) + rng.uniform(-jitter, jitter, n)) / rate_hz
    return _truth(t, _bump(3.0, 6.0, [0.0, 0.0, math.radians(90.0) / 3.0])), t


@pytest.mark.parametrize("rate_hz", [10.0, 5.0])
def test_low_rate_streams_track_a_yaw_turn(rate_hz: float) -> None:
    (q, g, a), t = _yaw_turn(rate_hz)
    res = estimate_batch(t, g, a, P0)
    assert Outcome.GAP not in res.outcomes and Outcome.HELD not in res.outcomes
    assert _angle_deg(res.quaternions[1:], q[1:]).max() < 2.0


def test_jitter_of_half_an_interval_stays_in_sequence() -> None:
    (q, g, a), t = _yaw_turn(100.0, jitter=0.5, seed=3)
    res = estimate_batch(t, g, a, P0)
    assert set(res.outcomes[1:]) == {Outcome.USED}
    assert _angle_deg(res.quaternions[1:], q[1:]).max() < 0.5


def test_stamp_jitter_of_half_an_interval_on_regular_samples() -> None:
    """A driver stamping at arrival: the samples are taken every 10 ms but stamped ± 5 ms
    off. Steps telescope (Σ Δt is exact), so the error does not accumulate: each output is
    off by the rotation over its own stamp error, |ω| |δt| (up to 60 °/s × 5 ms = 0.3° at the
    turn's peak), on top of the regular stream's error, and once still again it is back to
    that."""
    (q, g, a), t = _yaw_turn(100.0)  # truth at the regular sampling times
    rng = np.random.default_rng(4)
    stamped = t + rng.uniform(-0.5, 0.5, len(t)) / 100.0
    res = estimate_batch(stamped, g, a, P0)
    assert set(res.outcomes[1:]) == {Outcome.USED}
    clean = _angle_deg(estimate_batch(t, g, a, P0).quaternions, q)
    jittered = _angle_deg(res.quaternions, q)
    own = np.degrees(np.linalg.norm(g, axis=1) * np.abs(stamped - t))  # |ω| |δt|
    excess = (jittered - clean - own)[1:].max()
    still = t > 6.2
    print(f"max error: regular stamps {clean.max():.3f}°, ±50 % stamp jitter "
          f"{jittered.max():.3f}° (beyond |ω| |δt|: {excess:.3f}°); after the turn "
          f"{clean[still].max():.3f}° / {jittered[still].max():.3f}°")
    assert excess < 0.1  # measured 0.04°
    assert jittered[still].max() < clean[still].max() + 0.05  # measured 0.024°


def test_rate_switching_costs_at_most_one_sample_per_switch() -> None:
    """100 Hz ↔ 1 kHz every second: within the accuracy of the 100 Hz stream, except the first
    10 ms step after each switch to 100 Hz, which is held until the next sample confirms it
    (the output of that one sample is the attitude 10 ms before)."""
    stamps, t_now, fast = [], 1.0, False
    while t_now < 9.0:
        stamps.append(t_now)
        fast = int(t_now) % 2 == 0
        t_now += 0.001 if fast else 0.01
    t = np.array(stamps)
    q, g, a = _truth(t, _bump(3.0, 6.0, [0.0, 0.0, math.radians(90.0) / 3.0]))
    res = estimate_batch(t, g, a, P0)
    held = res.outcomes.count(Outcome.HELD)
    assert held <= 8 and Outcome.GAP not in res.outcomes and Outcome.RESET not in res.outcomes
    (q100, g100, a100), t100 = _yaw_turn(100.0, seconds=8.0)
    slow = _angle_deg(estimate_batch(t100, g100, a100, P0).quaternions[1:], q100[1:]).max()
    err = _angle_deg(res.quaternions, q)
    held_rows = np.array([o is Outcome.HELD for o in res.outcomes])
    assert err[1:][~held_rows[1:]].max() < max(2.0 * slow, 0.1)
    step = np.degrees(np.linalg.norm(g, axis=1) * np.diff(t, prepend=t[0]))  # |ω| Δt
    assert np.all(err[held_rows] < step[held_rows] + 0.01)


@pytest.mark.parametrize("ahead", [0.003, 0.05, 0.5, 0.99, 5.0, -5.0])
def test_one_outlier_stamp_costs_only_its_sample(ahead: float) -> None:
    (_, g, a), t = _yaw_turn(200.0)
    k = 900  # during the turn
    bad = t.copy()
    bad[k] += ahead if abs(ahead) > 0.01 else 6 * ahead  # far enough to leave the sequence
    clean = estimate_batch(t, g, a, P0)
    res = estimate_batch(bad, g, a, P0)
    assert res.outcomes[k] in (Outcome.HELD, Outcome.STALE_STAMP)
    others = [o for i, o in enumerate(res.outcomes) if i != k]
    assert set(others[1:]) == {Outcome.USED}
    assert _angle_deg(res.quaternions[k + 1:], clean.quaternions[k + 1:]).max() < 0.05


def test_a_real_gap_still_reinitialises_the_tilt() -> None:
    """No samples for 0.5 s, then the sensor tilted: one held sample, then a gap."""
    est = AttitudeEstimator(P0)
    for k in range(400):
        est.update(1.0 + k / 200.0, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    tilted = quat.from_euler(0.3, 0.0, 0.0)
    a = quat.rotate(quat.conjugate(tilted), [0.0, 0.0, G]).tolist()
    t = 1.0 + 399 / 200.0 + 0.5
    assert est.update(t, 0.0, 0.0, 0.0, *a) is Outcome.HELD
    assert est.update(t + 0.005, 0.0, 0.0, 0.0, *a) is Outcome.GAP
    assert _inclination_deg(np.array(est.quaternion), tilted) < 1e-4


# ------------------------------------------------------------------------ bias at rest
def test_slow_start_of_a_turn_is_not_learnt_as_bias() -> None:
    """A gyro with a 0.3 °/s bias rests 5 s, then yaws 90° with a gentle start (below the
    2 °/s rest threshold for its first 0.18 s), then rests again. The bias is learnt at rest
    and the turn's start is not taken for it: the heading is exact after the turn."""
    rate_hz, bias = 100.0, np.radians([0.0, 0.0, 0.3])
    t = 1.0 + np.arange(int(11.0 * rate_hz)) / rate_hz
    q, g, a = _truth(t, _bump(6.0, 9.0, [0.0, 0.0, math.radians(90.0) / 3.0]))
    est = AttitudeEstimator(P0)
    learnt = {}
    for k in range(len(t)):
        est.update(t[k], *(g[k] + bias), *a[k])
        for mark in (6.0, 9.0):
            if abs(t[k] - mark) < 0.5 / rate_hz:
                learnt[mark] = math.degrees(est.gyro_bias[2])
    heading_error = _angle_deg(np.array(est.quaternion), q[-1])
    print(f"bias z learnt: {learnt[6.0]:.4f} °/s before the turn, {learnt[9.0]:.4f} °/s after "
          f"(true 0.3); heading error {heading_error:.3f}°")
    assert abs(learnt[6.0] - 0.3) < 0.01
    assert abs(learnt[9.0] - 0.3) < 0.002  # before this rule: 0.012 (0.088° of heading)
    assert heading_error < 0.02

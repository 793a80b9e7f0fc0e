"""9D heading: the magnetometer in the core (core/heading.py, core/magnetometer.py, the EKF's
heading update and the batch interleaving).

Streams are synthetic with an exact truth (an ideal instantaneous IMU and magnetometer in a
uniform field), except one BROAD check. Without magnetometer samples the estimator must be the
6D one bit for bit; a disturbed field must never change roll, pitch or the gyro bias.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DATASETS

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.batch import estimate_batch, interleave
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.magnetometer import MagState, wrap_angle
from attitude_estimator.core.outcome import (
    MAG_CORE_OUTCOMES,
    MAG_REJECTION_REASONS,
    MagOutcome,
    Outcome,
)
from attitude_estimator.core.parameters import STANDARD_GRAVITY, EstimatorParameters

G = STANDARD_GRAVITY
RATE = 400.0
B = 50e-6  # T
DIP = math.radians(67.0)
FIELD = np.array([0.0, B * math.cos(DIP), -B * math.sin(DIP)])  # ENU, magnetic north = +y
BROAD = DATASETS / "broad"
P0 = EstimatorParameters(gyro_latency=0.0)  # an ideal sensor has no delay


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _yaws(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q).T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wrapped_deg(a: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi))


def _yaw_error_deg(q, yaw: float) -> float:
    return abs(math.degrees(wrap_angle(_yaw(q) - yaw)))


def _up(q) -> np.ndarray:
    """World up in the sensor frame (rows): the tilt, independent of the heading."""
    return quat.rotate(quat.conjugate(np.asarray(q)), np.array([0.0, 0.0, 1.0]))


def _judged(est: AttitudeEstimator, stamp: float, m) -> MagOutcome:
    """One magnetometer sample's outcome: queued, then judged when the next IMU sample (level,
    still) passes ``stamp + mag_hold`` — against the state as it was before that sample."""
    before = dict(est.mag_counts)
    outcome = est.update_magnetometer(stamp, *m)
    if outcome is not MagOutcome.QUEUED:
        return outcome
    est.update(max(est.stamp + 1.0 / RATE, stamp + est.params.mag_hold + 1e-4),
               0.0, 0.0, 0.0, 0.0, 0.0, G)
    (decided,) = [k for k, n in est.mag_counts.items() if n != before[k]]
    return MagOutcome(decided)


def _still(est: AttitudeEstimator, yaw: float, seconds: float, field=None, start: float = 0.0,
           mag_every: int = 8, seed: int = 0) -> float:
    """Level and still at ENU yaw ``yaw`` (rad): noisy IMU at RATE, magnetometer (the field
    ``field`` in the world frame) with every ``mag_every``-th IMU sample. Returns the last stamp."""
    rng = np.random.default_rng(seed)
    q = quat.from_axis_angle([0.0, 0.0, 1.0], yaw)
    m_s = quat.rotate(quat.conjugate(q), FIELD if field is None else field)
    t = start
    for k in range(round(seconds * RATE)):
        t = start + (k + 1) / RATE
        a = np.array([0.0, 0.0, G]) + rng.normal(0.0, 0.05, 3)
        est.update(t, *rng.normal(0.0, 0.002, 3), *a)
        if k % mag_every == 0:
            est.update_magnetometer(t, *(m_s + rng.normal(0.0, 0.3e-6, 3)))
    return t


def _truth(t: np.ndarray, rate, step: float = 2.5e-4) -> np.ndarray:
    """Orientation (sensor → ENU) at ``t`` (multiples of ``step``) for a body rate
    ``rate(t) -> (N, 3)``, from level and yaw 0, integrated on a ``step`` grid."""
    fine = np.arange(0.0, t[-1] + 2.0 * step, step)
    w = rate(fine)
    q = quat.integrate_exponential_batch(quat.IDENTITY, 0.5 * (w[:-1] + w[1:]), np.diff(fine))
    q = np.vstack([quat.IDENTITY, q])
    return q[np.clip(np.round(t / step).astype(int), 0, len(fine) - 1)]


def _spin_truth(t: np.ndarray, rate) -> np.ndarray:
    """Level orientation at ``t`` for a rate ``rate(t) -> (N, 3)`` about up only (its x, y are
    zero): the yaw is the integral of the z rate (trapezoid on a 0.1 ms grid, vectorised)."""
    fine = np.arange(0.0, t[-1] + 2e-4, 1e-4)
    wz = rate(fine)[:, 2]
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(fine))])
    return quat.from_axis_angle([0.0, 0.0, 1.0], np.interp(t, fine, yaw))


def _tumble(seconds: float, seed: int = 0, imu_rate: float = RATE):
    """A random, smooth tumble (rates up to ~2 rad/s about every axis) with an exact truth:
    stamps, truth q, gyro (rad/s), accel (m/s², gravity only)."""
    rng = np.random.default_rng(seed)
    freqs = rng.uniform(0.1, 0.8, (3, 3))
    phases = rng.uniform(0.0, 2 * np.pi, (3, 3))

    def rate(s: np.ndarray) -> np.ndarray:
        return np.stack([0.7 * np.sin(2 * np.pi * freqs[i][:, None] * s + phases[i][:, None])
                         .sum(axis=0) for i in range(3)], axis=-1)

    t = np.arange(1, int(seconds * imu_rate) + 1) / imu_rate
    q = _truth(t, rate)
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    return t, q, rate(t), accel


def _field_in_sensor(q: np.ndarray, field=FIELD) -> np.ndarray:
    return quat.rotate(quat.conjugate(q), np.broadcast_to(field, (len(q), 3)))


# ------------------------------------------------------------------------ heading
def test_black_box_heading_30_deg_within_5_s() -> None:
    """Issue 12's target: level and still, field for a heading of 30°, yaw within 2° after 5 s."""
    est = AttitudeEstimator()
    _still(est, math.radians(30.0), 5.0)
    assert _yaw_error_deg(est.quaternion, math.radians(30.0)) < 2.0
    assert est.magnetometer_status().state is MagState.USED


@pytest.mark.parametrize("yaw_deg", [-170.0, -90.0, 0.0, 120.0, 179.0])
def test_aligns_any_heading(yaw_deg: float) -> None:
    est = AttitudeEstimator()
    _still(est, math.radians(yaw_deg), 5.0)
    assert _yaw_error_deg(est.quaternion, math.radians(yaw_deg)) < 2.0


def test_declination_makes_world_y_true_north() -> None:
    """Magnetic north 10° east of true north: the true-north ENU yaw is the magnetic one − 10°
    (imu_filter_madgwick's sign; its yaw_offset is the node's output rotation)."""
    est = AttitudeEstimator(EstimatorParameters(declination=math.radians(10.0)))
    _still(est, math.radians(30.0), 5.0)
    assert _yaw_error_deg(est.quaternion, math.radians(20.0)) < 1.0


def test_ned_output_heading() -> None:
    """The same field in the NED output frame: yaw about down, from north: 90° − 30° = 60°."""
    est = AttitudeEstimator(EstimatorParameters(world_frame="ned"))
    _still(est, math.radians(30.0), 5.0)
    w, x, y, z = est.quaternion
    ned_yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    assert abs(math.degrees(wrap_angle(ned_yaw - math.radians(60.0)))) < 2.0


def test_yaw_covariance_real_and_grows_while_rejected() -> None:
    est = AttitudeEstimator()
    t = _still(est, 0.3, 10.0)
    var_clean = est.covariance()[2, 2]
    assert var_clean < math.radians(3.0) ** 2  # real, not ≈ π²
    t = _still(est, 0.3, 5.0, field=FIELD * 1.6, start=t)  # disturbed: norm +60 %
    assert est.magnetometer_status().state is MagState.DISTURBED
    var_rejected = est.covariance()[2, 2]
    assert var_rejected > var_clean
    _still(est, 0.3, 3.0, start=t)  # clean again: trusted, variance back down
    assert est.magnetometer_status().state is MagState.USED
    assert est.covariance()[2, 2] < var_rejected


def test_disturbed_field_is_not_fused_and_heading_holds() -> None:
    est = AttitudeEstimator()
    t = _still(est, 0.5, 6.0)
    yaw0 = _yaw(est.quaternion)
    # a field turned by 40° about up with a changed dip: disturbed (dip and norm)
    rot = quat.from_axis_angle([0.0, 0.0, 1.0], math.radians(40.0))
    bad = quat.rotate(rot, FIELD) + np.array([0.0, 0.0, -25e-6])
    fused = est.mag_fusions
    _still(est, 0.5, 5.0, field=bad, start=t)
    assert est.mag_fusions == fused
    assert est.mag_counts["mag_disturbed"] > 0
    assert _yaw_error_deg(est.quaternion, yaw0) < 0.5


def test_slow_magnetometer_and_falls_back_when_it_stops() -> None:
    est = AttitudeEstimator()
    t = _still(est, 1.0, 6.0, mag_every=40)  # 10 Hz magnetometer
    assert _yaw_error_deg(est.quaternion, 1.0) < 2.0
    var = est.covariance()[2, 2]
    _still(est, 1.0, 5.0, start=t, mag_every=10 ** 9)  # one more sample, then none
    assert est.magnetometer_status().state is MagState.MISSING
    assert est.covariance()[2, 2] > var
    assert _yaw_error_deg(est.quaternion, 1.0) < 2.0


def test_new_steady_field_is_accepted_only_with_rotation() -> None:
    """A changed but steady field (a new environment) becomes the reference after
    mag_new_time of rotation; while still it stays rejected (it could be a magnet on the board)."""
    est = AttitudeEstimator(EstimatorParameters(mag_new_time=2.0))
    t = _still(est, 0.0, 3.0)
    new = FIELD * 1.5
    t = _still(est, 0.0, 4.0, field=new, start=t)
    assert est.magnetometer_status().state is MagState.DISTURBED
    rng = np.random.default_rng(5)
    rate = math.radians(40.0)
    yaw = 0.0
    for k in range(int(4.0 * RATE)):  # turn about up at 40°/s in the new field
        t += 1.0 / RATE
        yaw += rate / RATE
        est.update(t, *rng.normal(0.0, 0.002, 2), rate, 0.0, 0.0, G)
        if k % 8 == 0:
            q = quat.from_axis_angle([0.0, 0.0, 1.0], yaw)
            est.update_magnetometer(t, *quat.rotate(quat.conjugate(q), new))
    status = est.magnetometer_status()
    assert status.state is MagState.USED
    assert status.reference_norm == pytest.approx(np.linalg.norm(new), rel=0.02)


def test_heading_variance_grows_with_the_turn() -> None:
    """Once aligned, turning adds heading_rotation_noise² per radian turned about the vertical
    (on top of the gyro noise); before alignment nothing is added."""
    def turned(noise: float) -> tuple[float, float]:
        est = AttitudeEstimator(EstimatorParameters(heading_rotation_noise=noise))
        t = _still(est, 0.0, 3.0)
        before = est.covariance()[2, 2]
        for k in range(1, int(10.0 * RATE) + 1):  # 10 rad about up, no magnetometer
            est.update(t + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
        return before, est.covariance()[2, 2]

    b0, a0 = turned(0.0)
    b1, a1 = turned(0.02)
    assert b0 == pytest.approx(b1, rel=1e-3)
    assert (a1 - b1) - (a0 - b0) == pytest.approx(0.02 ** 2 * 10.0, rel=0.05)
    unaligned = []
    for noise in (0.0, 0.02):
        est = AttitudeEstimator(EstimatorParameters(heading_rotation_noise=noise))
        _still(est, 0.0, 0.3)  # samples matched, no reference learnt yet
        assert est.mag_fusions == 0
        for k in range(1, 400):
            est.update(0.3 + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
        unaligned.append(est.covariance())
    assert np.array_equal(*unaligned)


def test_heading_reinitialises_after_a_gap() -> None:
    """A forward gap re-initialises (heading kept, P_zz = π²); the next fusion re-aligns."""
    est = AttitudeEstimator()
    t = _still(est, 2.0, 5.0)
    assert est.update(t + 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.HELD
    assert est.update(t + 1.0025, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.GAP
    assert est.covariance()[2, 2] > 9.0
    quiet = AttitudeEstimator(EstimatorParameters(heading_rotation_noise=0.0))
    tq = _still(quiet, 2.0, 5.0)
    quiet.update(tq + 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    quiet.update(tq + 1.0025, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    for k in range(1, 200):  # turning after the gap: no rotation noise while unaligned
        est.update(t + 1.0025 + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
        quiet.update(tq + 1.0025 + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
    assert est.covariance()[2, 2] == quiet.covariance()[2, 2]
    t += 1.0025 + 199 / RATE
    _still(est, 2.0 + 199 / RATE, 1.0, start=t)
    assert est.covariance()[2, 2] < math.radians(5.0) ** 2
    assert _yaw_error_deg(est.quaternion, 2.0 + 199 / RATE) < 2.0


# ------------------------------------------------------------------------ never tilts
def test_heading_update_never_tilts_and_leaves_the_bias() -> None:
    """The proof as a test: 50 arbitrary (unvetted) field sums straight into the heading
    update. Tilt R(q)ᵀe_z equal to rounding, the bias bit for bit, and the tilt/bias block of
    the covariance only turned with the frame (P ← G P Gᵀ undone)."""
    est = AttitudeEstimator()
    _still(est, 0.2, 3.0)
    rng = np.random.default_rng(3)
    keep = [0, 1, 3, 4, 5]
    for _ in range(50):
        up0, bias0, P0_ = _up(est._q), est.gyro_bias, est._filter.P.copy()
        psi0 = _yaw(est._q)
        est._fuse_heading(*rng.normal(0.0, 40e-6, 3), 0.04)
        assert est.gyro_bias == bias0
        np.testing.assert_allclose(_up(est._q), up0, atol=1e-14)
        dpsi = wrap_angle(_yaw(est._q) - psi0)
        c, s = math.cos(dpsi), math.sin(dpsi)
        g = np.eye(6)
        g[:2, :2] = [[c, -s], [s, c]]
        back = g.T @ est._filter.P @ g
        np.testing.assert_allclose(back[np.ix_(keep, keep)], P0_[np.ix_(keep, keep)],
                                   rtol=1e-12, atol=1e-18)


def test_field_sum_is_turned_by_the_gravity_correction() -> None:
    """The interval's samples were rotated with q before the gravity correction c; the heading
    measurement must see them as q after it does: m̄ ← c m̄ (here c = 0.1 rad about up)."""
    est = AttitudeEstimator()
    _still(est, 0.0, 1.0, mag_every=10 ** 9)  # aligned tilt, heading unknown (P_zz ≈ π²)
    est._mag_sum = (*FIELD, 0.04)
    q = est._q
    half = 0.5 * 0.1
    before = quat.multiply(np.array([math.cos(half), 0.0, 0.0, -math.sin(half)]), np.array(q))
    est._correct_heading(tuple(before.tolist()))  # as if c = q ⊗ before* had just been applied
    assert est.magnetometer_status().innovation == pytest.approx(-0.1, abs=1e-9)


def test_first_alignment_turns_every_world_frame_state() -> None:
    """Start 5° tilted wrong, then a 150° heading alignment while the tilt still converges: the
    gravity low-pass (and the covariance) turn with the heading, so the tilt follows 6D."""
    t, q, gyro, accel = _tumble(6.0, seed=8)
    spin = quat.from_axis_angle([0.0, 0.0, 1.0], math.radians(150.0))
    q = quat.multiply(spin, q)  # the same motion, heading 150°
    accel = accel.copy()
    accel[0] = quat.rotate(quat.from_axis_angle([1.0, 0.0, 0.0], math.radians(5.0)), accel[0])
    m = _field_in_sensor(q)
    r9 = estimate_batch(t, gyro, accel, P0, t[::4], m[::4])
    r6 = estimate_batch(t, gyro, accel, P0)
    tilt = np.degrees(np.arccos(np.clip(np.sum(_up(r9.quaternions) * _up(r6.quaternions),
                                               axis=1), -1.0, 1.0)))
    assert tilt.max() < 0.01
    assert _yaw_error_deg(r9.quaternions[-1], _yaw(q[-1])) < 2.0


def test_disturbed_field_changes_nothing_but_its_count() -> None:
    """Tumbling with a clean field, then a magnet (norm +80 %): the state, covariance and bias
    are bit for bit those of the same run whose magnetometer stops when the magnet comes."""
    t, q, gyro, accel = _tumble(20.0, seed=2)
    m = _field_in_sensor(q)
    magnet = len(t) // 2
    bad = m.copy()
    bad[magnet:] *= 1.8
    every = slice(None, None, 4)
    with_magnet = estimate_batch(t, gyro, accel, P0, t[every], bad[every])
    stops = estimate_batch(t, gyro, accel, P0, t[:magnet][::4], m[:magnet][::4])
    assert MagOutcome.DISTURBED in with_magnet.mag_outcomes
    assert MagOutcome.USED in with_magnet.mag_outcomes
    np.testing.assert_array_equal(with_magnet.quaternions, stops.quaternions)
    np.testing.assert_array_equal(with_magnet.covariances, stops.covariances)
    np.testing.assert_array_equal(with_magnet.gyro_biases, stops.gyro_biases)


def test_undetectable_field_error_turns_only_the_heading() -> None:
    """A field 30° off in azimuth but with the right norm and dip cannot be detected: the
    heading follows it, roll/pitch and the bias stay those of 6D (to second order)."""
    t, q, gyro, accel = _tumble(30.0, seed=4)
    turned = quat.rotate(quat.from_axis_angle([0.0, 0.0, 1.0], math.radians(30.0)), FIELD)
    m = _field_in_sensor(q, turned)
    r9 = estimate_batch(t, gyro, accel, P0, t[::4], m[::4])
    r6 = estimate_batch(t, gyro, accel, P0)
    ok = np.all(np.isfinite(r9.quaternions), axis=1)
    tilt = np.degrees(np.arccos(np.clip(np.sum(_up(r9.quaternions[ok]) * _up(r6.quaternions[ok]),
                                               axis=1), -1.0, 1.0)))
    assert tilt.max() < 2e-3  # degrees
    np.testing.assert_allclose(r9.gyro_biases[ok], r6.gyro_biases[ok], atol=1e-6)
    assert _yaw_error_deg(r9.quaternions[-1], _yaw(q[-1]) - math.radians(30.0)) < 2.0


# ------------------------------------------------------------------------ 6D unchanged
@pytest.mark.parametrize("sampling", ["instantaneous", "interval_mean"])
def test_without_magnetometer_samples_6d_is_bit_identical(sampling: str) -> None:
    """No magnetometer input, the magnetometer switched off, or every sample rejected before
    matching (µT passed as T, [0 0 0], NaN): quaternions, covariances and biases are
    np.array_equal."""
    t, q, gyro, accel = _tumble(8.0, seed=1)
    rng = np.random.default_rng(1)
    gyro = gyro + rng.normal(0.0, 0.01, gyro.shape)
    accel = accel + rng.normal(0.0, 0.3, accel.shape)
    p = EstimatorParameters(gyro_sampling=sampling, gyro_latency=0.004)
    m = _field_in_sensor(q)
    base = estimate_batch(t, gyro, accel, p)
    runs = {
        "empty": estimate_batch(t, gyro, accel, p, np.empty(0), np.empty((0, 3))),
        "use_mag false": estimate_batch(t, gyro, accel, p.replace(use_mag=False), t, m),
        "µT as T": estimate_batch(t, gyro, accel, p, t, m * 1e6),
        "zero": estimate_batch(t, gyro, accel, p, t, np.zeros_like(m)),
        "NaN": estimate_batch(t, gyro, accel, p, t, m * math.nan),
    }
    for name, r in runs.items():
        for field in ("quaternions", "covariances", "gyro_biases"):
            assert np.array_equal(getattr(base, field), getattr(r, field)), (name, field)
        assert r.outcomes == base.outcomes
    assert base.mag_outcomes is None
    assert set(runs["zero"].mag_outcomes) == {MagOutcome.ZERO}


def test_without_magnetometer_samples_the_heading_step_never_runs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The 6D code path is the code without the magnetometer: the heading step (the only hook
    that touches the state) is never called without magnetometer samples."""
    t, _, gyro, accel = _tumble(4.0, seed=3)

    def never(self: AttitudeEstimator, q_before: tuple) -> None:
        raise AssertionError("heading step without magnetometer samples")

    monkeypatch.setattr(AttitudeEstimator, "_correct_heading", never)
    r = estimate_batch(t, gyro, accel, EstimatorParameters(gyro_latency=0.004))
    assert all(o.accepted for o in r.outcomes)


def test_broad_heading_and_tilt_unchanged() -> None:
    from attitude_estimator.data.broad import load_broad

    path = BROAD / "02_undisturbed_slow_rotation_B.hdf5"
    if not path.exists():
        pytest.skip("BROAD trial not available")
    rec = load_broad(path)
    r9 = estimate_batch(rec.stamps, rec.gyro, rec.accel, None, rec.stamps, rec.mag)
    r6 = estimate_batch(rec.stamps, rec.gyro, rec.accel)
    ok = np.all(np.isfinite(r9.quaternions), axis=1) & np.all(np.isfinite(rec.reference), axis=1)
    e = quat.multiply(r9.quaternions[ok], quat.conjugate(rec.reference[ok]))
    heading = np.degrees(2.0 * np.arctan(np.abs(e[:, 3] / e[:, 0])))
    assert np.sqrt(np.mean(heading[rec.movement[ok]] ** 2)) < 2.0
    tilt = np.degrees(np.arccos(np.clip(np.sum(_up(r9.quaternions[ok]) * _up(r6.quaternions[ok]),
                                               axis=1), -1.0, 1.0)))
    assert tilt.max() < 0.01
    assert np.median(np.degrees(np.sqrt(r9.covariances[ok, 2, 2]))) < 3.0


# ------------------------------------------------------------------------ stamps, latency
def test_matching_takes_the_orientation_to_the_sample_stamp() -> None:
    """Turning at 4 rad/s with a 100 Hz IMU and magnetometer stamps 5 ms after the IMU's: the
    heading is right only if each sample is taken to its own stamp (20 mrad = 1.1° otherwise)."""
    imu_rate = 100.0
    t = np.arange(1, int(8.0 * imu_rate) + 1) / imu_rate
    spin = 4.0

    def rate(s):
        return np.column_stack([np.zeros_like(s), np.zeros_like(s), np.where(s > 1.0, spin, 0.0)])

    q = _spin_truth(t, rate)
    tm = t[:-1] + 0.005
    qm = _spin_truth(tm, rate)
    r = estimate_batch(t, rate(t), quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G])),
                       P0, tm, _field_in_sensor(qm))
    assert set(r.mag_outcomes[50:-1]) == {MagOutcome.USED}
    assert r.mag_outcomes[-1] is MagOutcome.QUEUED  # the IMU stream ended before its hold
    assert _wrapped_deg(_yaws(r.quaternions[-300:]) - _yaws(q[-300:])).max() < 0.3


def test_stale_and_ahead_samples_and_the_window_follows_the_imu_rate() -> None:
    est = AttitudeEstimator()
    _still(est, 0.0, 2.0)
    m = quat.rotate(quat.IDENTITY, FIELD)
    assert _judged(est, est.stamp - 0.019, m) is MagOutcome.USED
    assert _judged(est, est.stamp - 0.021, m) is MagOutcome.STALE
    assert _judged(est, est.stamp + 0.021, m) is MagOutcome.AHEAD
    # a 10 Hz IMU: once its interval is seen, samples up to one interval ahead are matched
    slow = AttitudeEstimator()
    for k in range(1, 60):
        slow.update(k * 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, G)
        for j in range(1, 5):
            slow.update_magnetometer(k * 0.1 + 0.02 * j, *m)
    assert slow.mag_counts["mag_stale"] == 0
    assert slow.mag_counts["mag_ahead"] <= 4  # only before the first interval was seen
    assert slow.magnetometer_status().state is MagState.USED
    assert _yaw_error_deg(slow.quaternion, 0.0) < 1.0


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

    q = _spin_truth(t, rate)
    accel = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, G]))
    m = _field_in_sensor(_spin_truth(np.maximum(t - lag, 0.0), rate))
    p = P0.replace(mag_latency_estimate=estimate, heading_rotation_noise=0.0)
    r = estimate_batch(t, rate(t), accel, p, t, m)
    late = t > 40.0
    rms = math.sqrt(np.mean(_wrapped_deg(_yaws(r.quaternions[late]) - _yaws(q[late])) ** 2))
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
    t, q, gyro, accel = _tumble(3.0, seed=6)
    m = _field_in_sensor(q)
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
    t, q, gyro, accel = _tumble(3.0, seed=7)
    m = _field_in_sensor(q)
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
    assert _judged(est, 0.001, ok) is MagOutcome.NO_ESTIMATE
    t = _still(est, 0.0, 1.0, start=est.stamp)
    assert est.update_magnetometer(t, math.nan, 0.0, 1e-5) is MagOutcome.NON_FINITE
    assert est.update_magnetometer(math.inf, *ok) is MagOutcome.NON_FINITE
    assert est.update_magnetometer(t, 0.0, 0.0, 0.0) is MagOutcome.ZERO
    assert est.update_magnetometer(0.0, *ok) is MagOutcome.ZERO_STAMP
    assert est.update_magnetometer(-t, *ok) is MagOutcome.INVALID_STAMP
    assert est.update_magnetometer(t, 20.0, 17.0, -46.0) is MagOutcome.RANGE  # µT as T
    assert est.update_magnetometer(t, 1e-7, 0.0, 0.0) is MagOutcome.RANGE
    assert _judged(est, est.stamp - 0.5, ok) is MagOutcome.STALE
    assert _judged(est, est.stamp + 0.5, ok) is MagOutcome.AHEAD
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
    t = _still(est, 0.0, 0.2)
    assert est.magnetometer_status().state is MagState.LEARNING
    t = _still(est, 0.0, 2.0, start=t)
    s = est.magnetometer_status()
    assert s.state is MagState.USED and s.fusions > 0
    assert s.field_norm == pytest.approx(B, rel=0.02)
    assert s.dip == pytest.approx(DIP, abs=0.02)
    assert s.reference_dip == pytest.approx(DIP, abs=0.02)
    t = _still(est, 0.0, 1.0, field=FIELD * 2.0, start=t)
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
    assert sum(est.mag_counts.values()) + len(est._mag_queue) == len(range(0, 4000, 3))
    assert {MagOutcome.NON_FINITE, MagOutcome.RANGE, MagOutcome.STALE} <= outcomes
    assert outcomes & {MagOutcome.USED, MagOutcome.LEARNING, MagOutcome.DISTURBED}

"""9D heading: the magnetometer in the core (core/heading.py, core/magnetometer.py, the EKF's
heading update); its stamps, latency, checks and status are in test_magnetometer_stamps.py,
the streams and helpers in mag_streams.py.

Streams are synthetic with an exact truth (an ideal instantaneous IMU and magnetometer in a
uniform field), except one BROAD check. Without magnetometer samples the estimator must be the
6D one bit for bit; a disturbed field must never change roll, pitch or the gyro bias.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.mag_streams import (
    BROAD,
    FIELD,
    P0,
    RATE,
    G,
    field_in_sensor,
    stand_still,
    tilt_between_deg,
    tumble,
    up_in_sensor,
    yaw_error_deg,
    yaw_of,
)

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.heading import HeadingFusion
from attitude_estimator.core.magnetometer import MagState, wrap_angle
from attitude_estimator.core.outcome import (
    MagOutcome,
    Outcome,
)
from attitude_estimator.core.parameters import EstimatorParameters


# ------------------------------------------------------------------------ heading
def test_black_box_heading_30_deg_within_5_s() -> None:
    """Issue 12's target: level and still, field for a heading of 30°, yaw within 2° after 5 s."""
    est = AttitudeEstimator()
    stand_still(est, math.radians(30.0), 5.0)
    assert yaw_error_deg(est.quaternion, math.radians(30.0)) < 2.0
    assert est.magnetometer_status().state is MagState.USED


@pytest.mark.parametrize("yaw_deg", [-170.0, -90.0, 0.0, 120.0, 179.0])
def test_aligns_any_heading(yaw_deg: float) -> None:
    est = AttitudeEstimator()
    stand_still(est, math.radians(yaw_deg), 5.0)
    assert yaw_error_deg(est.quaternion, math.radians(yaw_deg)) < 2.0


def test_declination_makes_world_y_true_north() -> None:
    """Magnetic north 10° east of true north: the true-north ENU yaw is the magnetic one − 10°
    (imu_filter_madgwick's sign; its yaw_offset is the node's output rotation)."""
    est = AttitudeEstimator(EstimatorParameters(declination=math.radians(10.0)))
    stand_still(est, math.radians(30.0), 5.0)
    assert yaw_error_deg(est.quaternion, math.radians(20.0)) < 1.0


def test_ned_output_heading() -> None:
    """The same field in the NED output frame: yaw about down, from north: 90° − 30° = 60°."""
    est = AttitudeEstimator(EstimatorParameters(world_frame="ned"))
    stand_still(est, math.radians(30.0), 5.0)
    w, x, y, z = est.quaternion
    ned_yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    assert abs(math.degrees(wrap_angle(ned_yaw - math.radians(60.0)))) < 2.0


def test_yaw_covariance_real_and_grows_while_rejected() -> None:
    est = AttitudeEstimator()
    t = stand_still(est, 0.3, 10.0)
    var_clean = est.covariance()[2, 2]
    assert var_clean < math.radians(3.0) ** 2  # real, not ≈ π²
    t = stand_still(est, 0.3, 5.0, field=FIELD * 1.6, start=t)  # disturbed: norm +60 %
    assert est.magnetometer_status().state is MagState.DISTURBED
    var_rejected = est.covariance()[2, 2]
    assert var_rejected > var_clean
    stand_still(est, 0.3, 3.0, start=t)  # clean again: trusted, variance back down
    assert est.magnetometer_status().state is MagState.USED
    assert est.covariance()[2, 2] < var_rejected


def test_disturbed_field_is_not_fused_and_heading_holds() -> None:
    est = AttitudeEstimator()
    t = stand_still(est, 0.5, 6.0)
    yaw0 = yaw_of(est.quaternion)
    # a field turned by 40° about up with a changed dip: disturbed (dip and norm)
    rot = quat.from_axis_angle([0.0, 0.0, 1.0], math.radians(40.0))
    bad = quat.rotate(rot, FIELD) + np.array([0.0, 0.0, -25e-6])
    fused = est.mag_fusions
    stand_still(est, 0.5, 5.0, field=bad, start=t)
    assert est.mag_fusions == fused
    assert est.mag_counts["mag_disturbed"] > 0
    assert yaw_error_deg(est.quaternion, yaw0) < 0.5


def test_slow_magnetometer_and_falls_back_when_it_stops() -> None:
    est = AttitudeEstimator()
    t = stand_still(est, 1.0, 6.0, mag_every=40)  # 10 Hz magnetometer
    assert yaw_error_deg(est.quaternion, 1.0) < 2.0
    var = est.covariance()[2, 2]
    stand_still(est, 1.0, 5.0, start=t, mag_every=10 ** 9)  # one more sample, then none
    assert est.magnetometer_status().state is MagState.MISSING
    assert est.covariance()[2, 2] > var
    assert yaw_error_deg(est.quaternion, 1.0) < 2.0


def test_new_steady_field_is_accepted_only_with_rotation() -> None:
    """A changed but steady field (a new environment) becomes the reference after
    mag_new_time of rotation; while still it stays rejected (it could be a magnet on the board)."""
    est = AttitudeEstimator(EstimatorParameters(mag_new_time=2.0))
    t = stand_still(est, 0.0, 3.0)
    new = FIELD * 1.5
    t = stand_still(est, 0.0, 4.0, field=new, start=t)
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
        t = stand_still(est, 0.0, 3.0)
        before = est.covariance()[2, 2]
        for k in range(1, int(10.0 * RATE) + 1):  # 10 rad about up, no magnetometer
            est.update(t + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
        return before, est.covariance()[2, 2]

    b0, a0 = turned(0.0)
    b1, a1 = turned(0.02)
    assert b0 == pytest.approx(b1, rel=1e-2)  # (standing still turns by the noise only)
    assert (a1 - b1) - (a0 - b0) == pytest.approx(0.02 ** 2 * 10.0, rel=0.05)
    unaligned = []
    for noise in (0.0, 0.02):
        est = AttitudeEstimator(EstimatorParameters(heading_rotation_noise=noise))
        stand_still(est, 0.0, 0.3)  # samples matched, no reference learnt yet
        assert est.mag_fusions == 0
        for k in range(1, 400):
            est.update(0.3 + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
        unaligned.append(est.covariance())
    assert np.array_equal(*unaligned)


def test_heading_reinitialises_after_a_gap() -> None:
    """A forward gap re-initialises (heading kept, P_zz = π²); the next fusion re-aligns."""
    est = AttitudeEstimator()
    t = stand_still(est, 2.0, 5.0)
    assert est.update(t + 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.HELD
    assert est.update(t + 1.0025, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.GAP
    assert est.covariance()[2, 2] > 9.0
    quiet = AttitudeEstimator(EstimatorParameters(heading_rotation_noise=0.0))
    tq = stand_still(quiet, 2.0, 5.0)
    quiet.update(tq + 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    quiet.update(tq + 1.0025, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    for k in range(1, 200):  # turning after the gap: no rotation noise while unaligned
        est.update(t + 1.0025 + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
        quiet.update(tq + 1.0025 + k / RATE, 0.0, 0.0, 1.0, 0.0, 0.0, G)
    assert est.covariance()[2, 2] == quiet.covariance()[2, 2]
    t += 1.0025 + 199 / RATE
    stand_still(est, 2.0 + 199 / RATE, 1.0, start=t)
    assert est.covariance()[2, 2] < math.radians(5.0) ** 2
    assert yaw_error_deg(est.quaternion, 2.0 + 199 / RATE) < 2.0


# ------------------------------------------------------------------------ never tilts
def test_heading_update_never_tilts_and_leaves_the_bias() -> None:
    """The proof as a test: 50 arbitrary (unvetted) field sums straight into the heading
    update. Tilt R(q)ᵀe_z equal to rounding, the bias bit for bit, and the tilt/bias block of
    the covariance only turned with the frame (P ← G P Gᵀ undone)."""
    est = AttitudeEstimator()
    stand_still(est, 0.2, 3.0)
    rng = np.random.default_rng(3)
    keep = [0, 1, 3, 4, 5]
    for _ in range(50):
        up0, bias0, P0_ = up_in_sensor(est._q), est.gyro_bias, est._filter.P.copy()
        psi0 = yaw_of(est._q)
        psi = est._heading._fuse(*rng.normal(0.0, 40e-6, 3), 0.04, est._filter)
        if psi is not None:
            est._turn_heading(psi)
        assert est.gyro_bias == bias0
        np.testing.assert_allclose(up_in_sensor(est._q), up0, atol=1e-14)
        dpsi = wrap_angle(yaw_of(est._q) - psi0)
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
    stand_still(est, 0.0, 1.0, mag_every=10 ** 9)  # aligned tilt, heading unknown (P_zz ≈ π²)
    est._heading._sum = (*FIELD, 0.04)
    q = est._q
    half = 0.5 * 0.1
    before = quat.multiply(np.array([math.cos(half), 0.0, 0.0, -math.sin(half)]), np.array(q))
    # as if c = q ⊗ before* had just been applied
    est._heading.correct(tuple(before.tolist()), q, est._filter)
    assert est.magnetometer_status().innovation == pytest.approx(-0.1, abs=1e-9)


def test_first_alignment_turns_every_world_frame_state() -> None:
    """Start 5° tilted wrong, then a 150° heading alignment while the tilt still converges: the
    gravity low-pass (and the covariance) turn with the heading, so the tilt follows 6D."""
    t, q, gyro, accel = tumble(6.0, seed=8)
    spin = quat.from_axis_angle([0.0, 0.0, 1.0], math.radians(150.0))
    q = quat.multiply(spin, q)  # the same motion, heading 150°
    accel = accel.copy()
    accel[0] = quat.rotate(quat.from_axis_angle([1.0, 0.0, 0.0], math.radians(5.0)), accel[0])
    m = field_in_sensor(q)
    r9 = estimate_batch(t, gyro, accel, P0, t[::4], m[::4])
    r6 = estimate_batch(t, gyro, accel, P0)
    tilt = tilt_between_deg(r9.quaternions, r6.quaternions)
    assert tilt.max() < 0.01
    assert yaw_error_deg(r9.quaternions[-1], yaw_of(q[-1])) < 2.0


def test_disturbed_field_changes_nothing_but_its_count() -> None:
    """Tumbling with a clean field, then a magnet (norm +80 %): the state, covariance and bias
    are bit for bit those of the same run whose magnetometer stops when the magnet comes."""
    t, q, gyro, accel = tumble(20.0, seed=2)
    m = field_in_sensor(q)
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
    t, q, gyro, accel = tumble(30.0, seed=4)
    turned = quat.rotate(quat.from_axis_angle([0.0, 0.0, 1.0], math.radians(30.0)), FIELD)
    m = field_in_sensor(q, turned)
    r9 = estimate_batch(t, gyro, accel, P0, t[::4], m[::4])
    r6 = estimate_batch(t, gyro, accel, P0)
    ok = np.all(np.isfinite(r9.quaternions), axis=1)
    tilt = tilt_between_deg(r9.quaternions[ok], r6.quaternions[ok])
    assert tilt.max() < 2e-3  # degrees
    np.testing.assert_allclose(r9.gyro_biases[ok], r6.gyro_biases[ok], atol=1e-6)
    assert yaw_error_deg(r9.quaternions[-1], yaw_of(q[-1]) - math.radians(30.0)) < 2.0


# ------------------------------------------------------------------------ 6D unchanged
@pytest.mark.parametrize("sampling", ["instantaneous", "interval_mean"])
def test_without_magnetometer_samples_6d_is_bit_identical(sampling: str) -> None:
    """No magnetometer input, the magnetometer switched off, or every sample rejected before
    matching (µT passed as T, [0 0 0], NaN): quaternions, covariances and biases are
    np.array_equal."""
    t, q, gyro, accel = tumble(8.0, seed=1)
    rng = np.random.default_rng(1)
    gyro = gyro + rng.normal(0.0, 0.01, gyro.shape)
    accel = accel + rng.normal(0.0, 0.3, accel.shape)
    p = EstimatorParameters(gyro_sampling=sampling, gyro_latency=0.004)
    m = field_in_sensor(q)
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
    t, _, gyro, accel = tumble(4.0, seed=3)

    def never(self: HeadingFusion, *args: object) -> None:
        raise AssertionError("heading step without magnetometer samples")

    monkeypatch.setattr(HeadingFusion, "correct", never)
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
    tilt = tilt_between_deg(r9.quaternions[ok], r6.quaternions[ok])
    assert tilt.max() < 0.01
    assert np.median(np.degrees(np.sqrt(r9.covariances[ok, 2, 2]))) < 3.0

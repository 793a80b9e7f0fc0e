"""Fair comparisons (evaluation.peers.Treatment): every peer gets our output prediction τ and
our sample-timing convention, and evaluate's --param applies to every filter."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.evaluate_cli import TRIAL, evaluate, synthetic_recording

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.evaluation import peers
from attitude_estimator.evaluation.peers import Treatment

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def recorder(monkeypatch: pytest.MonkeyPatch) -> dict:
    """A fake peer 'probe' that records the rates it is fed and returns a fixed attitude with
    a known bias estimate."""
    seen: dict = {}

    def probe(gyro: np.ndarray, accel: np.ndarray, period: float) -> peers.PeerOutput:
        seen["gyro"] = gyro.copy()
        q = np.tile(quat.from_euler(0.1, -0.2, 0.3), (len(gyro), 1))
        seen["bias"] = np.tile([0.01, 0.02, -0.03], (len(gyro), 1))
        return q, seen["bias"]

    monkeypatch.setitem(peers.PEERS, "probe", probe)
    return seen


def test_instantaneous_sampling_feeds_the_mean_of_both_ends(recorder: dict) -> None:
    rec = synthetic_recording()
    rec.gyro[:] = np.random.default_rng(2).normal(size=rec.gyro.shape)
    peers.run_peer("probe", rec, Treatment(0.0, "instantaneous"))
    expected = np.vstack([rec.gyro[:1], 0.5 * (rec.gyro[:-1] + rec.gyro[1:])])
    np.testing.assert_allclose(recorder["gyro"], expected, rtol=0, atol=1e-15)
    peers.run_peer("probe", rec, Treatment(0.0, "interval_mean"))
    np.testing.assert_array_equal(recorder["gyro"], rec.gyro)  # as it is


@pytest.mark.parametrize("sampling", ["instantaneous", "interval_mean"])
def test_a_peer_integrating_what_it_is_fed_turns_as_our_core(recorder: dict,
                                                             sampling: str) -> None:
    """Equal timing, stated as an outcome: a peer that integrates the rates it is fed,
    ``q ⊗ exp(½ r_k Δt_k)``, follows our gyro-only core step for step, with the parabolic
    curvature and the coning term (defaults) included, on an uneven, curving rate."""
    rec = synthetic_recording()
    t = rec.stamps + np.random.default_rng(5).uniform(-5e-4, 5e-4, len(rec))
    rec.stamps[:] = t
    rec.gyro[:] = np.stack([2.0 * np.sin(3.0 * t), 1.5 * np.cos(2.0 * t), np.sin(t)], 1)
    params = EstimatorParameters(use_ekf=False, gyro_latency=0.0, gyro_sampling=sampling)
    assert params.gyro_coning and params.gyro_interpolation == "parabolic"
    peers.run_peer("probe", rec, Treatment.of(params))
    fed = recorder["gyro"]
    ours = estimate_batch(t, rec.gyro, rec.accel, params).quaternions
    peer = quat.integrate_exponential_batch(ours[0], fed[1:], np.diff(t))
    np.testing.assert_allclose(peer, ours[1:], rtol=0, atol=1e-12)


def test_averaging_skips_unusable_samples(recorder: dict) -> None:
    rec = synthetic_recording()
    rec.gyro[:] = np.arange(len(rec))[:, None] * [1.0, 0.0, 0.0]
    rec.accel[10] = np.nan  # sample 10 is not fed: 11 is averaged with 9
    peers.run_peer("probe", rec, Treatment(0.0, "instantaneous"))
    assert recorder["gyro"][10, 0] == pytest.approx(0.5 * (9 + 11))


def test_output_prediction_uses_the_samples_rate_minus_the_peers_bias(recorder: dict) -> None:
    rec = synthetic_recording()
    tau = 0.004
    out = peers.run_peer("probe", rec, Treatment(tau, "instantaneous"))
    q0 = quat.from_euler(0.1, -0.2, 0.3)
    rate = rec.gyro - recorder["bias"]  # ω_k of the sample itself, not the averaged input
    expected = quat.multiply(q0, quat.exp(0.5 * rate * tau))
    np.testing.assert_allclose(out, expected, atol=1e-12)
    untreated = peers.run_peer("probe", rec)
    np.testing.assert_allclose(untreated, np.tile(q0, (len(rec), 1)), atol=1e-15)


@pytest.mark.parametrize("name", ["vqf", "fusion"])
def test_real_peers_predicted_with_their_own_bias_or_none(name: str) -> None:
    pytest.importorskip({"vqf": "vqf", "fusion": "imufusion"}[name])
    rec = synthetic_recording()
    tau = 0.01
    plain = peers.run_peer(name, rec, Treatment(0.0, "interval_mean"))
    predicted = peers.run_peer(name, rec, Treatment(tau, "interval_mean"))
    if name == "vqf":
        import vqf

        bias = vqf.VQF(1 / rec.rate_hz).updateBatch(
            np.ascontiguousarray(rec.gyro), np.ascontiguousarray(rec.accel))["bias"]
        assert np.abs(bias).max() > 0  # it does estimate one
    else:
        bias = np.zeros_like(rec.gyro)
    expected = quat.normalise(quat.multiply(plain, quat.exp(0.5 * (rec.gyro - bias) * tau)))
    np.testing.assert_allclose(predicted, expected, atol=1e-12)


def test_treatment_follows_the_parameters_and_is_described() -> None:
    params = EstimatorParameters().replace(gyro_latency=0.004, gyro_sampling="interval_mean")
    treatment = Treatment.of(params)
    assert (treatment.latency, treatment.sampling) == (0.004, "interval_mean")
    text = treatment.describe(["vqf", "madgwick"])
    assert "gyro_latency = 4 ms" in text and "interval_mean" in text
    assert "vqf's own bias" in text and "b̂ = 0 for madgwick" in text
    with pytest.raises(ValueError):
        Treatment(0.0, "sometimes")


@pytest.mark.slow
def test_param_applies_to_every_filter(tmp_path: Path) -> None:
    """--param gyro_latency / gyro_sampling change the peers' scores too, as they change ours."""
    pytest.importorskip("vqf")
    import h5py

    clip = tmp_path / "clip.hdf5"
    with h5py.File(TRIAL, "r") as src, h5py.File(clip, "w") as dst:
        for name in ("imu_gyr", "imu_acc", "opt_quat", "movement"):
            dst[name] = src[name][8000:20000]
        dst.attrs["sampling_rate"] = src.attrs["sampling_rate"]
    scores = {}
    for label, extra in {"default": [], "latency": ["--param", "gyro_latency=0.0"],
                         "sampling": ["--param", "gyro_sampling=interval_mean"]}.items():
        result = evaluate(clip, "--compare", "vqf", "--json", tmp_path / f"{label}.json", *extra)
        assert result.returncode == 0, result.stderr
        document = json.loads((tmp_path / f"{label}.json").read_text())
        entry = document["trials"]["clip"]
        scores[label] = (entry["inclination_rmse_deg"],
                         entry["peers"]["vqf"]["inclination_rmse_deg"],
                         document["peer_treatment"])
    defaults = EstimatorParameters()
    assert scores["default"][2] == {"gyro_latency": defaults.gyro_latency,
                                    "gyro_sampling": defaults.gyro_sampling}
    assert defaults.gyro_latency > 0 and defaults.gyro_sampling == "instantaneous"
    assert scores["latency"][2]["gyro_latency"] == 0.0
    assert scores["sampling"][2]["gyro_sampling"] == "interval_mean"
    for label in ("latency", "sampling"):
        assert scores[label][0] != pytest.approx(scores["default"][0], abs=1e-6)  # ours
        assert scores[label][1] != pytest.approx(scores["default"][1], abs=1e-6)  # vqf


# --- 9D: VQF gets the magnetometer (fusion / madgwick stay 6D) -------------------------------

FIELD = np.array([0.0, 20e-6, -40e-6])  # T, ENU world: north along y, dipping down


def with_magnetometer(every: int = 1, offset_ns: int = 0, heading: float = 1.0):
    """The synthetic tumbling recording turned by ``heading`` (rad) about the vertical, with a
    magnetometer reading R(q)ᵀ FIELD: with the IMU (``every = 1``) or every ``every``-th
    sample at its own stamps, ``offset_ns`` after the IMU's."""
    import dataclasses

    rec = synthetic_recording()
    turn = np.tile(quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), heading), (len(rec), 1))
    reference = quat.multiply(turn, rec.reference)  # accel and gyro are unchanged by it
    mag = quat.rotate(quat.conjugate(reference), FIELD)
    if every == 1:
        return dataclasses.replace(rec, reference=reference, mag=mag)
    ns = np.round(rec.stamps * 1e9).astype(np.int64)[::every] + offset_ns
    return dataclasses.replace(rec, reference=reference, mag=mag[::every], mag_stamps_ns=ns)


@pytest.mark.parametrize("every", [1, 4])
def test_vqf_9d_gets_the_magnetometer(every: int) -> None:
    pytest.importorskip("vqf")
    from attitude_estimator.evaluation import metrics

    rec = with_magnetometer(every, offset_ns=1_000_000 if every > 1 else 0)
    six = peers.run_peer("vqf", rec, Treatment())
    nine = peers.run_peer("vqf", rec, Treatment(), use_mag=True)
    mask = rec.stamps > 3.0
    heading_six = np.degrees(metrics.rms(metrics.heading_error(six, rec.reference), mask))
    heading_nine = np.degrees(metrics.rms(metrics.heading_error(nine, rec.reference), mask))
    assert heading_nine < 1.0 < 20.0 < heading_six  # 6D keeps its arbitrary heading zero
    np.testing.assert_allclose(metrics.inclination_error(nine, rec.reference)[mask],
                               metrics.inclination_error(six, rec.reference)[mask], atol=1e-9)
    assert peers.runs_9d("vqf", rec, True) and not peers.runs_9d("fusion", rec, True)
    np.testing.assert_array_equal(peers.run_peer("vqf", rec, Treatment(), use_mag=False), six)


def test_vqf_9d_batch_is_the_per_sample_update_and_getquat9d() -> None:
    """The zero rows of magnetometer_rows are what VQF's update(gyr, acc) does: the batch call
    equals update(gyr, acc[, mag]) + getQuat9D() sample by sample."""
    vqf = pytest.importorskip("vqf")
    rec = with_magnetometer(every=4, offset_ns=1_000_000)
    rows = peers.magnetometer_rows(rec.stamps, peers.mag_seconds(rec), rec.mag * 1e6)
    assert np.count_nonzero(np.any(rows != 0.0, axis=1)) == len(rec.mag)
    period = 1.0 / rec.rate_hz
    filt = vqf.VQF(period, -1.0, 4 * period)
    expected = np.empty((len(rec), 4))
    for k in range(len(rec)):
        gyr, acc = np.ascontiguousarray(rec.gyro[k]), np.ascontiguousarray(rec.accel[k])
        if np.any(rows[k] != 0.0):
            filt.update(gyr, acc, np.ascontiguousarray(rows[k]))
        else:
            filt.update(gyr, acc)
        expected[k] = filt.getQuat9D()
    np.testing.assert_array_equal(peers.run_peer("vqf", rec, Treatment(), use_mag=True),
                                  expected)


def test_magnetometer_rows_first_imu_sample_at_or_after_the_stamp() -> None:
    t = np.array([0.0, 0.01, 0.02, 0.03, 0.04])
    mag_t = np.array([-0.5, 0.02, 0.031, 0.032, 0.035, np.nan, 0.041])
    mag = np.arange(21, dtype=float).reshape(7, 3) + 1.0
    mag[4] = np.nan  # a non-finite field is dropped, not fed
    rows = peers.magnetometer_rows(t, mag_t, mag)
    np.testing.assert_array_equal(rows[0], mag[0])  # before the first sample: at the first
    np.testing.assert_array_equal(rows[2], mag[1])  # equal stamp: that very sample
    np.testing.assert_array_equal(rows[4], mag[3])  # 0.031 and 0.032 → 0.04: the latest
    np.testing.assert_array_equal(rows[[1, 3]], np.zeros((2, 3)))  # 0.041: after the last
    from attitude_estimator.core.batch import interleave

    fed = interleave(t.tolist(), [0.005, 0.021, 0.039])  # interleave puts them before ...
    assert fed == [0, 1, 1, 2, 3]  # ... samples 1, 3, 4: the ones magnetometer_rows uses
    rows = peers.magnetometer_rows(t, np.array([0.005, 0.021, 0.039]), np.ones((3, 3)))
    assert np.flatnonzero(rows[:, 0]).tolist() == [1, 3, 4]


def test_treatment_applies_our_magnetometer_calibration(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    seen: dict = {}

    def probe(gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray, period: float,
              mag_period: float) -> peers.PeerOutput:
        seen.update(mag=mag.copy(), mag_period=mag_period)
        return np.tile(quat.IDENTITY, (len(gyro), 1)), None

    monkeypatch.setitem(peers.MAG_PEERS, "vqf", probe)
    rec = with_magnetometer(every=4)
    rec.accel[8] = np.nan  # sample 8 is not fed: its magnetometer sample goes to sample 9
    params = EstimatorParameters().replace(mag_bias_x=1e-6, declination=0.3, yaw_offset=0.1)
    out = peers.run_peer("vqf", rec, Treatment.of(params), use_mag=True)
    expected = (rec.mag - [1e-6, 0.0, 0.0]) * 1e6  # minus the hard-iron offset, in µT
    np.testing.assert_allclose(seen["mag"][8], expected[2])  # fed row 8 = IMU sample 9
    np.testing.assert_allclose(seen["mag"][4], expected[1])
    assert seen["mag_period"] == pytest.approx(4 / rec.rate_hz)
    turn = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.1 - 0.3)  # y → true north, ψ₀
    np.testing.assert_allclose(out[20], turn, atol=1e-15)
    text = Treatment.of(params).describe(["vqf", "fusion"], mag=True)
    assert "vqf 9D" in text and "at or after its stamp" in text and "fusion 6D" in text
    assert "9D" not in Treatment.of(params).describe(["vqf"])


@pytest.mark.parametrize("frame", ["enu", "ned"])
def test_yaw_offset_turns_a_9d_peer_as_it_turns_ours(monkeypatch: pytest.MonkeyPatch,
                                                     frame: str) -> None:
    """At level rest our heading starts at 0; a 9D peer at heading 0 at rest (sample 20;
    magnetic north = true north, D = 0) must be scored with the same yaw_offset turn, in
    either world frame."""
    from attitude_estimator.core.batch import estimate_batch
    from attitude_estimator.evaluation.trial import to_enu

    monkeypatch.setitem(peers.MAG_PEERS, "vqf", lambda gyro, *_: (
        np.tile(quat.IDENTITY, (len(gyro), 1)), None))
    params = EstimatorParameters().replace(yaw_offset=0.4, world_frame=frame)
    n = 400
    ours = to_enu(estimate_batch(np.arange(n) / 200.0, np.zeros((n, 3)),
                                 np.tile([0.0, 0.0, 9.81], (n, 1)), params).quaternions,
                  frame)[-1]
    peer = peers.run_peer("vqf", with_magnetometer(), Treatment.of(params), use_mag=True)[20]
    assert abs(float(np.dot(ours, peer))) == pytest.approx(1.0, abs=1e-9)
    assert abs(ours[0]) < 0.999  # turned: not the identity

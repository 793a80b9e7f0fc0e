"""Fair comparisons (evaluation.peers.Treatment): every peer gets our output prediction τ and
our sample-timing convention, and evaluate's --param applies to every filter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_evaluate import ROS_FREE, synthetic_recording

from attitude_estimator.core import quaternion as quat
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


def test_param_applies_to_every_filter(tmp_path: Path) -> None:
    """--param gyro_latency / gyro_sampling change the peers' scores too, as they change ours."""
    pytest.importorskip("vqf")
    import h5py
    from test_evaluate import TRIAL

    clip = tmp_path / "clip.hdf5"
    with h5py.File(TRIAL, "r") as src, h5py.File(clip, "w") as dst:
        for name in ("imu_gyr", "imu_acc", "opt_quat", "movement"):
            dst[name] = src[name][8000:20000]
        dst.attrs["sampling_rate"] = src.attrs["sampling_rate"]
    scores = {}
    for label, extra in {"default": [], "latency": ["--param", "gyro_latency=0.0"],
                         "sampling": ["--param", "gyro_sampling=interval_mean"]}.items():
        result = subprocess.run([sys.executable, "-c", ROS_FREE, str(clip), "--compare", "vqf",
                                 "--json", str(tmp_path / f"{label}.json"), *extra],
                                cwd=REPO, capture_output=True, text=True, timeout=600)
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

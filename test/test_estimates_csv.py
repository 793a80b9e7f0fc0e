"""data.estimates_csv: the two writers' exact text, reading both back, errors; and the offline
bag summary (evaluation.bag_summary) that reads it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from attitude_estimator.core.batch import estimate_batch
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.bags import load_bag
from attitude_estimator.data.estimates_csv import (
    EstimatesCsvError,
    EstimatesWriter,
    read_estimates,
    write_estimates,
)
from attitude_estimator.data.recording import LoadError
from attitude_estimator.data.ros_convention import nanoseconds_to_stamp
from attitude_estimator.evaluation import trial
from attitude_estimator.evaluation.bag_summary import summarise

BAGS = Path(__file__).resolve().parents[1] / "bags"


def test_evaluate_writer_text(tmp_path: Path) -> None:
    path = write_estimates(tmp_path / "e.csv", np.array([0.0, 0.0035, 12.5]),
                           np.array([[np.nan] * 4, [1.0, 0.0, 0.0, 0.0],
                                     [0.5, -0.5, 0.5, 1 / 3]]))
    assert path.read_text() == (
        "t,qw,qx,qy,qz\n"
        "0.000000000,nan,nan,nan,nan\n"
        "0.003500000,1.0000000000,0.0000000000,0.0000000000,0.0000000000\n"
        "12.500000000,0.5000000000,-0.5000000000,0.5000000000,0.3333333333\n")
    ns, q = read_estimates(path)
    assert ns.tolist() == [0, 3_500_000, 12_500_000_000]
    assert np.isnan(q[0]).all() and q[2, 3] == 0.3333333333


def test_capture_writer_is_exact(tmp_path: Path) -> None:
    q = (0.1 + 0.2, -1e-300, 2.0 / 3.0, np.nextafter(1.0, 0.0))
    with EstimatesWriter(tmp_path / "c.csv") as writer:
        writer.write(3, 7, q)
        writer.write(1_700_000_000, 999_999_999, (1.0, 0.0, 0.0, 0.0))
    text = (tmp_path / "c.csv").read_bytes()
    assert text.startswith(b"t,qw,qx,qy,qz\r\n3.000000007,0.30000000000000004,-1e-300,")
    ns, read_q = read_estimates(tmp_path / "c.csv")
    assert ns.tolist() == [3_000_000_007, 1_700_000_000_999_999_999]
    assert tuple(read_q[0]) == q  # every bit round-trips


@pytest.mark.parametrize(("content", "words"), [
    ("a,b\n1,2\n", "not an estimates CSV"),
    ("", "not an estimates CSV"),
    ("t,qw,qx,qy,qz\n1.5,1,0,0\n", "malformed row"),
    ("t,qw,qx,qy,qz\n1.5,1,0,0,x\n", "malformed row"),
    ("t,qw,qx,qy,qz\n-1.5,1,0,0,0\n", "malformed row"),
    ("t,qw,qx,qy,qz\n1.5e3,1,0,0,0\n", "malformed row"),
])
def test_bad_files_are_one_line_errors(tmp_path: Path, content: str, words: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(EstimatesCsvError, match=words) as info:
        read_estimates(path)
    assert str(path) in str(info.value) and isinstance(info.value, LoadError)
    with pytest.raises(EstimatesCsvError, match="cannot read"):
        read_estimates(tmp_path / "missing.csv")


def _capture_like(path: Path, stamps_ns: np.ndarray, q: np.ndarray) -> None:
    with EstimatesWriter(path) as writer:
        for t, row in zip(stamps_ns, q, strict=True):
            writer.write(*nanoseconds_to_stamp(t), tuple(row))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["px4_sample_log_small", "broad_09_breaks_clip"])
def test_summary_of_exact_estimates_scores_like_evaluate(tmp_path: Path, name: str) -> None:
    rec = load_bag(BAGS / name)
    batch = estimate_batch(rec.stamps, rec.gyro, rec.accel, EstimatorParameters())
    _capture_like(tmp_path / "a.csv", rec.stamps_ns, batch.quaternions)
    text = summarise(tmp_path / "a.csv", BAGS / name, plot=tmp_path / "p.png")
    expected = trial.evaluate_recording(rec, EstimatorParameters(), [], "auto").scores
    assert "100.0 % covered" in text
    assert f"{expected.inclination_rmse_deg:.3f} deg ({expected.scored_samples} samples)" in text
    assert ("PX4 EKF2" in text) == (rec.kind == "px4")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_summary_matches_rows_by_exact_stamp(tmp_path: Path) -> None:
    rec = load_bag(BAGS / "px4_sample_log_small")
    level = np.tile([1.0, 0.0, 0.0, 0.0], (len(rec), 1))
    keep = np.arange(len(rec)) % 4 == 0
    shifted = rec.stamps_ns.copy()
    shifted[1::8] += 1  # 1 ns off: must not match
    _capture_like(tmp_path / "a.csv", shifted[keep | (np.arange(len(rec)) % 8 == 1)],
                  level[keep | (np.arange(len(rec)) % 8 == 1)])
    text = summarise(tmp_path / "a.csv", BAGS / "px4_sample_log_small")
    assert f"({100.0 * keep.mean():.1f} % covered)" in text

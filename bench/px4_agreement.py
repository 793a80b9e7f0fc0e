"""Why a filter agrees more or less with PX4's onboard attitude on a (nearly) still log.

PX4's ``vehicle_attitude`` (EKF2) is an estimate from the same IMU, not truth. On a log where
the vehicle stands still, the physics is known without it: the attitude does not change (the
gyro, minus its own mean, integrates to a few hundredths of a degree) and the tilt is the
direction of the mean specific force (EKF2's own horizontal accelerometer-bias estimate is
~0 on the logs here). This script prints, for one ``.ulg``:

* per time window: roll and pitch of the accelerometer (window mean), of EKF2, of ours and
  of VQF (as ``evaluate --compare vqf`` runs them: same inputs, start, lag policy,
  prediction), the gyro-integrated rotation (bias = the log's mean rate: stillness check);
* the scores (inclination RMSE and roll/pitch RMS difference to EKF2, deg) of ours, VQF,
  VQF told the rest-mean gyro bias from the first sample, and two physical oracles: the
  constant mean-accelerometer tilt, and that tilt carried by the gyro minus its mean rate.

If the oracles score like ours and VQF scores better only while its gyro bias is
unlearnt, the difference is EKF2's (agreement, not accuracy). The oracles are only
meaningful when the stillness check shows no rotation.

Usage (repository root)::

    PYTHONPATH=. .venv/bin/python bench/px4_agreement.py ../shared/datasets/px4/sample_log_small.ulg
"""

from __future__ import annotations

import argparse

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.core.scalar import tilt_quaternion
from attitude_estimator.data.loaders import load_file
from attitude_estimator.evaluation import metrics
from attitude_estimator.evaluation.peers import Treatment, sample_period
from attitude_estimator.evaluation.trial import AUTO, Settings, evaluate_recording, prepare


def tilt_of(vector: np.ndarray) -> np.ndarray:
    """The estimator's own alignment (:func:`~attitude_estimator.core.scalar.tilt_quaternion`):
    sensor → z-up world, yaw 0, turning the specific force ``vector`` onto +z."""
    return np.array(tilt_quaternion(*vector.tolist()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="example: PYTHONPATH=. .venv/bin/python "
                                            "bench/px4_agreement.py log.ulg --window 0.5")
    parser.add_argument("log", help="a PX4 .ulg (or any recording with an estimate reference)")
    parser.add_argument("--window", type=float, default=0.5, help="table window, s")
    args = parser.parse_args()

    import vqf

    parameters = EstimatorParameters(use_mag=False, gyro_sampling="interval_mean")
    settings = Settings(parameters=parameters, peers=("vqf",))
    result = evaluate_recording(prepare(load_file(args.log), settings), parameters,
                                settings.peers, AUTO)
    rec = result.recording
    t = rec.stamps - rec.stamps[0]
    gyro, accel = np.asarray(rec.gyro), np.asarray(rec.accel)
    bias = gyro.mean(axis=0)
    treatment = Treatment.of(parameters)

    filt = vqf.VQF(sample_period(rec))
    filt.setBiasEstimate(bias, 0.01)
    out = filt.updateBatch(np.ascontiguousarray(gyro), np.ascontiguousarray(accel))
    vqf_known = treatment.predict(np.asarray(out["quat6D"]), gyro, np.asarray(out["bias"]))
    still = tilt_of(accel.mean(axis=0))
    carried = quat.integrate_exponential_batch(still, (gyro - bias)[1:], np.diff(rec.stamps))
    candidates = {
        "ours": result.estimate_enu,
        "vqf": result.peer_estimates["vqf"],
        "vqf, bias known from the start": vqf_known,
        "oracle: constant accelerometer tilt": np.tile(still, (len(t), 1)),
        "oracle: that tilt carried by gyro - mean": np.vstack([still, carried]),
    }

    def euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ok = np.all(np.isfinite(q), axis=1)
        roll, pitch = np.full(len(q), np.nan), np.full(len(q), np.nan)
        r, p, _ = quat.to_euler(q[ok])
        roll[ok], pitch[ok] = np.degrees(r), np.degrees(p)
        return roll, pitch

    ref_r, ref_p = euler(rec.reference)
    ours_r, ours_p = euler(result.estimate_enu)
    vqf_r, vqf_p = euler(result.peer_estimates["vqf"])
    carried_r, carried_p = euler(candidates["oracle: that tilt carried by gyro - mean"])
    print(f"{rec.name}: {len(t)} samples, {t[-1]:.1f} s; mean gyro (deg/s) "
          f"{np.round(np.degrees(bias), 3)}; lag removed {result.lag_removed * 1e3:.2f} ms")
    print("window |  roll: acc   EKF2   ours    vqf | pitch: acc   EKF2   ours    vqf "
          "| gyro-carried Δroll Δpitch")
    for lo in np.arange(0.0, t[-1], args.window):
        m = (t >= lo) & (t < lo + args.window)
        if not m.any():
            continue
        acc_r, acc_p = euler(tilt_of(accel[m].mean(axis=0))[None])
        print(f"{lo:5.2f}  | {acc_r[0]:10.3f} {np.nanmean(ref_r[m]):6.3f} "
              f"{np.nanmean(ours_r[m]):6.3f} {np.nanmean(vqf_r[m]):6.3f} | {acc_p[0]:10.3f} "
              f"{np.nanmean(ref_p[m]):6.3f} {np.nanmean(ours_p[m]):6.3f} "
              f"{np.nanmean(vqf_p[m]):6.3f} | {np.nanmean(carried_r[m]) - carried_r[0]:18.3f} "
              f"{np.nanmean(carried_p[m]) - carried_p[0]:6.3f}")
    print("\nagreement with EKF2 (deg)                  incl RMSE  roll/pitch RMS  incl t≥2 s")
    late = t >= 2.0
    for name, q in candidates.items():
        score = metrics.evaluate_trial(q, rec)
        late_rmse = np.degrees(metrics.rms(metrics.inclination_error(q, rec.reference), late))
        print(f"{name:42s} {score.inclination_rmse_deg:9.3f} {score.roll_pitch_rms_deg:15.3f} "
              f"{late_rmse:11.3f}")


if __name__ == "__main__":
    main()

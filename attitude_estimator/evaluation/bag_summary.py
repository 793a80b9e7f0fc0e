"""Summarise captured estimates against the bag they were produced from, ROS-free.

``python -m attitude_estimator.ros.capture OUTPUT.csv --summarise BAG [--plot PNG]`` calls
:func:`summarise`: the estimates CSV (:mod:`attitude_estimator.data.estimates_csv`, e.g. the
live ``/attitude`` captured while the bag was replayed into the node) is matched to the bag's
IMU samples by exact stamp (ns); the text gives the coverage, roll / pitch / yaw over time
(degrees) beside the reference's roll / pitch, and the accuracy against the reference
(:func:`attitude_estimator.evaluation.metrics.evaluate_trial`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.bags import load_bag
from attitude_estimator.data.estimates_csv import read_estimates
from attitude_estimator.data.reference import match_exact
from attitude_estimator.evaluation import metrics

TABLE_ROWS = 12  # rows of the roll / pitch / yaw table, evenly spread over the bag


def summarise(csv_path: str | Path, bag: str | Path, rows: int = TABLE_ROWS,
              plot: str | Path | None = None) -> str:
    """Text summary of an estimates CSV against ``bag``; with ``plot`` also a roll / pitch PNG
    (:func:`attitude_estimator.evaluation.plots.plot_roll_pitch`).

    Raises:
        attitude_estimator.data.recording.LoadError: unreadable CSV or bag.
    """
    recording = load_bag(bag)
    ns, q = read_estimates(csv_path)
    estimate = match_exact(recording.stamps_ns, ns, q)
    have = np.all(np.isfinite(estimate), axis=1)
    lines = [f"{len(ns)} estimates for {len(recording)} IMU samples of {recording.name} "
             f"({100.0 * have.mean():.1f} % covered)"]
    header = f"{'t [s]':>9} {'roll':>8} {'pitch':>8} {'yaw':>8}"
    if recording.reference is not None:
        header += f" | {'ref roll':>8} {'ref pitch':>9}"
    lines += [header + "   (degrees)"]
    t0 = recording.stamps[0]
    for i in np.linspace(0, len(recording) - 1, rows).astype(int):
        if not have[i]:
            continue
        r, p, y = np.degrees(quat.to_euler(estimate[i]))
        line = f"{recording.stamps[i] - t0:9.2f} {r:8.2f} {p:8.2f} {y:8.2f}"
        if recording.reference is not None and np.all(np.isfinite(recording.reference[i])):
            rr, rp, _ = np.degrees(quat.to_euler(recording.reference[i]))
            line += f" | {rr:8.2f} {rp:9.2f}"
        lines.append(line)
    if recording.reference is None:
        lines.append("bag has no reference attitude: no accuracy")
    else:
        scores = metrics.evaluate_trial(estimate, recording)
        what = "motion phases" if recording.movement is not None else "all samples"
        lines.append(f"inclination RMSE vs {recording.kind} reference over {what}: "
                     f"{scores.inclination_rmse_deg:.3f} deg ({scores.scored_samples} samples)")
        if scores.roll_rms_deg is not None:
            lines.append(f"roll / pitch RMS difference to PX4 EKF2: {scores.roll_rms_deg:.3f} / "
                         f"{scores.pitch_rms_deg:.3f} deg")
    if plot is not None:
        from attitude_estimator.evaluation.plots import plot_roll_pitch

        lines.append(f"plot: {plot_roll_pitch(plot, recording, estimate)}")
    return "\n".join(lines)

"""Summarise captured estimates against the bag they were produced from, ROS-free.

``python -m attitude_estimator.ros.capture OUTPUT.csv --summarise BAG [--plot PNG]
[--imu-topic T] [--reference-topic T] [--mag-topic T]`` calls :func:`summarise`: the
estimates CSV (:mod:`attitude_estimator.data.estimates_csv`, e.g. the live ``/attitude``
captured while the bag was replayed into the node) is matched to the bag's IMU samples by
exact stamp (ns); the text gives the coverage, roll / pitch / yaw over time (degrees) beside
the reference's roll / pitch, and the accuracy against the reference
(:func:`attitude_estimator.evaluation.metrics.evaluate_trial`). As in ``evaluate``, the
reference's lag behind the gyro is measured and removed where the reference is an estimate
(:mod:`.trial`, with the default ``gyro_sampling``). Estimates none of whose stamps is an IMU
stamp of the bag (captured from another bag) are an error, not "0 % covered".

Heading: when the bag has a magnetometer (``--mag-topic``, else ``/imu/mag`` or its only
``MagneticField`` topic) the estimate is taken to have used it (the node's default
``use_mag``, and replay plays every topic; ``mag_used=False`` says otherwise), so the text adds
the reference's yaw beside ours and BROAD's heading and total RMSE (:mod:`.metrics`), and the
plot the heading error over time and yaw. Without a magnetometer the heading is the 6D one,
which starts at 0 and drifts: no heading accuracy is given.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.bags import load_bag
from attitude_estimator.data.estimates_csv import read_estimates
from attitude_estimator.data.loaders import DEFAULT_OPTIONS, LoadOptions
from attitude_estimator.data.recording import LoadError
from attitude_estimator.data.reference import match_exact, shift_reference
from attitude_estimator.evaluation import metrics
from attitude_estimator.evaluation.lag import measure_lag
from attitude_estimator.evaluation.trial import AUTO, lag_to_remove

TABLE_ROWS = 12  # rows of the roll / pitch / yaw table, evenly spread over the bag


class SummaryError(LoadError):
    """The estimates do not belong to the bag, or the plot cannot be written; one line."""


def _check_plot(plot: str | Path | None) -> None:
    """Refuse a plot file whose folder does not exist (nothing is created silently)."""
    if plot is not None and not Path(plot).resolve().parent.is_dir():
        raise SummaryError(f"--plot {plot}: no such folder {Path(plot).parent} "
                           "(create it first)")


def summarise(csv_path: str | Path, bag: str | Path, rows: int = TABLE_ROWS,
              plot: str | Path | None = None, options: LoadOptions = DEFAULT_OPTIONS,
              mag_used: bool | None = None) -> str:
    """Text summary of an estimates CSV against ``bag`` (topics from ``options``); with
    ``plot`` also a PNG of the error over time and roll / pitch
    (:func:`attitude_estimator.evaluation.plots.plot_capture`). ``mag_used``: whether the
    estimate used a magnetometer (``None``: if the bag has one; module doc).

    Raises:
        attitude_estimator.data.recording.LoadError: unreadable CSV or bag, no estimate
            stamped like an IMU sample of the bag (:class:`SummaryError`), a plot folder
            that does not exist.
    """
    _check_plot(plot)
    recording = load_bag(bag, options.imu_topic, options.reference_topic, options.mag_topic,
                         options.progress)
    ns, q = read_estimates(csv_path)
    estimate = match_exact(recording.stamps_ns, ns, q)
    have = np.all(np.isfinite(estimate), axis=1)
    if len(ns) and not have.any():
        span = f"{recording.stamps[0]:.3f} … {recording.stamps[-1]:.3f} s"
        raise SummaryError(
            f"{csv_path}: none of its {len(ns)} estimates is stamped like an IMU sample of "
            f"{bag} ({span}, estimates {ns[0] * 1e-9:.3f} … {ns[-1] * 1e-9:.3f} s): captured "
            "from another bag or topic?")
    lines = [f"{len(ns)} estimates for {len(recording)} IMU samples of {recording.name} "
             f"({100.0 * have.mean():.1f} % covered)"]
    lines += [f"warning: {line}" for line in recording.warnings]
    if recording.reference is not None:
        lag = measure_lag(recording, EstimatorParameters().gyro_sampling)
        removed = lag_to_remove(recording, lag, AUTO)
        if removed:
            recording = shift_reference(recording, removed)
            lines.append(f"reference {recording.reference_name} lags the gyro by "
                         f"{removed * 1e3:.2f} ms: removed, as evaluate does")
    heading = recording.mag is not None if mag_used is None else mag_used
    if heading:
        lines.append(f"magnetometer in the bag ({len(recording.mag)} samples): yaw is the "
                     "absolute (9D) heading, ENU (0 = x east, 90° = y north)")
    header = f"{'t [s]':>9} {'roll':>8} {'pitch':>8} {'yaw':>8}"
    if recording.reference is not None:
        header += f" | {'ref roll':>8} {'ref pitch':>9}"
        if heading:
            header += f" {'ref yaw':>8}"
    lines += [header + "   (degrees)"]
    t0 = recording.stamps[0]
    for i in np.linspace(0, len(recording) - 1, rows).astype(int):
        if not have[i]:
            continue
        r, p, y = np.degrees(quat.to_euler(estimate[i]))
        line = f"{recording.stamps[i] - t0:9.2f} {r:8.2f} {p:8.2f} {y:8.2f}"
        if recording.reference is not None and np.all(np.isfinite(recording.reference[i])):
            rr, rp, ry = np.degrees(quat.to_euler(recording.reference[i]))
            line += f" | {rr:8.2f} {rp:9.2f}" + (f" {ry:8.2f}" if heading else "")
        lines.append(line)
    if recording.reference is None:
        lines.append("bag has no reference attitude: no accuracy")
    else:
        scores = metrics.evaluate_trial(estimate, recording, heading)
        what = "motion phases" if recording.movement is not None else "all samples"
        lines.append(f"inclination RMSE vs {recording.kind} reference over {what}: "
                     f"{scores.inclination_rmse_deg:.3f} deg ({scores.scored_samples} samples)")
        if heading:
            lines.append(f"heading RMSE (9D, BROAD's definition) vs {recording.kind} reference "
                         f"over {what}: {scores.heading_rmse_deg:.3f} deg; total RMSE "
                         f"{scores.total_rmse_deg:.3f} deg")
        if scores.roll_rms_deg is not None:
            lines.append(f"roll / pitch RMS difference to {_reference_label(recording.kind)}: "
                         f"{scores.roll_rms_deg:.3f} / {scores.pitch_rms_deg:.3f} deg")
    if plot is not None:
        from attitude_estimator.evaluation.plots import plot_capture

        try:
            written = plot_capture(plot, recording, estimate,
                                   reference_label=_reference_label(recording.kind),
                                   heading=heading)
        except OSError as error:
            raise SummaryError(f"--plot {plot}: cannot write ({error.strerror})") from None
        lines.append(f"plot: {written}")
    return "\n".join(lines)


def _reference_label(kind: str) -> str:
    from attitude_estimator.evaluation.report import REFERENCE_LABELS

    return REFERENCE_LABELS.get(kind, "reference")

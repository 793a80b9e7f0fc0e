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
from attitude_estimator.data.recording import LoadError, Recording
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
    count, estimate = _estimates_on_bag(csv_path, bag, recording)
    have = np.all(np.isfinite(estimate), axis=1)
    lines = [f"{count} estimates for {len(recording)} IMU samples of {recording.name} "
             f"({100.0 * have.mean():.1f} % covered)"]
    lines += [f"warning: {line}" for line in recording.warnings]
    recording, lag_lines = _without_reference_lag(recording)
    lines += lag_lines
    heading = recording.mag is not None if mag_used is None else mag_used
    if heading:
        lines.append(f"magnetometer in the bag ({len(recording.mag)} samples): yaw is the "
                     "absolute (9D) heading, ENU (0 = x east, 90° = y north)")
    lines += _attitude_table(recording, estimate, rows, heading)
    lines += _accuracy(recording, estimate, heading)
    if plot is not None:
        lines.append(f"plot: {_plot(plot, recording, estimate, heading)}")
    return "\n".join(lines)


def _estimates_on_bag(csv_path: str | Path, bag: str | Path, recording: Recording
                      ) -> tuple[int, np.ndarray]:
    """(estimates in the CSV, (N, 4) of them at the recording's IMU stamps: matched by exact
    stamp, ns; NaN rows where none). Raises :class:`SummaryError`: the CSV has estimates
    but none is stamped like an IMU sample (captured from another bag or topic)."""
    ns, q = read_estimates(csv_path)
    estimate = match_exact(recording.stamps_ns, ns, q)
    if len(ns) and not np.all(np.isfinite(estimate), axis=1).any():
        span = f"{recording.stamps[0]:.3f} … {recording.stamps[-1]:.3f} s"
        raise SummaryError(
            f"{csv_path}: none of its {len(ns)} estimates is stamped like an IMU sample of "
            f"{bag} ({span}, estimates {ns[0] * 1e-9:.3f} … {ns[-1] * 1e-9:.3f} s): captured "
            "from another bag or topic?")
    return len(ns), estimate


def _without_reference_lag(recording: Recording) -> tuple[Recording, list[str]]:
    """``recording`` with its reference's lag behind the gyro removed as ``evaluate`` does
    (estimate references only, :func:`.trial.lag_to_remove` with the default
    ``gyro_sampling``), and the line that says so (none when nothing was removed)."""
    if recording.reference is None:
        return recording, []
    lag = measure_lag(recording, EstimatorParameters().gyro_sampling)
    removed = lag_to_remove(recording, lag, AUTO)
    if not removed:
        return recording, []
    recording = shift_reference(recording, removed)
    return recording, [f"reference {recording.reference_name} lags the gyro by "
                       f"{removed * 1e3:.2f} ms: removed, as evaluate does"]


def _attitude_table(recording: Recording, estimate: np.ndarray, rows: int, heading: bool
                    ) -> list[str]:
    """Roll / pitch / yaw (ZYX Euler, degrees) of the estimate at ``rows`` IMU samples evenly
    spread over the bag (those with an estimate), time in s since the first, beside the
    reference's roll / pitch (and yaw with ``heading``) where it has one there."""
    has_reference = recording.reference is not None
    header = f"{'t [s]':>9} {'roll':>8} {'pitch':>8} {'yaw':>8}"
    if has_reference:
        header += f" | {'ref roll':>8} {'ref pitch':>9}" + (f" {'ref yaw':>8}" if heading else "")
    lines = [header + "   (degrees)"]
    have = np.all(np.isfinite(estimate), axis=1)
    t0 = recording.stamps[0]
    for i in np.linspace(0, len(recording) - 1, rows).astype(int):
        if not have[i]:
            continue
        r, p, y = np.degrees(quat.to_euler(estimate[i]))
        line = f"{recording.stamps[i] - t0:9.2f} {r:8.2f} {p:8.2f} {y:8.2f}"
        if has_reference and np.all(np.isfinite(recording.reference[i])):
            rr, rp, ry = np.degrees(quat.to_euler(recording.reference[i]))
            line += f" | {rr:8.2f} {rp:9.2f}" + (f" {ry:8.2f}" if heading else "")
        lines.append(line)
    return lines


def _accuracy(recording: Recording, estimate: np.ndarray, heading: bool) -> list[str]:
    """The estimate's scores against the reference (:func:`.metrics.evaluate_trial`, degrees):
    inclination RMSE, with ``heading`` BROAD's heading and total RMSE, for an estimate
    reference the RMS roll / pitch difference; one line without a reference."""
    if recording.reference is None:
        return ["bag has no reference attitude: no accuracy"]
    scores = metrics.evaluate_trial(estimate, recording, heading)
    what = "motion phases" if recording.movement is not None else "all samples"
    lines = [f"inclination RMSE vs {recording.kind} reference over {what}: "
             f"{scores.inclination_rmse_deg:.3f} deg ({scores.scored_samples} samples)"]
    if heading:
        lines.append(f"heading RMSE (9D, BROAD's definition) vs {recording.kind} reference "
                     f"over {what}: {scores.heading_rmse_deg:.3f} deg; total RMSE "
                     f"{scores.total_rmse_deg:.3f} deg")
    if scores.roll_rms_deg is not None:
        lines.append(f"roll / pitch RMS difference to {_reference_label(recording.kind)}: "
                     f"{scores.roll_rms_deg:.3f} / {scores.pitch_rms_deg:.3f} deg")
    return lines


def _plot(plot: str | Path, recording: Recording, estimate: np.ndarray, heading: bool
          ) -> Path:
    """Write the figure of :func:`attitude_estimator.evaluation.plots.plot_capture`; returns
    its path. Raises :class:`SummaryError`: it cannot be written."""
    from attitude_estimator.evaluation.plots import plot_capture

    try:
        return plot_capture(plot, recording, estimate,
                            reference_label=_reference_label(recording.kind), heading=heading)
    except OSError as error:
        raise SummaryError(f"--plot {plot}: cannot write ({error.strerror})") from None


def _reference_label(kind: str) -> str:
    from attitude_estimator.evaluation.report import REFERENCE_LABELS

    return REFERENCE_LABELS.get(kind, "reference")

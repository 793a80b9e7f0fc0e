"""Figures of an evaluation, written as PNG with matplotlib's Agg backend (no display needed).

* :func:`plot_trial_errors`: one trial's inclination error over time (degrees, log scale, so a
  0.3° and a 30° filter are both readable; drawn as a 0.5 s moving RMS so several estimators
  stay distinguishable), one line per estimator with its RMSE in the legend, motion phases
  (the scored ``movement`` samples) shaded; for a 9D trial (magnetometer used) BROAD's heading
  error below it, the same way.
* :func:`plot_summary`: RMSE per trial and the mean over trials, one bar per estimator.
* :func:`plot_capture`: one estimate against its bag (``capture --summarise --plot``, the
  demo): the inclination error over time with the motion phases shaded, with a magnetometer
  used also the heading error, then roll and pitch (and yaw) of the estimate and the
  reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording
from attitude_estimator.evaluation import metrics

ERROR_FLOOR_DEG = 1e-2  # errors below this are drawn at this value on the log axis
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _pyplot() -> object:
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _readable_log_axis(axis: object) -> None:
    """Ticks at 1, 2, 5 × 10^k labelled as plain numbers (0.05, 0.1, 2, ...)."""
    from matplotlib import ticker

    axis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(ticker.FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_formatter(ticker.NullFormatter())


def motion_phases(movement: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[start, stop)`` of the runs of True in a bool array."""
    padded = np.concatenate([[False], np.asarray(movement, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def moving_rms(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving RMS over ``window`` samples, ignoring NaN; NaN where fewer than half the
    window's samples are finite. Vectorised with cumulative sums."""
    values = np.asarray(values, dtype=np.float64)
    window = max(int(window), 1)
    finite = np.isfinite(values)
    sums = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0) ** 2)])
    counts = np.concatenate([[0], np.cumsum(finite)])
    start = np.arange(len(values)) - window // 2  # window [start, start + window), cut at ends
    lo = np.clip(start, 0, len(values))
    hi = np.clip(start + window, 0, len(values))
    n = counts[hi] - counts[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt((sums[hi] - sums[lo]) / n)
    return np.where(n >= max(window // 2, 1), out, np.nan)


def shade_motion(ax: object, times: np.ndarray, movement: np.ndarray | None) -> None:
    """Shade the motion phases (runs of ``movement``) of a time axis (s) in light grey."""
    if movement is None:
        return
    for k, (start, stop) in enumerate(motion_phases(movement)):
        ax.axvspan(times[start], times[stop - 1], color="0.88", zorder=0,
                   label="motion phase (scored)" if k == 0 else None)


def _window(times: np.ndarray, smoothing_s: float) -> int:
    """Samples in ``smoothing_s`` seconds at the median step of ``times`` (s); at least 1."""
    steps = np.diff(times)
    period = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0
    return max(round(smoothing_s / period), 1) if smoothing_s > 0 else 1


def plot_trial_errors(
    path: str | Path,
    title: str,
    times: np.ndarray,
    errors_deg: dict[str, np.ndarray],
    rmse_deg: dict[str, float],
    movement: np.ndarray | None = None,
    reference_label: str = "reference",
    smoothing_s: float = 0.5,
    heading_deg: dict[str, np.ndarray] | None = None,
    heading_rmse_deg: dict[str, float] | None = None,
) -> Path:
    """Write the error-over-time figure of one trial.

    Args:
        path: PNG file to write.
        title: figure title (the trial name).
        times: (N,) time since the start, s.
        errors_deg: estimator label → (N,) inclination error, degrees (NaN = no reference).
        rmse_deg: estimator label → RMSE over the scored samples, degrees (for the legend).
        movement: (N,) bool motion phases to shade, or ``None``.
        reference_label: what the error is measured against (axis label).
        smoothing_s: the lines show the moving RMS over this window (s) so that traces of
            several estimators stay distinguishable; 0 draws the raw per-sample error.
        heading_deg, heading_rmse_deg: as ``errors_deg`` / ``rmse_deg`` for BROAD's heading
            error (9D estimators only), drawn in a second panel; ``None``: none.
    """
    plt = _pyplot()
    panels = [("inclination", errors_deg, rmse_deg)]
    if heading_deg:
        panels.append(("heading", heading_deg, heading_rmse_deg or {}))
    fig, axes = plt.subplots(len(panels), 1, sharex=True, squeeze=False,
                             figsize=(12, 4.5 * len(panels)), layout="constrained")
    window = _window(times, smoothing_s)
    smoothing = f", {smoothing_s:g} s moving RMS" if window > 1 else ""
    colours = {label: COLOURS[k % len(COLOURS)] for k, label in enumerate(errors_deg)}
    for ax, (what, errors, rmse) in zip(axes[:, 0], panels, strict=True):
        shade_motion(ax, times, movement)
        _error_lines(ax, times, errors, rmse, colours, window,
                     f"{what} error vs {reference_label}\n(°{smoothing}, log scale)")
    ax = axes[-1, 0]
    ax.set_xlim(times[0], times[-1])
    ax.set_xlabel("time (s)")
    axes[0, 0].set_title(title)
    return _save(plt, fig, path, dpi=110)


def _error_lines(ax: object, times: np.ndarray, errors_deg: dict[str, np.ndarray],
                 rmse_deg: dict[str, float], colours: dict[str, str], window: int,
                 ylabel: str) -> None:
    """One panel of :func:`plot_trial_errors`: per estimator its error's moving RMS over
    ``window`` samples (degrees, at least :data:`ERROR_FLOOR_DEG`) on a log axis, the first
    drawn boldest, its RMSE in the legend."""
    for k, (label, error) in enumerate(errors_deg.items()):
        ax.plot(
            times, np.maximum(moving_rms(error, window), ERROR_FLOOR_DEG),
            color=colours.get(label, COLOURS[k % len(COLOURS)]),
            linewidth=1.4 if k == 0 else 0.8, alpha=1.0 if k == 0 else 0.8,
            zorder=3 - k * 0.1, label=f"{label}: RMSE {rmse_deg.get(label, float('nan')):.2f}°",
        )
    ax.set_yscale("log")
    _readable_log_axis(ax.yaxis)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=9, framealpha=0.9)


def _save(plt: object, fig: object, path: str | Path, dpi: int) -> Path:
    """Write ``fig`` as the PNG ``path`` at ``dpi`` and close it; returns the path."""
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_summary(path: str | Path, table: dict[str, dict[str, float]]) -> Path:
    """Write a horizontal grouped bar chart: per trial (and "mean") one bar per estimator.

    Args:
        path: PNG file to write.
        table: trial → (estimator label → RMSE in degrees); the first label is ours.
    """
    plt = _pyplot()
    trials = list(table)
    labels = list(dict.fromkeys(label for row in table.values() for label in row))
    means = {
        label: float(np.nanmean([table[t].get(label, np.nan) for t in trials])) for label in labels
    }
    rows, values = list(trials), [table[t] for t in trials]
    if len(trials) > 1:
        rows.append("mean over trials")
        values.append(means)
    height = 0.8 / max(len(labels), 1)
    fig, ax = plt.subplots(
        figsize=(11, max(3.0, 1.2 + 0.24 * len(rows) * max(len(labels), 1))),
        layout="constrained",
    )
    y = np.arange(len(rows))[::-1].astype(float)
    for k, label in enumerate(labels):
        widths = np.array([row.get(label, np.nan) for row in values])
        offset = y + 0.4 - height * (k + 0.5)
        bars = ax.barh(offset, widths, height=height, color=COLOURS[k % len(COLOURS)], label=label)
        ax.bar_label(bars, labels=[f"{w:.2f}" for w in widths], padding=2, fontsize=7)
    ax.set_yticks(y, rows)
    ax.set_ylim(y[-1] - 0.55, y[0] + 0.55)
    if len(trials) > 1:
        ax.axhline(y[-1] + 0.5, color="0.5", linewidth=0.8)
    ax.set_xscale("log")
    _readable_log_axis(ax.xaxis)
    finite = [v for row in values for v in row.values() if np.isfinite(v) and v > 0]
    if finite:
        ax.set_xlim(min(finite) / 2.0, max(finite) * 1.6)
    ax.set_xlabel("inclination RMSE over motion phases (°, log scale)")
    ax.set_title("Inclination error per trial")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    return _save(plt, fig, path, dpi=110)


def plot_capture(path: str | Path, recording: Recording, estimate: np.ndarray,
                 label: str = "attitude_estimator", reference_label: str = "reference",
                 smoothing_s: float = 0.5, heading: bool = False) -> Path:
    """Write one estimate against its recording's reference: the inclination error over time
    (degrees, per sample and as a ``smoothing_s`` moving RMS, motion phases shaded), then
    roll and pitch (ZYX Euler, degrees) of the estimate and the reference. With ``heading``
    (the estimate used a magnetometer) also BROAD's heading error the same way, and yaw.

    Args:
        path: PNG file to write (its folder must exist).
        recording: the IMU samples with their reference (``None``: roll and pitch only).
        estimate: (N, 4) quaternions (w, x, y, z), NaN rows skipped.
        label: legend of the estimate.
        reference_label: what the reference is (legend and axis).
        smoothing_s: window of the moving RMS, s.
        heading: add the heading error (below the inclination error) and yaw panels.
    """
    plt = _pyplot()
    t = recording.stamps - recording.stamps[0]
    has_reference = recording.reference is not None
    errors = [("inclination", metrics.inclination_error)] if has_reference else []
    if has_reference and heading:
        errors.append(("heading", metrics.heading_error))
    angles = ("roll", "pitch", "yaw") if heading else ("roll", "pitch")
    fig, axes = plt.subplots(len(errors) + len(angles), 1, sharex=True,
                             figsize=(11, 2.5 * (len(errors) + len(angles)) + 0.5),
                             layout="constrained",
                             height_ratios=[1.3] * len(errors) + [1] * len(angles))
    for ax, (what, function) in zip(axes, errors, strict=False):
        error = np.degrees(function(estimate, recording.reference))
        _capture_error(ax, t, error, recording, smoothing_s,
                       f"{what} error\nvs {reference_label} (°)")
    for ax, k, name in zip(axes[len(errors):], range(len(angles)), angles, strict=True):
        _capture_angle(ax, t, k, estimate, recording, label, reference_label, f"{name} (°)")
    axes[len(errors)].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(t[0], t[-1])
    axes[0].set_title(f"{recording.name}: {label}")
    return _save(plt, fig, path, dpi=100)


def _capture_error(ax: object, t: np.ndarray, error_deg: np.ndarray, recording: Recording,
                   smoothing_s: float, ylabel: str) -> None:
    """An error panel of :func:`plot_capture`: the (N,) error (degrees) per sample and as a
    ``smoothing_s`` moving RMS, the RMSE over the scored samples in the legend, motion
    phases shaded; ``t`` (N,) s."""
    mask = metrics.score_mask(recording)
    shade_motion(ax, t, recording.movement)
    ax.plot(t, error_deg, color="tab:blue", alpha=0.3, linewidth=0.6, label="per sample")
    ax.plot(t, moving_rms(error_deg, _window(t, smoothing_s)), color="tab:blue",
            linewidth=1.4, label=f"{smoothing_s:g} s moving RMS; RMSE over "
            f"{'motion phases' if recording.movement is not None else 'all samples'} "
            f"{metrics.rms(error_deg, mask):.2f}°")
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)


def _capture_angle(ax: object, t: np.ndarray, k: int, estimate: np.ndarray,
                   recording: Recording, label: str, reference_label: str, ylabel: str
                   ) -> None:
    """An angle panel of :func:`plot_capture`: ZYX Euler angle ``k`` (0 roll, 1 pitch,
    2 yaw; degrees) of the (N, 4) estimate and of the reference where finite, over ``t``
    (N,) s, motion phases shaded."""
    shade_motion(ax, t, recording.movement)
    ok = np.all(np.isfinite(estimate), axis=1)
    ax.plot(t[ok], np.degrees(quat.to_euler(estimate[ok])[k]), label=label)
    if recording.reference is not None:
        ref_ok = np.all(np.isfinite(recording.reference), axis=1)
        ax.plot(t[ref_ok], np.degrees(quat.to_euler(recording.reference[ref_ok])[k]),
                "--", label=reference_label)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)

"""What ``evaluate`` prints and writes: the table, the JSON document and the figures, ROS-free.

The table (degrees) has per recording the sample count, our inclination RMSE and each peer's,
for references that are an estimate (PX4, ``Imu`` orientation) the RMS roll / pitch
difference, and the reference's measured lag behind the gyro (:mod:`.lag`; ``*`` removed,
``?`` not measurable). When a recording's magnetometer was used (9D), BROAD's heading and total
RMSE over the motion phases (:mod:`.metrics`) of ours and of the 9D peers follow the
inclination columns (``hdg <filter>``, ``tot <filter>``; ``-`` for 6D recordings); without
any 9D recording these columns are not there. Under it: throughput, how the lag was handled
and what the peers were given (:class:`~attitude_estimator.evaluation.peers.Treatment`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from attitude_estimator.evaluation import metrics
from attitude_estimator.evaluation.trial import AUTO, Settings, TrialResult

OURS = "ours"
LAG = "lag[ms]"
REFERENCE_LABELS = {"broad": "optical reference", "truth": "reference (ground truth)",
                    "px4": "PX4 EKF2", "estimate": "estimate reference"}


def _fmt(value: float | None, width: int = 9) -> str:
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}.3f}"


def finite_mean(values: list[float | None]) -> float:
    """Mean of the finite values (NaN if none)."""
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(values)) if values else float("nan")


def _lag_cell(r: TrialResult) -> str:
    if r.lag is None:
        return f"{'-':>9}"
    mark = "*" if r.lag_removed else "" if r.lag.measurable else "?"
    return f"{r.lag.seconds * 1e3:>8.2f}{mark or ' '}"


def _lag_lines(results: list[TrialResult], settings: Settings) -> list[str]:
    """How the lag was measured and handled, for under the table."""
    measured = [r for r in results if r.lag is not None]
    if not measured:
        return []
    lines = [f"{LAG}: the reference's lag behind the gyro from the angular rates "
             f"(gyro_sampling = {settings.parameters.gyro_sampling}; < 0: the gyro lags the "
             "reference); * removed, ? not measurable (too little motion)"]
    if settings.reference_lag != AUTO:
        lines.append(f"--reference-lag {float(settings.reference_lag) * 1e3:g} ms: every "
                     "reference shifted by it (measured values not used)")
        return lines
    truth = [r.lag.seconds for r in measured
             if not r.recording.reference_is_estimate and r.lag.measurable]
    estimates = [r for r in measured if r.recording.reference_is_estimate]
    if estimates:
        lines.append("estimate references (PX4, Imu orientation): measured lag removed before "
                     "scoring, for every filter alike")
    if truth:
        latency, behind = settings.parameters.gyro_latency * 1e3, -np.mean(truth) * 1e3
        lines.append(f"ground truth: not shifted; the gyro lags it by {behind:.2f} ms "
                     f"on average ({len(truth)} recording(s)): the IMU's own delay, what "
                     f"gyro_latency (now {latency:g} ms) predicts over")
    return lines


NINE_D = {"heading_rmse_deg": "hdg", "total_rmse_deg": "tot"}
"""The 9D scores, in table order, and their column prefixes."""


def _scores_of(r: TrialResult, label: str) -> metrics.TrialMetrics | None:
    return r.scores if label == OURS else r.peer_scores.get(label)


def nine_d_labels(results: list[TrialResult], peers: list[str]) -> list[str]:
    """Filters (``ours``, then peers in order) with a heading score on some recording."""
    return [label for label in (OURS, *peers)
            if any((s := _scores_of(r, label)) is not None and s.heading_rmse_deg is not None
                   for r in results)]


def _nine_d_values(results: list[TrialResult], label: str, key: str) -> list[float | None]:
    return [getattr(s, key) if (s := _scores_of(r, label)) is not None else None
            for r in results]


@dataclasses.dataclass(frozen=True)
class _Column:
    """One score column of the table: heading, width (characters) and the value of a
    recording (degrees; ``None``: none). Its mean row is the mean of the finite values."""

    heading: str
    width: int
    value: Callable[[TrialResult], float | None]


def _score_columns(peers: list[str], nine: list[str], estimates: bool) -> list[_Column]:
    """The table's score columns in order: our inclination RMSE, each peer's, the 9D scores
    of the filters ``nine`` (:data:`NINE_D`), with ``estimates`` our roll / pitch
    differences."""
    columns = [_Column(OURS, 9, lambda r: r.scores.inclination_rmse_deg if r.scores else None)]
    columns += [_Column(p, 9, lambda r, p=p: r.peer_scores[p].inclination_rmse_deg
                        if p in r.peer_scores else None) for p in peers]
    columns += [_Column(f"{NINE_D[key]} {label}", 9,
                        lambda r, key=key, label=label: getattr(_scores_of(r, label), key, None))
                for key in NINE_D for label in nine]
    if estimates:
        columns += [_Column(heading, width, lambda r, key=key: getattr(r.scores, key, None))
                    for heading, key, width in (("roll", "roll_rms_deg", 9),
                                                ("pitch", "pitch_rms_deg", 9),
                                                ("roll+pitch", "roll_pitch_rms_deg", 10))]
    return columns


def _title(estimates: bool, nine: bool, decimate: int) -> str:
    """The table's first line: what its columns are."""
    title = "inclination RMSE over motion phases (deg)"
    if estimates:
        title += "; estimate references (PX4 EKF2, Imu): RMS roll/pitch difference (deg), ours"
    if nine:
        title += ("; hdg / tot: BROAD heading / total RMSE (deg), 9D: recordings whose "
                  "magnetometer was used")
    if decimate > 1:
        title += f"; every {decimate}th IMU sample"
    return title


def format_table(results: list[TrialResult], peers: list[str], throughput: float,
                 settings: Settings | None = None) -> str:
    """The text table printed to stdout (degrees; see module doc)."""
    settings = settings or Settings(peers=tuple(peers))
    estimates = any(r.recording.reference_is_estimate for r in results)
    nine = nine_d_labels(results, peers)
    columns = _score_columns(peers, nine, estimates)
    name_width = max([len("trial"), len("mean"), *(len(r.recording.name) for r in results)])
    head = (f"{'trial':<{name_width}}  {'samples':>8}"
            + "".join(f"  {c.heading:>{c.width}}" for c in columns) + f"  {LAG:>9}")
    lines = [_title(estimates, bool(nine), settings.decimate), head, "-" * len(head)]
    for r in results:
        lines.append(f"{r.recording.name:<{name_width}}  {len(r.recording):>8}"
                     + "".join("  " + _fmt(c.value(r), c.width) for c in columns)
                     + "  " + _lag_cell(r))
    lines.append("-" * len(head))
    total = sum(len(r.recording) for r in results)
    lines.append(f"{'mean':<{name_width}}  {total:>8}"
                 + "".join("  " + _fmt(finite_mean([c.value(r) for r in results]), c.width)
                           for c in columns))
    lines.append(f"estimator throughput: {throughput:,.0f} samples/s ({total} samples)")
    lines += _lag_lines(results, settings)
    if peers:
        lines.append(settings.treatment.describe(list(peers),
                                                 any(r.mag_used for r in results)))
    return "\n".join(lines)


def _json_number(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _json_scores(scores: metrics.TrialMetrics) -> dict:
    return {k: _json_number(v) if isinstance(v, float) else v
            for k, v in scores.as_dict().items()}


def _trial_entry(r: TrialResult, peers: list[str]) -> dict:
    """One recording's entry under ``"trials"`` of the ``--json`` document."""
    entry: dict = {"inclination_rmse_deg": None, "samples": len(r.recording)}
    if r.scores:
        entry.update(_json_scores(r.scores))
    entry["kind"] = r.recording.kind
    entry["source"] = r.recording.source
    entry["reference"] = r.recording.reference_name
    entry["reference_lag_ms"] = _json_number(r.lag.seconds * 1e3) if r.lag else None
    entry["reference_lag_correlation"] = _json_number(r.lag.correlation) if r.lag else None
    entry["reference_lag_removed_ms"] = r.lag_removed * 1e3
    entry["mag_used"] = r.mag_used
    if peers:
        entry["peers"] = {p: _json_scores(r.peer_scores[p]) for p in peers
                          if p in r.peer_scores}
    return entry


def results_json(results: list[TrialResult], peers: list[str], parameters: object,
                 throughput: float, settings: Settings | None = None) -> dict:
    """The ``--json`` document (NaN written as null)."""
    settings = settings or Settings(peers=tuple(peers))
    scored = [r for r in results if r.scores]
    document = {
        "trials": {r.recording.name: _trial_entry(r, peers) for r in results},
        "mean_inclination_rmse_deg": _json_number(
            finite_mean([r.scores.inclination_rmse_deg for r in scored])),
    }
    nine = nine_d_labels(results, peers)
    for key in NINE_D:
        if OURS in nine:
            document[f"mean_{key}"] = _json_number(finite_mean(_nine_d_values(scored, OURS,
                                                                              key)))
        if any(p in nine for p in peers):
            document[f"peers_mean_{key}"] = {p: _json_number(finite_mean(
                _nine_d_values(scored, p, key))) for p in peers if p in nine}
    if peers:
        document["peers_mean_inclination_rmse_deg"] = {
            p: _json_number(finite_mean(
                [r.peer_scores[p].inclination_rmse_deg for r in scored if p in r.peer_scores]))
            for p in peers}
        treatment = settings.treatment
        document["peer_treatment"] = {"gyro_latency": treatment.latency,
                                      "gyro_sampling": treatment.sampling}
        if any(r.mag_used for r in results):
            document["peer_treatment"]["magnetometer"] = [p for p in peers if p in nine]
    document["parameters"] = dataclasses.asdict(parameters)
    document["decimate"] = settings.decimate
    document["reference_lag"] = settings.reference_lag
    document["throughput_samples_per_s"] = _json_number(throughput)
    return document


def write_plots(directory: Path, results: list[TrialResult], peers: list[str]) -> list[Path]:
    """Per trial the error over time (inclination; heading too for 9D filters); one summary
    bar chart of the inclination RMSE (ours vs peers)."""
    from attitude_estimator.evaluation import plots

    written = []
    table: dict[str, dict[str, float]] = {}
    for r in results:
        rec = r.recording
        if r.scores is None:
            continue
        estimates = {OURS: r.estimate_enu, **{p: r.peer_estimates[p] for p in peers}}
        errors = {k: np.degrees(metrics.inclination_error(q, rec.reference))
                  for k, q in estimates.items()}
        rmse = {OURS: r.scores.inclination_rmse_deg,
                **{p: r.peer_scores[p].inclination_rmse_deg for p in peers}}
        table[rec.name] = rmse
        nine = [k for k in estimates if getattr(_scores_of(r, k), "heading_rmse_deg", None)
                is not None]
        written.append(plots.plot_trial_errors(
            directory / f"{rec.name}_error.png", f"{rec.name} ({rec.kind})",
            rec.stamps - rec.stamps[0], errors, rmse, rec.movement,
            REFERENCE_LABELS.get(rec.kind, "reference"),
            heading_deg={k: np.degrees(metrics.heading_error(estimates[k], rec.reference))
                         for k in nine} or None,
            heading_rmse_deg={k: _scores_of(r, k).heading_rmse_deg for k in nine}))
    if table:
        written.append(plots.plot_summary(directory / "summary.png", table))
    return written

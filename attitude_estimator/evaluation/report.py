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


def format_table(results: list[TrialResult], peers: list[str], throughput: float,
                 settings: Settings | None = None) -> str:
    """The text table printed to stdout (degrees; see module doc)."""
    settings = settings or Settings(peers=tuple(peers))
    estimates = any(r.recording.reference_is_estimate for r in results)
    nine = nine_d_labels(results, peers)
    columns = [(key, label) for key in NINE_D for label in nine]
    name_width = max([len("trial"), len("mean"), *(len(r.recording.name) for r in results)])
    head = f"{'trial':<{name_width}}  {'samples':>8}  {OURS:>9}" + "".join(
        f"  {p:>9}" for p in peers)
    head += "".join(f"  {NINE_D[key] + ' ' + label:>9}"
                    for key, label in columns)
    if estimates:
        head += f"  {'roll':>9}  {'pitch':>9}  {'roll+pitch':>10}"
    head += f"  {LAG:>9}"
    title = "inclination RMSE over motion phases (deg)"
    if estimates:
        title += "; estimate references (PX4 EKF2, Imu): RMS roll/pitch difference (deg), ours"
    if nine:
        title += ("; hdg / tot: BROAD heading / total RMSE (deg), 9D: recordings whose "
                  "magnetometer was used")
    if settings.decimate > 1:
        title += f"; every {settings.decimate}th IMU sample"
    lines = [title, head, "-" * len(head)]
    for r in results:
        s = r.scores
        line = f"{r.recording.name:<{name_width}}  {len(r.recording):>8}  " + _fmt(
            s.inclination_rmse_deg if s else None)
        line += "".join("  " + _fmt(r.peer_scores[p].inclination_rmse_deg
                                    if p in r.peer_scores else None) for p in peers)
        line += "".join("  " + _fmt(getattr(_scores_of(r, label), key, None))
                        for key, label in columns)
        if estimates:
            line += "  " + _fmt(s.roll_rms_deg if s else None) + "  " + _fmt(
                s.pitch_rms_deg if s else None) + "  " + _fmt(
                s.roll_pitch_rms_deg if s else None, 10)
        lines.append(line + "  " + _lag_cell(r))
    lines.append("-" * len(head))
    total = sum(len(r.recording) for r in results)
    mean = f"{'mean':<{name_width}}  {total:>8}  " + _fmt(
        finite_mean([r.scores.inclination_rmse_deg for r in results if r.scores]))
    mean += "".join("  " + _fmt(finite_mean(
        [r.peer_scores[p].inclination_rmse_deg for r in results if p in r.peer_scores]))
        for p in peers)
    mean += "".join("  " + _fmt(finite_mean(_nine_d_values(results, label, key)))
                    for key, label in columns)
    if estimates:
        rows = [r.scores for r in results if r.scores and r.recording.reference_is_estimate]
        mean += "".join("  " + _fmt(finite_mean([getattr(s, k) for s in rows]), w)
                        for k, w in (("roll_rms_deg", 9), ("pitch_rms_deg", 9),
                                     ("roll_pitch_rms_deg", 10)))
    lines.append(mean)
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


def results_json(results: list[TrialResult], peers: list[str], parameters: object,
                 throughput: float, settings: Settings | None = None) -> dict:
    """The ``--json`` document (NaN written as null)."""
    settings = settings or Settings(peers=tuple(peers))
    trials: dict[str, dict] = {}
    for r in results:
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
        trials[r.recording.name] = entry
    scored = [r for r in results if r.scores]
    document = {
        "trials": trials,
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

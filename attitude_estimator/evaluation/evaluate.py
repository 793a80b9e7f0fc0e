"""Offline evaluation of the attitude estimator (and optional peers) on recorded data, ROS-free.

Usage::

    python -m attitude_estimator.evaluation.evaluate PATH... [--json FILE] [--estimates DIR]
        [--plot DIR] [--param NAME=VALUE ...] [--compare vqf,fusion,madgwick]

``PATH`` is any file of the loader registry (:mod:`attitude_estimator.data.loaders`: a BROAD
``.hdf5`` trial, a rosbag2 bag, a PX4 ``.ulg`` log) or a folder of them. Each recording runs
through :func:`attitude_estimator.core.estimator.estimate_batch` (the node's code path); the
table gives per trial the inclination RMSE over the motion phases (degrees, BROAD's 6D metric,
:mod:`.metrics`) and the mean over trials; for PX4 logs and bags also the RMS roll / pitch
difference to PX4's EKF2. Estimates in another world frame (``--param world_frame=ned``) are
turned back to ENU (:mod:`attitude_estimator.core.frames`) before scoring.

Outputs:

* ``--json FILE``: ``{"trials": {trial: {"inclination_rmse_deg", "samples", "scored_samples",
  "coverage", "kind", "source", ["roll_rms_deg", "pitch_rms_deg", "roll_pitch_rms_deg"],
  ["peers": {peer: {...}}]}}, "mean_inclination_rmse_deg", ["peers_mean_inclination_rmse_deg"],
  "parameters", "throughput_samples_per_s"}`` (NaN → null).
* ``--estimates DIR``: ``DIR/<trial>.csv``, one row per IMU sample in input order
  (:func:`attitude_estimator.data.estimates_csv.write_estimates`): the estimator's output as
  is (sensor → its ``world_frame``), NaN before the first estimate.
* ``--plot DIR``: ``DIR/<trial>_error.png`` (error over time, motion phases shaded) and
  ``DIR/summary.png`` (RMSE per trial, ours vs peers), see :mod:`.plots`.
* ``--compare``: peers from :mod:`.peers`, scored with the same metric, as extra columns.

The throughput line times only :func:`estimate_batch` (samples / s). A tqdm progress bar goes to
stderr when it is a terminal.

Exit status: 0 on success, 1 when an input cannot be read (one-line message, no traceback),
2 for bad command-line arguments (unknown / invalid ``--param``, unknown peer).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import typing
from pathlib import Path

import numpy as np

from attitude_estimator.data.estimates_csv import write_estimates
from attitude_estimator.data.loaders import DESCRIPTION, load
from attitude_estimator.data.recording import LoadError, Recording
from attitude_estimator.evaluation import metrics
from attitude_estimator.evaluation.peers import PeerError

if typing.TYPE_CHECKING:
    from attitude_estimator.core.parameters import EstimatorParameters

OURS = "ours"
TRUE_WORDS = {"true", "1", "yes", "on"}
FALSE_WORDS = {"false", "0", "no", "off"}


class UsageError(Exception):
    """Bad command-line input (exit status 2)."""


class InputError(Exception):
    """An input or output cannot be processed (exit status 1)."""


# --- arguments -----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser (see module doc)."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.evaluation.evaluate",
        description=f"Evaluate the attitude estimator on recordings ({DESCRIPTION}).",
    )
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help=f"a recording ({DESCRIPTION}), or a folder of them")
    parser.add_argument("--json", metavar="FILE", type=Path, help="write the results as JSON")
    parser.add_argument("--estimates", metavar="DIR", type=Path,
                        help="write DIR/<trial>.csv (t,qw,qx,qy,qz) per trial")
    parser.add_argument("--plot", metavar="DIR", type=Path, help="write PNG figures to DIR")
    parser.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                        help="override an EstimatorParameters field (repeatable)")
    parser.add_argument("--compare", metavar="PEERS", default="",
                        help="comma-separated peers to run on the same data: vqf,fusion,madgwick")
    return parser


def _parse_value(name: str, text: str, kind: type) -> object:
    """Turn ``text`` into the field's type ``kind`` (bool, int, float or str)."""
    if kind is bool:
        word = text.strip().lower()
        if word in TRUE_WORDS | FALSE_WORDS:
            return word in TRUE_WORDS
        raise UsageError(f"--param {name}: expected true/false, got {text!r}")
    if kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            wanted = "an integer" if kind is int else "a number"
            raise UsageError(f"--param {name}: expected {wanted}, got {text!r}") from None
    return text


def parse_parameters(pairs: list[str]) -> EstimatorParameters:
    """``["name=value", ...]`` → validated ``EstimatorParameters`` (defaults + overrides).

    Raises:
        UsageError: malformed pair, unknown name, unparsable or invalid value.
    """
    from attitude_estimator.core.parameters import EstimatorParameters

    try:
        hints = typing.get_type_hints(EstimatorParameters)
    except (NameError, TypeError):  # unresolvable annotation: fall back to the defaults' types
        hints = {}
    kinds = {f.name: hints.get(f.name, type(f.default))
             for f in dataclasses.fields(EstimatorParameters)}
    changes: dict[str, object] = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UsageError(f"--param {pair!r}: expected NAME=VALUE")
        if name not in kinds:
            raise UsageError(
                f"--param {name}: unknown parameter (known: {', '.join(sorted(kinds))})"
            )
        changes[name] = _parse_value(name, text, kinds[name])
    try:
        return EstimatorParameters().replace(**changes)
    except ValueError as error:
        raise UsageError(f"--param: {error}") from None


def parse_peers(text: str) -> list[str]:
    """``"vqf,fusion"`` → known peer names, in order, without repeats; raises UsageError."""
    from attitude_estimator.evaluation.peers import PEERS

    names = [n.strip().lower() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in PEERS]
    if unknown:
        raise UsageError(f"--compare: unknown peer(s) {', '.join(unknown)} "
                         f"(choose from {', '.join(PEERS)})")
    return list(dict.fromkeys(names))


# --- evaluation ----------------------------------------------------------------------------


@dataclasses.dataclass
class TrialResult:
    """Outcome of one recording: estimates and scores of ours and of each peer."""

    recording: Recording
    estimate: np.ndarray  # (N, 4) as the estimator outputs it (its world frame)
    estimate_enu: np.ndarray  # (N, 4) sensor → ENU, what is scored
    scores: metrics.TrialMetrics | None
    seconds: float
    peer_estimates: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    peer_scores: dict[str, metrics.TrialMetrics] = dataclasses.field(default_factory=dict)


def to_enu(estimate: np.ndarray, world_frame: str) -> np.ndarray:
    """(N, 4) sensor → ENU quaternions from the estimator's output in ``world_frame`` (one of
    :data:`attitude_estimator.core.frames.WORLD_FRAMES`): unchanged for ENU, ``r* ⊗ q``
    otherwise; NaN rows stay NaN."""
    from attitude_estimator.core.frames import world_frame as frame

    return frame(world_frame).orientations_to_enu(estimate)


def evaluate_recording(
    recording: Recording, parameters: EstimatorParameters, peers: list[str]
) -> TrialResult:
    """Run our estimator (timed) and every peer on ``recording`` and score them."""
    from attitude_estimator.core.batch import estimate_batch

    start = time.perf_counter()
    batch = estimate_batch(recording.stamps, recording.gyro, recording.accel, parameters)
    seconds = time.perf_counter() - start
    estimate = np.asarray(batch.quaternions, dtype=np.float64)
    enu = to_enu(estimate, parameters.world_frame)
    scored = recording.reference is not None
    result = TrialResult(recording, estimate, enu,
                         metrics.evaluate_trial(enu, recording) if scored else None, seconds)
    if peers:
        from attitude_estimator.evaluation.peers import run_peer

        for name in peers:
            result.peer_estimates[name] = run_peer(name, recording)
            if scored:
                result.peer_scores[name] = metrics.evaluate_trial(
                    result.peer_estimates[name], recording)
    return result


def _unique_names(recordings: list[Recording]) -> None:
    """Make trial names unique (a folder of bags may repeat a stem)."""
    seen: dict[str, int] = {}
    for rec in recordings:
        if rec.name in seen:
            seen[rec.name] += 1
            rec.name = f"{rec.name}_{seen[rec.name]}"
        else:
            seen[rec.name] = 1


def _finite_mean(values: list[float]) -> float:
    """Mean of the finite values (NaN if none)."""
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(values)) if values else float("nan")


# --- outputs -------------------------------------------------------------------------------


def _fmt(value: float | None, width: int = 9) -> str:
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}.3f}"


def format_table(results: list[TrialResult], peers: list[str], throughput: float) -> str:
    """The text table printed to stdout (degrees)."""
    has_px4 = any(r.recording.kind == "px4" for r in results)
    name_width = max([len("trial"), len("mean"), *(len(r.recording.name) for r in results)])
    head = f"{'trial':<{name_width}}  {'samples':>8}  {OURS:>9}" + "".join(
        f"  {p:>9}" for p in peers)
    if has_px4:
        head += f"  {'roll':>9}  {'pitch':>9}  {'roll+pitch':>10}"
    lines = ["inclination RMSE over motion phases (deg)"
             + ("; PX4: RMS roll/pitch difference to EKF2 (deg), ours" if has_px4 else ""),
             head, "-" * len(head)]
    for r in results:
        s = r.scores
        line = f"{r.recording.name:<{name_width}}  {len(r.recording):>8}  " + _fmt(
            s.inclination_rmse_deg if s else None)
        line += "".join("  " + _fmt(r.peer_scores[p].inclination_rmse_deg
                                    if p in r.peer_scores else None) for p in peers)
        if has_px4:
            line += "  " + _fmt(s.roll_rms_deg if s else None) + "  " + _fmt(
                s.pitch_rms_deg if s else None) + "  " + _fmt(
                s.roll_pitch_rms_deg if s else None, 10)
        lines.append(line)
    lines.append("-" * len(head))
    total = sum(len(r.recording) for r in results)
    mean = f"{'mean':<{name_width}}  {total:>8}  " + _fmt(
        _finite_mean([r.scores.inclination_rmse_deg for r in results if r.scores]))
    mean += "".join("  " + _fmt(_finite_mean(
        [r.peer_scores[p].inclination_rmse_deg for r in results if p in r.peer_scores]))
        for p in peers)
    if has_px4:
        px4 = [r.scores for r in results if r.scores and r.recording.kind == "px4"]
        mean += "".join("  " + _fmt(_finite_mean([getattr(s, k) for s in px4]), w)
                        for k, w in (("roll_rms_deg", 9), ("pitch_rms_deg", 9),
                                     ("roll_pitch_rms_deg", 10)))
    lines.append(mean)
    lines.append(f"estimator throughput: {throughput:,.0f} samples/s ({total} samples)")
    return "\n".join(lines)


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _json_scores(scores: metrics.TrialMetrics) -> dict:
    return {k: _json_number(v) if isinstance(v, float) else v
            for k, v in scores.as_dict().items()}


def results_json(results: list[TrialResult], peers: list[str], parameters: EstimatorParameters,
                 throughput: float) -> dict:
    """The ``--json`` document (NaN written as null)."""
    trials: dict[str, dict] = {}
    for r in results:
        entry: dict = {"inclination_rmse_deg": None, "samples": len(r.recording)}
        if r.scores:
            entry.update(_json_scores(r.scores))
        entry["kind"] = r.recording.kind
        entry["source"] = r.recording.source
        if peers:
            entry["peers"] = {p: _json_scores(r.peer_scores[p]) for p in peers
                              if p in r.peer_scores}
        trials[r.recording.name] = entry
    scored = [r for r in results if r.scores]
    document = {
        "trials": trials,
        "mean_inclination_rmse_deg": _json_number(
            _finite_mean([r.scores.inclination_rmse_deg for r in scored])),
    }
    if peers:
        document["peers_mean_inclination_rmse_deg"] = {
            p: _json_number(_finite_mean(
                [r.peer_scores[p].inclination_rmse_deg for r in scored if p in r.peer_scores]))
            for p in peers}
    document["parameters"] = dataclasses.asdict(parameters)
    document["throughput_samples_per_s"] = _json_number(throughput)
    return document


def write_plots(directory: Path, results: list[TrialResult], peers: list[str]) -> list[Path]:
    """Per trial the error over time; one summary bar chart (ours vs peers)."""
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
        written.append(plots.plot_trial_errors(
            directory / f"{rec.name}_error.png", f"{rec.name} ({rec.kind})",
            rec.stamps - rec.stamps[0], errors, rmse, rec.movement,
            "PX4 EKF2" if rec.kind == "px4" else "optical reference"))
    if table:
        written.append(plots.plot_summary(directory / "summary.png", table))
    return written


# --- main ----------------------------------------------------------------------------------


def _prepare_dir(directory: Path | None) -> None:
    """Create an output folder (if given); raises InputError."""
    if directory is None:
        return
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(f"{directory}: cannot create folder ({error.strerror})") from None


def run(args: argparse.Namespace) -> int:
    """Load, evaluate, print the table and write the requested outputs; returns 0."""
    parameters = parse_parameters(args.param)
    peers = parse_peers(args.compare)
    try:
        from attitude_estimator.core import estimator  # noqa: F401 - fail early, before any work
    except ImportError as error:
        raise InputError(f"cannot import the estimator ({error})") from None
    from attitude_estimator.evaluation.peers import check_available

    check_available(peers)
    recordings: list[Recording] = []
    for path in args.paths:
        recordings.extend(load(path))
    _unique_names(recordings)
    for directory in (args.estimates, args.plot):
        _prepare_dir(directory)

    from tqdm import tqdm

    results = []
    total = sum(len(r) for r in recordings)
    with tqdm(total=total, unit="sample", unit_scale=True, file=sys.stderr, disable=None,
              desc="evaluating") as bar:
        for rec in recordings:
            bar.set_postfix_str(rec.name, refresh=False)
            results.append(evaluate_recording(rec, parameters, peers))
            bar.update(len(rec))
    seconds = sum(r.seconds for r in results)
    throughput = total / seconds if seconds > 0 else float("inf")

    print(format_table(results, peers, throughput))
    if args.estimates is not None:
        for r in results:
            write_estimates(args.estimates / f"{r.recording.name}.csv", r.recording.stamps,
                            r.estimate)
    if args.plot is not None:
        write_plots(args.plot, results, peers)
    if args.json is not None:
        document = results_json(results, peers, parameters, throughput)
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(document, indent=2) + "\n")
        except OSError as error:
            raise InputError(f"{args.json}: cannot write ({error.strerror})") from None
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return run(args)
    except UsageError as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    except (LoadError, InputError, PeerError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

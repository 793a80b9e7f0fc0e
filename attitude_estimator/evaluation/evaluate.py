"""Offline evaluation of the attitude estimator (and optional peers) on recorded data, ROS-free.

Usage::

    python -m attitude_estimator.evaluation.evaluate PATH... [--json FILE] [--estimates DIR]
        [--plot DIR] [--param NAME=VALUE ...] [--compare vqf,fusion,madgwick] [--decimate K]
        [--jobs N] [--imu-topic T] [--reference-topic T] [--mag-topic T]
        [--reference-kind auto|truth|estimate] [--reference-lag auto|MS]

``PATH`` is any file of the loader registry (:mod:`attitude_estimator.data.loaders`: a BROAD
``.hdf5`` trial, a rosbag2 bag — topics chosen with ``--imu-topic`` / ``--reference-topic``
/ ``--mag-topic`` — a PX4 ``.ulg`` log) or a folder of them. Each recording runs through
:func:`attitude_estimator.evaluation.trial.evaluate_path`: decimated (``--decimate K`` keeps
every K-th IMU sample, reference and motion phases alike), the reference's lag behind the
gyro measured and — for estimate references only — removed (:mod:`.trial` states the
policy), then :func:`~attitude_estimator.core.batch.estimate_batch` (the node's code path)
and the peers with our ``gyro_latency`` and ``gyro_sampling`` (:mod:`.peers`). A recording's
magnetometer (BROAD ``imu_mag``, a bag's ``/imu/mag``, a PX4 log's) is used when it has one
and ``use_mag`` is true (default; ``--param use_mag=false``: 6D): fed to ``estimate_batch``
and to VQF, which then runs in 9D (the other peers stay 6D). The table (:mod:`.report`)
gives per recording the inclination RMSE over the motion phases (degrees, BROAD's 6D
metric, :mod:`.metrics`), for 9D recordings BROAD's heading and total RMSE (``hdg``,
``tot``; columns only when some recording used its magnetometer), for estimate references
the RMS roll / pitch difference, and the measured lag. Estimates in another world frame (``--param
world_frame=ned``) are turned back to ENU before scoring. ``--jobs N`` evaluates N
recordings at a time in worker processes (:mod:`.jobs`), with exactly the serial result.

Outputs (folders must exist: nothing is created silently):

* ``--json FILE``: ``{"trials": {trial: {"inclination_rmse_deg", "samples", "scored_samples",
  "coverage", "kind", "source", "reference", "reference_lag_ms",
  "reference_lag_correlation", "reference_lag_removed_ms", "mag_used", ["heading_rmse_deg",
  "total_rmse_deg"], ["roll_rms_deg", "pitch_rms_deg", "roll_pitch_rms_deg"], ["peers":
  {peer: {...}}]}}, "mean_inclination_rmse_deg", ["mean_heading_rmse_deg",
  "mean_total_rmse_deg"], ["peers_mean_inclination_rmse_deg", ["peers_mean_heading_rmse_deg",
  "peers_mean_total_rmse_deg"], "peer_treatment"], "parameters", "decimate",
  "reference_lag", "throughput_samples_per_s"}`` (NaN → null; heading / total only where
  the magnetometer was used, ``peer_treatment["magnetometer"]``: the peers run in 9D).
* ``--estimates DIR``: ``DIR/<trial>.csv``, one row per IMU sample in input order
  (:func:`attitude_estimator.data.estimates_csv.write_estimates`): the estimator's output as
  is (sensor → its ``world_frame``), NaN before the first estimate.
* ``--plot DIR``: ``DIR/<trial>_error.png`` (inclination error over time, and heading error
  for 9D filters, motion phases shaded) and
  ``DIR/summary.png`` (RMSE per trial, ours vs peers), see :mod:`.plots`.

The throughput line times only :func:`estimate_batch` (samples / s). A tqdm progress bar goes to
stderr when it is a terminal; loader warnings (e.g. a truncated log) go to stderr.

Exit status: 0 on success, 1 when an input cannot be read or an output not written (one-line
message, no traceback), 2 for bad command-line arguments (unknown / invalid ``--param``,
unknown peer, bad ``--decimate`` / ``--jobs`` / ``--reference-lag``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import typing
from pathlib import Path

from attitude_estimator.data.estimates_csv import write_estimates
from attitude_estimator.data.loaders import (
    DESCRIPTION,
    add_topic_arguments,
    expand,
    topic_options,
)
from attitude_estimator.data.recording import LoadError
from attitude_estimator.evaluation.peers import PeerError
from attitude_estimator.evaluation.trial import AUTO, REFERENCE_KINDS, Settings, TrialResult

if typing.TYPE_CHECKING:
    from attitude_estimator.core.parameters import EstimatorParameters

EXAMPLE = """examples:
  python -m attitude_estimator.evaluation.evaluate ../shared/datasets/broad --compare vqf --jobs 2
  python -m attitude_estimator.evaluation.evaluate flight_mavros_bag \\
      --imu-topic /mavros/imu/data_raw --reference-topic /mavros/imu/data

lag policy: the reference's lag behind the gyro is measured on every recording and printed;
it is removed (the reference shifted) only for references of kind "estimate" (PX4's EKF2,
an Imu orientation such as /mavros/imu/data: computed from the same IMU), for every filter
alike. Optical / motion-capture references are truth: never shifted; there the measured
value is the IMU's own delay, for choosing gyro_latency."""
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
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help=f"a recording ({DESCRIPTION}), or a folder of them")
    parser.add_argument("--json", metavar="FILE", type=Path, help="write the results as JSON")
    parser.add_argument("--estimates", metavar="DIR", type=Path,
                        help="write DIR/<trial>.csv (t,qw,qx,qy,qz) per trial (DIR must exist)")
    parser.add_argument("--plot", metavar="DIR", type=Path,
                        help="write PNG figures to DIR (must exist)")
    parser.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                        help="override an EstimatorParameters field (repeatable); "
                             "gyro_latency and gyro_sampling apply to the peers too")
    parser.add_argument("--compare", metavar="PEERS", default="",
                        help="comma-separated peers to run on the same data: vqf,fusion,madgwick")
    parser.add_argument("--decimate", metavar="K", type=int, default=1,
                        help="keep every K-th IMU sample (reference, motion phases alike)")
    parser.add_argument("--jobs", metavar="N", type=int, default=1,
                        help="recordings evaluated at a time in worker processes (0: one per "
                             "CPU); the result is exactly the serial one")
    add_topic_arguments(parser)
    parser.add_argument("--reference-kind", choices=REFERENCE_KINDS, default="auto",
                        help="what the references are (default: as read; see lag policy)")
    parser.add_argument("--reference-lag", metavar="auto|MS", default=AUTO,
                        help="auto (default, see lag policy) or a fixed shift of every "
                             "reference in ms (0: none)")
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


# --- main ----------------------------------------------------------------------------------


def _existing_folder(directory: Path | None, option: str) -> None:
    """Refuse an output folder that does not exist (raises InputError)."""
    if directory is not None and not directory.is_dir():
        what = "not a folder" if directory.exists() else "no such folder (create it first)"
        raise InputError(f"{option} {directory}: {what}")


def parse_lag(text: str) -> str | float:
    """``--reference-lag``: ``"auto"`` or a number of ms → ``"auto"`` or seconds."""
    if text.strip().lower() == AUTO:
        return AUTO
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--reference-lag: expected auto or a number of ms, got {text!r}"
                         ) from None
    if not abs(value) < 1e4:
        raise UsageError(f"--reference-lag: {text} ms is not a plausible lag")
    return value * 1e-3


def settings_of(args: argparse.Namespace) -> Settings:
    """The run's :class:`Settings` from the parsed arguments; raises UsageError."""
    if args.decimate < 1:
        raise UsageError(f"--decimate: expected an integer >= 1, got {args.decimate}")
    if args.jobs < 0:
        raise UsageError(f"--jobs: expected an integer >= 0, got {args.jobs}")
    return Settings(parameters=parse_parameters(args.param),
                    peers=tuple(parse_peers(args.compare)), options=topic_options(args),
                    decimate=args.decimate, reference_lag=parse_lag(args.reference_lag),
                    reference_kind=args.reference_kind)


def _unique_names(results: list[TrialResult]) -> None:
    """Make trial names unique (a folder of bags may repeat a stem), in input order."""
    seen: dict[str, int] = {}
    for result in results:
        rec = result.recording
        if rec.name in seen:
            seen[rec.name] += 1
            rec.name = f"{rec.name}_{seen[rec.name]}"
        else:
            seen[rec.name] = 1


def run(args: argparse.Namespace) -> int:
    """Load, evaluate, print the table and write the requested outputs; returns 0."""
    settings = settings_of(args)
    try:
        from attitude_estimator.core import estimator  # noqa: F401 - fail early, before any work
    except ImportError as error:
        raise InputError(f"cannot import the estimator ({error})") from None
    from attitude_estimator.evaluation.jobs import evaluate_all
    from attitude_estimator.evaluation.peers import check_available
    from attitude_estimator.evaluation.report import format_table, results_json, write_plots

    check_available(list(settings.peers))
    _existing_folder(args.estimates, "--estimates")
    _existing_folder(args.plot, "--plot")
    if args.json is not None:
        _existing_folder(args.json.parent, "--json")
    paths = [member for path in args.paths for member in expand(path)]
    results = evaluate_all(paths, settings, args.jobs or os.cpu_count() or 1)
    _unique_names(results)
    for result in results:
        for line in result.recording.warnings:
            print(f"evaluate: warning: {line}", file=sys.stderr)
    total = sum(len(r.recording) for r in results)
    seconds = sum(r.seconds for r in results)
    throughput = total / seconds if seconds > 0 else float("inf")
    peers = list(settings.peers)
    print(format_table(results, peers, throughput, settings))
    try:
        if args.estimates is not None:
            for r in results:
                write_estimates(args.estimates / f"{r.recording.name}.csv",
                                r.recording.stamps, r.estimate)
        if args.plot is not None:
            write_plots(args.plot, results, peers)
        if args.json is not None:
            document = results_json(results, peers, settings.parameters, throughput, settings)
            args.json.write_text(json.dumps(document, indent=2) + "\n")
    except OSError as error:
        raise InputError(f"{error.filename}: cannot write ({error.strerror})") from None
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

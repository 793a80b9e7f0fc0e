"""Hard-iron calibration of a magnetometer from a recording: ``mag_bias_x/y/z`` for the node.

Usage::

    python -m attitude_estimator.evaluation.mag_calibration PATH [--mag-topic T] [--yaml]

``PATH`` is any recording of the loader registry (a bag with ``/imu/mag`` — e.g. captured with
``python -m attitude_estimator.ros.capture calib --topics imu/data_raw imu/mag`` while the
drone is turned through every orientation —, a PX4 ``.ulg``, a BROAD trial).

Model: a hard-iron offset ``b`` (T, sensor frame: magnetised parts that turn with the sensor)
adds to the Earth's field, so the readings lie on a sphere ``|m − b| = B`` (``B`` the local
field strength). Expanding, ``|m|² = 2 mᵀb + (B² − |b|²)`` is linear in ``(b, c)``,
``c = B² − |b|²``: one linear least-squares solve over all samples (the algebraic sphere fit;
soft-iron distortion — an ellipsoid — is not modelled, and on a drone it is usually small
beside the offset). The fit is only as good as the orientations the samples cover:
:attr:`HardIronFit.coverage` is the samples' smallest spread relative to the field strength
(``√λ_min`` of their covariance over ``B``: 0.577 for readings all over the sphere, 0 for
turns about one axis only); below :data:`MIN_COVERAGE`, or with a field strength that is not
the Earth's (:data:`EARTH_FIELD`), or readings that scatter around the sphere by more than
:data:`MAX_RESIDUAL`, the result is refused.
The autopilot's own compass calibration (PX4, ArduPilot) already removes the offset from what
MAVROS publishes on ``/mavros/imu/mag``: a fit there gives ≈ 0 and nothing needs setting.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from attitude_estimator.data.loaders import load_file
from attitude_estimator.data.recording import LoadError

MIN_COVERAGE = 0.15
"""Smallest accepted spread (see module doc); readings all over one hemisphere give 0.29."""
EARTH_FIELD = (15e-6, 80e-6)
"""T: field strengths accepted from the fit (the Earth's is 22–67 µT at the surface)."""
MAX_RESIDUAL = 0.1
"""Largest accepted RMS distance from the sphere, relative to the field: more means the field
changed during the recording (a magnet moving with the sensor, motors, steel nearby)."""
MIN_SAMPLES = 50
"""Fewer magnetometer samples than this cannot calibrate anything."""


@dataclass(frozen=True)
class HardIronFit:
    """Result of :func:`fit_hard_iron`: offset ``bias`` (T, 3), field strength ``field`` (T),
    RMS distance of the samples from the sphere ``residual`` (T), ``coverage`` (0…0.577) and
    the number of ``samples`` used."""

    bias: tuple[float, float, float]
    field: float
    residual: float
    coverage: float
    samples: int


def fit_hard_iron(mag: np.ndarray) -> HardIronFit:
    """Least-squares sphere through (N, 3) field samples (T); non-finite rows are skipped.

    Raises:
        ValueError: fewer than :data:`MIN_SAMPLES` finite samples, or a degenerate fit.
    """
    m = np.asarray(mag, dtype=float).reshape(-1, 3)
    m = m[np.isfinite(m).all(axis=1)]
    if len(m) < MIN_SAMPLES:
        raise ValueError(f"{len(m)} magnetometer samples: at least {MIN_SAMPLES} are needed")
    design = np.column_stack([2.0 * m, np.ones(len(m))])
    solution, *_ = np.linalg.lstsq(design, np.einsum("ij,ij->i", m, m), rcond=None)
    bias, c = solution[:3], solution[3]
    field2 = c + bias @ bias
    if not field2 > 0.0:
        raise ValueError("the samples do not lie on a sphere (no field strength fits)")
    distance = np.linalg.norm(m - bias, axis=1)
    field = float(np.sqrt(field2))
    spread = np.linalg.eigvalsh(np.cov(m.T))[0]  # the samples' least principal variance
    coverage = float(np.sqrt(max(spread, 0.0)) / field)
    return HardIronFit(tuple(float(v) for v in bias), field,
                       float(np.sqrt(np.mean((distance - field) ** 2))), coverage, len(m))


def check_plausible(fit: HardIronFit) -> None:
    """Refuse a fit that cannot be trusted (module doc): a field strength that is not the
    Earth's (:data:`EARTH_FIELD`), readings that scatter around the sphere by more than
    :data:`MAX_RESIDUAL` of the field, or too few orientations (:data:`MIN_COVERAGE`).

    Raises:
        ValueError: one line saying why and what to do.
    """
    if not EARTH_FIELD[0] <= fit.field <= EARTH_FIELD[1]:
        raise ValueError(
            f"the fitted field, {fit.field * 1e6:.1f} µT, is not the Earth's (22–67 µT): "
            "the samples cover too few orientations, or a magnet is near the sensor")
    if fit.residual > MAX_RESIDUAL * fit.field:
        raise ValueError(
            f"the readings scatter by {fit.residual * 1e6:.1f} µT RMS around the sphere: "
            "the field was disturbed during the recording, record again away from steel "
            "and with the motors off")
    if fit.coverage < MIN_COVERAGE:
        raise ValueError(
            f"the samples cover too few orientations (spread {fit.coverage:.2f} < "
            f"{MIN_COVERAGE}): turn the sensor about all three axes and record again")


def _parser() -> argparse.ArgumentParser:
    """The command-line parser (module doc)."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.evaluation.mag_calibration",
        description="Fit the magnetometer's hard-iron offset (mag_bias_x/y/z) to a recording "
                    "in which the sensor was turned through many orientations.",
        epilog="example:\n  python -m attitude_estimator.evaluation.mag_calibration "
               "bags/px4_sample_appended_multiple",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", help="bag, .ulg or BROAD .hdf5 with a magnetometer")
    parser.add_argument("--mag-topic", metavar="TOPIC",
                        help="bags: the sensor_msgs/MagneticField topic (default /imu/mag)")
    parser.add_argument("--yaml", action="store_true",
                        help="print a params-file snippet instead of -p arguments")
    return parser


def main(argv: list[str] | None = None) -> int:
    """CLI: prints the offset as node parameters; exit 1 with one line on failure."""
    args = _parser().parse_args(argv)
    try:
        from attitude_estimator.data.loaders import LoadOptions

        recording = load_file(args.path, LoadOptions(mag_topic=args.mag_topic))
        if recording.mag is None:
            raise LoadError(f"{args.path}: no magnetometer samples")
        fit = fit_hard_iron(recording.mag)
        check_plausible(fit)
    except (LoadError, ValueError) as error:
        print(f"mag_calibration: error: {error}", file=sys.stderr)
        return 1
    bx, by, bz = fit.bias
    print(f"{fit.samples} samples: field {fit.field * 1e6:.2f} µT, offset ({bx * 1e6:.2f}, "
          f"{by * 1e6:.2f}, {bz * 1e6:.2f}) µT, residual {fit.residual * 1e6:.2f} µT RMS, "
          f"orientation spread {fit.coverage:.2f}")
    if args.yaml:
        print(f"mag_bias_x: {bx:.9g}\nmag_bias_y: {by:.9g}\nmag_bias_z: {bz:.9g}")
    else:
        print(f"--ros-args -p mag_bias_x:={bx:.9g} -p mag_bias_y:={by:.9g} "
              f"-p mag_bias_z:={bz:.9g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

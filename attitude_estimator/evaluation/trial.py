"""One recording through our estimator and the peers, scored on equal terms, ROS-free.

:func:`evaluate_path` is what ``evaluate`` runs per input, serially or in a worker process
(:mod:`.jobs`): load (:mod:`attitude_estimator.data.loaders`), decimate, measure the
reference's lag behind the gyro (:mod:`.lag`), remove it where the reference is an estimate
(policy below), run :func:`~attitude_estimator.core.batch.estimate_batch` and every peer
(:mod:`.peers`, with the same :class:`~.peers.Treatment`), score them (:mod:`.metrics`).

Magnetometer: when the recording has one and ``use_mag`` is true (the default; ``--param
use_mag=false`` gives 6D), it goes to ``estimate_batch`` (stamps :func:`.peers.mag_seconds`,
field in T) and to the 9D peers (:data:`.peers.MAG_PEERS`: VQF), and the scores add BROAD's
heading and total RMSE (:mod:`.metrics`) for ours and for those peers.
It is a pure top-level function of picklable arguments, so any process pool or cluster
engine can map it over a list of files.

Lag policy (``Settings.reference_lag``):

* ``"auto"`` (default): the lag is measured on every recording with a reference and
  printed; it is **removed** (the reference shifted earlier by it,
  :func:`~attitude_estimator.data.reference.shift_reference`) only when the reference is an
  *estimate* from the same IMU (kind ``px4`` / ``estimate``: PX4's EKF2, an ``Imu``
  orientation such as MAVROS ``imu/data``) and the measurement is clear
  (:attr:`.lag.Lag.measurable`). Ground truth (BROAD's optical reference, motion capture) is
  never shifted: there the measured value is the IMU's own delay behind the truth, for
  choosing ``gyro_latency``.
* a number (s): that shift for every recording with a reference, whatever its kind
  (``0`` = none).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.loaders import DEFAULT_OPTIONS, LoadOptions, load_file
from attitude_estimator.data.recording import ESTIMATE_KINDS, Recording
from attitude_estimator.data.reference import shift_reference
from attitude_estimator.evaluation import metrics
from attitude_estimator.evaluation.lag import Lag, measure_lag
from attitude_estimator.evaluation.peers import Treatment, mag_seconds, run_peer, runs_9d

AUTO = "auto"
REFERENCE_KINDS = ("auto", "truth", "estimate")


@dataclasses.dataclass(frozen=True)
class Settings:
    """How every recording of one ``evaluate`` run is treated (picklable).

    Attributes:
        parameters: our estimator's parameters; their ``gyro_latency`` and ``gyro_sampling``
            are applied to every peer too.
        peers: peer names (:data:`attitude_estimator.evaluation.peers.PEERS`).
        options: which topics to read from bags (``options.progress`` must be ``None`` for
            worker processes).
        decimate: keep every ``decimate``-th IMU sample (1: all).
        reference_lag: ``"auto"`` or a shift in s (module doc).
        reference_kind: ``"auto"`` (as the loader says), ``"truth"`` or ``"estimate"``:
            overrides what the references are, for the lag policy and the roll/pitch
            columns.
    """

    parameters: EstimatorParameters = dataclasses.field(default_factory=EstimatorParameters)
    peers: tuple[str, ...] = ()
    options: LoadOptions = DEFAULT_OPTIONS
    decimate: int = 1
    reference_lag: str | float = AUTO
    reference_kind: str = "auto"

    @property
    def treatment(self) -> Treatment:
        """What the peers get (same prediction and sample timing as ours)."""
        return Treatment.of(self.parameters)


@dataclasses.dataclass
class TrialResult:
    """Outcome of one recording: estimates and scores of ours and of each peer.

    Attributes:
        recording: what was scored: decimated, its reference shifted by ``lag_removed``.
        estimate: (N, 4) our output as the estimator gives it (its ``world_frame``).
        estimate_enu: (N, 4) the same, sensor → ENU: what is scored.
        scores: our scores, ``None`` without a reference.
        seconds: time spent in ``estimate_batch``, s.
        peer_estimates, peer_scores: per peer, (N, 4) sensor → z-up world and its scores.
        lag: the measured lag of the reference behind the gyro (``None``: no reference or
            not enough data).
        lag_removed: the shift applied to the reference, s (0: none).
        mag_used: the magnetometer was fed to our estimator (and the 9D peers): scores
            carry heading and total RMSE.
    """

    recording: Recording
    estimate: np.ndarray
    estimate_enu: np.ndarray
    scores: metrics.TrialMetrics | None
    seconds: float
    peer_estimates: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    peer_scores: dict[str, metrics.TrialMetrics] = dataclasses.field(default_factory=dict)
    lag: Lag | None = None
    lag_removed: float = 0.0
    mag_used: bool = False


def magnetometer_input(recording: Recording, parameters: EstimatorParameters
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """``(mag_stamps (K,) s, mag (K, 3) T)`` for ``estimate_batch``, or ``None`` (6D): the
    recording has no magnetometer or ``parameters.use_mag`` is false."""
    if recording.mag is None or not parameters.use_mag:
        return None
    return mag_seconds(recording), np.asarray(recording.mag, dtype=np.float64)


def to_enu(estimate: np.ndarray, world_frame: str) -> np.ndarray:
    """(N, 4) sensor → ENU quaternions from the estimator's output in ``world_frame`` (one of
    :data:`attitude_estimator.core.frames.WORLD_FRAMES`): unchanged for ENU, ``r* ⊗ q``
    otherwise; NaN rows stay NaN."""
    from attitude_estimator.core.frames import world_frame as frame

    return frame(world_frame).orientations_to_enu(estimate)


def with_reference_kind(recording: Recording, reference_kind: str) -> Recording:
    """``recording`` with its kind overridden to ground truth (``"truth"``) or an estimate
    (``"estimate"``) where it is not already of that nature; ``"auto"`` keeps it."""
    if reference_kind == "auto" or recording.reference is None:
        return recording
    estimate = recording.kind in ESTIMATE_KINDS
    if reference_kind == "estimate" and not estimate:
        return dataclasses.replace(recording, kind="estimate")
    if reference_kind == "truth" and estimate:
        return dataclasses.replace(recording, kind="truth")
    return recording


def lag_to_remove(recording: Recording, lag: Lag | None, policy: str | float) -> float:
    """The shift of the reference, s, under ``policy`` (module doc)."""
    if recording.reference is None:
        return 0.0
    if policy != AUTO:
        return float(policy)
    if recording.reference_is_estimate and lag is not None and lag.measurable:
        return lag.seconds
    return 0.0


def evaluate_recording(recording: Recording, parameters: EstimatorParameters,
                       peers: list[str] | tuple[str, ...] = (),
                       reference_lag: str | float = 0.0) -> TrialResult:
    """Run our estimator (timed) and every peer on ``recording`` and score them, after
    measuring the reference's lag and shifting it by :func:`lag_to_remove`.

    The default ``reference_lag = 0`` scores against the reference as recorded (the lag is
    still measured); ``evaluate`` passes its ``--reference-lag`` (``"auto"``).
    """
    from attitude_estimator.core.batch import estimate_batch

    lag = (measure_lag(recording, parameters.gyro_sampling)
           if recording.reference is not None else None)
    removed = lag_to_remove(recording, lag, reference_lag)
    if removed:
        recording = shift_reference(recording, removed)
    mag = magnetometer_input(recording, parameters)
    mag_stamps, field = mag if mag is not None else (None, None)
    start = time.perf_counter()
    batch = estimate_batch(recording.stamps, recording.gyro, recording.accel, parameters,
                           mag_stamps, field)
    seconds = time.perf_counter() - start
    estimate = np.asarray(batch.quaternions, dtype=np.float64)
    enu = to_enu(estimate, parameters.world_frame)
    scored = recording.reference is not None
    nine = mag is not None
    result = TrialResult(recording, estimate, enu,
                         metrics.evaluate_trial(enu, recording, nine) if scored else None,
                         seconds, lag=lag, lag_removed=removed, mag_used=nine)
    treatment = Treatment.of(parameters)
    for name in peers:
        result.peer_estimates[name] = run_peer(name, recording, treatment, nine)
        if scored:
            result.peer_scores[name] = metrics.evaluate_trial(
                result.peer_estimates[name], recording, runs_9d(name, recording, nine))
    return result


def prepare(recording: Recording, settings: Settings) -> Recording:
    """``recording`` decimated and with its reference kind as ``settings`` say."""
    return with_reference_kind(recording.decimate(settings.decimate), settings.reference_kind)


def evaluate_path(path: str | Path, settings: Settings) -> TrialResult:
    """Load one file (or bag), prepare it and evaluate it (module doc).

    Raises:
        attitude_estimator.data.recording.LoadError: the input cannot be read.
        attitude_estimator.evaluation.peers.PeerError: a peer cannot run.
    """
    recording = prepare(load_file(path, settings.options), settings)
    return evaluate_recording(recording, settings.parameters, settings.peers,
                              settings.reference_lag)

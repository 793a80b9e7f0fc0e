"""Published 6D orientation filters run on the same recordings, for side-by-side comparison.

Each peer returns an (N, 4) quaternion (w, x, y, z) per IMU sample, **sensor → world with z up**
(the heading zero differs between peers; the inclination metric ignores heading). Conventions
checked at rest and under rotation (test/test_evaluate.py):

* ``vqf``: :class:`vqf.VQF` (Laidig & Seel 2023), causal, 6D (``updateBatch`` without
  magnetometer, default parameters); ``quat6D`` is sensor → z-up earth frame.
* ``fusion``: :class:`imufusion.Ahrs` (x-io Fusion), ``update_no_magnetometer``, library default
  settings (gain 0.5, no rejection) with the sample rate and the ENU convention; inputs in deg/s
  and g. Its quaternion is sensor → earth.
* ``madgwick``: :class:`ahrs.filters.Madgwick` (Madgwick 2010), IMU-only, its default gain
  0.033; its ``Q`` is sensor → earth (gravity reaction along +z), started from the first
  accelerometer sample.

They are an optional extra (``pip install 'attitude_estimator[bench]'``): each library is
imported only when its peer runs; a missing one raises :class:`PeerError`.

All peers assume the nominal sampling rate; samples with non-finite or zero readings are not
fed to them and repeat the previous estimate (NaN before the first), as our estimator does.

Fair comparison (:class:`Treatment`, the one place it is done): every peer gets what our
estimator does with its :class:`~attitude_estimator.core.parameters.EstimatorParameters`,

* the same **sample-timing convention** ``gyro_sampling``: ``"instantaneous"`` (our filter
  integrates the step ``t_{k−1} → t_k`` with the mean rate of both ends) feeds a peer the
  averaged rate ``ω̄_k = (ω_{k−1} + ω_k) / 2`` for sample ``k`` (``ω̄_0 = ω_0``);
  ``"interval_mean"`` (samples are already interval means) feeds ``ω_k`` as it is;
* the same **output prediction** ``τ = gyro_latency``: a peer's output ``q_k`` is reported
  as ``q_k ⊗ exp(½ (ω_k − b̂_k) τ)``, with ``ω_k`` the sample's own rate and ``b̂_k`` the
  peer's gyro-bias estimate where it exposes one (VQF's ``bias``), else zero.

``Treatment()`` (``τ = 0``, ``"interval_mean"``) runs the peers exactly as published.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording

STANDARD_GRAVITY = 9.80665  # m/s², to turn specific force into g for Fusion


class PeerError(Exception):
    """A peer cannot run (library missing or unusable input); one-line message."""


SAMPLING = ("instantaneous", "interval_mean")


@dataclass(frozen=True)
class Treatment:
    """What every peer gets so that it is compared on our estimator's terms (module doc).

    Attributes:
        latency: output prediction τ, s (``EstimatorParameters.gyro_latency``).
        sampling: ``"instantaneous"`` (peers fed ``(ω_{k−1} + ω_k) / 2``) or
            ``"interval_mean"`` (fed ``ω_k``) (``EstimatorParameters.gyro_sampling``).
    """

    latency: float = 0.0
    sampling: str = "interval_mean"
    interpolation: str = "linear"

    def __post_init__(self) -> None:
        if self.sampling not in SAMPLING:
            raise ValueError(f"sampling must be one of {', '.join(SAMPLING)}, "
                             f"got {self.sampling!r}")

    @classmethod
    def of(cls, parameters: object) -> Treatment:
        """The treatment matching ``parameters`` (an ``EstimatorParameters``)."""
        return cls(float(parameters.gyro_latency), str(parameters.gyro_sampling),
                   str(getattr(parameters, "gyro_interpolation", "linear")))

    def describe(self, peers: list[str]) -> str:
        """One line for under the table: what the peers were given."""
        with_bias = [p for p in peers if p in BIAS_PEERS]
        without = [p for p in peers if p not in BIAS_PEERS]
        bias = " and ".join(
            part for part in (f"b̂ = {', '.join(with_bias)}'s own bias estimate" if with_bias
                              else "", f"b̂ = 0 for {', '.join(without)}" if without else "")
            if part)
        feed = ("(ω_{k-1} + ω_k)/2 as sample k's rate" if self.sampling == "instantaneous"
                else "ω_k as it is")
        if self.sampling == "instantaneous" and self.interpolation == "parabolic":
            feed += " minus the same curvature term as ours (gyro_interpolation = parabolic)"
        return (f"peers, treated as ours: gyro_sampling = {self.sampling} (fed {feed}); "
                f"output predicted by gyro_latency = {self.latency * 1e3:g} ms, "
                f"q ⊗ exp(½ (ω_k − b̂) τ) with {bias}")

    def inputs(self, gyro: np.ndarray, stamps: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) rates to feed a peer from the (N, 3) fed samples' rates, rad/s: the interval
        mean our core integrates (with ``stamps`` (N,) s for the parabolic curvature term)."""
        if self.sampling == "interval_mean" or len(gyro) == 0:
            return gyro
        previous = np.vstack([gyro[:1], gyro[:-1]])
        mean = 0.5 * (previous + gyro)
        if self.interpolation == "parabolic" and stamps is not None and len(gyro) > 2:
            # as core/propagation.py: minus h² ω''/12 through the sample before, ω'' =
            # 2 (d_k − d_k−1)/(h_k + h_k−1), d = Δω/h, where the steps are regular (±25 %)
            h = np.diff(np.asarray(stamps, dtype=np.float64))
            with np.errstate(divide="ignore", invalid="ignore"):
                d = (gyro[1:] - gyro[:-1]) / h[:, None]
                c = h[1:] ** 2 / (6.0 * (h[1:] + h[:-1]))
            regular = (0.8 * h[:-1] < h[1:]) & (h[1:] < 1.25 * h[:-1])
            term = np.where(regular[:, None], c[:, None] * (d[1:] - d[:-1]), 0.0)
            mean[2:] -= np.nan_to_num(term)
        return np.ascontiguousarray(mean)

    def predict(self, q: np.ndarray, gyro: np.ndarray, bias: np.ndarray | None) -> np.ndarray:
        """(N, 4) ``q ⊗ exp(½ (ω − b̂) τ)`` of a peer's (N, 4) output, the samples' own rates
        ``gyro`` (N, 3) rad/s and its bias ``bias`` (N, 3) rad/s or ``None`` (zero)."""
        if self.latency == 0.0:
            return q
        rate = gyro if bias is None else gyro - bias
        return quat.normalise(quat.multiply(q, quat.exp(0.5 * rate * self.latency)))


def _require(module: str, peer: str) -> object:
    """Import ``module`` for ``peer``; PeerError naming the package to install if missing."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise PeerError(
            f"peer '{peer}' needs the '{module}' package: pip install 'attitude_estimator[bench]'"
        ) from None


def sample_period(recording: Recording) -> float:
    """Nominal sample period, s: ``1 / rate_hz``, else the median stamp difference."""
    if recording.rate_hz > 0.0:
        return 1.0 / recording.rate_hz
    steps = np.diff(recording.stamps)
    steps = steps[np.isfinite(steps) & (steps > 0.0)]
    if len(steps) == 0:
        raise PeerError(f"{recording.name}: cannot infer a sample rate from the stamps")
    return float(np.median(steps))


PEER_MODULES = {"vqf": "vqf", "fusion": "imufusion", "madgwick": "ahrs.filters"}
"""The library each peer imports."""


def check_available(names: list[str]) -> None:
    """Import every named peer's library now (fail before any work); raises :class:`PeerError`."""
    for name in names:
        if name not in PEER_MODULES:
            raise PeerError(f"unknown peer '{name}' (choose from {', '.join(PEER_MODULES)})")
        _require(PEER_MODULES[name], name)


PeerOutput = tuple[np.ndarray, np.ndarray | None]
"""(N, 4) quaternions (w, x, y, z) and (N, 3) gyro bias estimate rad/s, or ``None``."""


def _vqf(gyro: np.ndarray, accel: np.ndarray, period: float) -> PeerOutput:
    vqf = _require(PEER_MODULES["vqf"], "vqf")
    out = vqf.VQF(period).updateBatch(gyro, accel)
    return np.asarray(out["quat6D"]), np.asarray(out["bias"])


def _fusion(gyro: np.ndarray, accel: np.ndarray, period: float) -> PeerOutput:
    imufusion = _require(PEER_MODULES["fusion"], "fusion")
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(
        imufusion.AhrsSettings(sample_rate=1.0 / period, convention=imufusion.CONVENTION_ENU)
    )
    gyro_dps = np.ascontiguousarray(np.degrees(gyro))
    accel_g = np.ascontiguousarray(accel / STANDARD_GRAVITY)
    out = np.empty((len(gyro), 4))
    update, get = ahrs.update_no_magnetometer, ahrs.get_quaternion
    for k in range(len(gyro)):  # the library has no batch call
        update(gyro_dps[k], accel_g[k])
        out[k] = get()
    return out, None


def _madgwick(gyro: np.ndarray, accel: np.ndarray, period: float) -> PeerOutput:
    filters = _require(PEER_MODULES["madgwick"], "madgwick")
    return np.asarray(filters.Madgwick(gyr=gyro, acc=accel, Dt=period).Q), None


PEERS: dict[str, Callable[[np.ndarray, np.ndarray, float], PeerOutput]] = {
    "vqf": _vqf,
    "fusion": _fusion,
    "madgwick": _madgwick,
}
"""Peer name → ``(gyro (N, 3) rad/s, accel (N, 3) m/s², period s) → PeerOutput``."""
BIAS_PEERS = frozenset({"vqf"})
"""Peers that expose a gyro-bias estimate (used in the output prediction)."""


def run_peer(name: str, recording: Recording, treatment: Treatment = Treatment()
             ) -> np.ndarray:
    """Run peer ``name`` on ``recording`` with ``treatment`` (default: as published); returns
    (N, 4) quaternions (w, x, y, z).

    Raises:
        PeerError: unknown peer, library missing, or no usable sample.
    """
    if name not in PEERS:
        raise PeerError(f"unknown peer '{name}' (choose from {', '.join(PEERS)})")
    gyro = np.asarray(recording.gyro, dtype=np.float64)
    accel = np.asarray(recording.accel, dtype=np.float64)
    usable = (
        np.all(np.isfinite(gyro), axis=1)
        & np.all(np.isfinite(accel), axis=1)
        & (np.einsum("ij,ij->i", accel, accel) > 0.0)
    )
    if not usable.any():
        raise PeerError(f"{recording.name}: no usable IMU sample for peer '{name}'")
    period = sample_period(recording)
    rates = np.ascontiguousarray(gyro[usable])
    stamps = np.asarray(recording.stamps, dtype=np.float64)[usable]
    q, bias = PEERS[name](treatment.inputs(rates, stamps), np.ascontiguousarray(accel[usable]),
                          period)
    fed = treatment.predict(np.asarray(q, dtype=np.float64), rates, bias)
    # Scatter back; unusable samples repeat the last estimate (NaN before the first).
    position = np.cumsum(usable) - 1  # index into `fed` of the latest usable sample
    out = np.full((len(gyro), 4), np.nan)
    has_estimate = position >= 0
    out[has_estimate] = fed[position[has_estimate]]
    return out

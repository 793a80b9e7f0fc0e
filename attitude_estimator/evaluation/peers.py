"""Published orientation filters run on the same recordings, for side-by-side comparison.

Each peer returns an (N, 4) quaternion (w, x, y, z) per IMU sample, **sensor → world with z up**
(in 6D the heading zero differs between peers; the inclination metric ignores heading).
Conventions checked at rest and under rotation (test/test_evaluate.py, test/test_peers.py):

* ``vqf``: :class:`vqf.VQF` (Laidig & Seel 2023), causal, default parameters. 6D
  (``updateBatch`` without magnetometer, ``quat6D``, sensor → z-up earth frame) unless it is
  given the magnetometer (``run_peer(..., use_mag=True)`` on a recording with one, as
  ``evaluate`` does when our estimator uses it): then 9D, ``quat9D`` (= ``getQuat9D()``),
  sensor → ENU with ``y`` = magnetic north, like ours (:func:`magnetometer_rows` says how the
  field is fed).
* ``fusion``: :class:`imufusion.Ahrs` (x-io Fusion), ``update_no_magnetometer``, library default
  settings (gain 0.5, no rejection) with the sample rate and the ENU convention; inputs in deg/s
  and g. Its quaternion is sensor → earth.
* ``madgwick``: :class:`ahrs.filters.Madgwick` (Madgwick 2010), IMU-only, its default gain
  0.033; its ``Q`` is sensor → earth (gravity reaction along +z), started from the first
  accelerometer sample.

``fusion`` and ``madgwick`` always stay 6D (never given the magnetometer; :data:`MAG_PEERS`).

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

* in 9D the same **magnetometer calibration and output heading**: the field fed minus our
  hard-iron offset ``(mag_bias_x, mag_bias_y, mag_bias_z)`` (T), and the output turned to our
  state's world frame (``y`` = true north) by the declination D, ``q_z(−D) ⊗ q``, then by
  ``yaw_offset`` as our output is (``WorldFrame.turned``, seen in ENU); all identities at
  the defaults 0.

``Treatment()`` (``τ = 0``, ``"interval_mean"``) runs the peers exactly as published.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from attitude_estimator.core import quaternion as quat
from attitude_estimator.data.recording import Recording
from attitude_estimator.data.ros_convention import nanoseconds_to_seconds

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
        interpolation: ``gyro_interpolation`` (``"parabolic"``: the curvature term too).
        coning: ``gyro_coning`` (the second-order term ``(Δt/12) ω_{k−1} × ω_k`` too).
        mag_bias: hard-iron offset subtracted from the field fed to 9D peers, T.
        declination: D, rad, positive east: 9D outputs turned by ``q_z(−D)``.
        yaw_offset, world_frame: our output-frame turn, applied to 9D outputs alike.
    """

    latency: float = 0.0
    sampling: str = "interval_mean"
    interpolation: str = "linear"
    coning: bool = False
    mag_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    declination: float = 0.0
    yaw_offset: float = 0.0
    world_frame: str = "enu"

    def __post_init__(self) -> None:
        if self.sampling not in SAMPLING:
            raise ValueError(f"sampling must be one of {', '.join(SAMPLING)}, "
                             f"got {self.sampling!r}")

    @classmethod
    def of(cls, parameters: object) -> Treatment:
        """The treatment matching ``parameters`` (an ``EstimatorParameters``)."""
        return cls(float(parameters.gyro_latency), str(parameters.gyro_sampling),
                   str(getattr(parameters, "gyro_interpolation", "linear")),
                   bool(getattr(parameters, "gyro_coning", False)),
                   tuple(float(getattr(parameters, f"mag_bias_{a}", 0.0)) for a in "xyz"),
                   float(getattr(parameters, "declination", 0.0)),
                   float(getattr(parameters, "yaw_offset", 0.0)),
                   str(getattr(parameters, "world_frame", "enu")))

    def describe(self, peers: list[str], mag: bool = False) -> str:
        """One line for under the table: what the peers were given (``mag``: the run gave the
        magnetometer to the :data:`MAG_PEERS` where the recording has one)."""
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
        if self.coning:
            feed += " plus the same coning term, (Δt/12) ω_{k-1} × ω_k (gyro_coning)"
        line = (f"peers, treated as ours: gyro_sampling = {self.sampling} (fed {feed}); "
                f"output predicted by gyro_latency = {self.latency * 1e3:g} ms, "
                f"q ⊗ exp(½ (ω_k − b̂) τ) with {bias}")
        if mag:
            nine = [p for p in peers if p in MAG_PEERS]
            six = [p for p in peers if p not in MAG_PEERS]
            if nine:
                line += (f"; {', '.join(nine)} 9D where the magnetometer was used: each "
                         "magnetometer sample fed at the first IMU sample at or after its "
                         "stamp (core.batch.interleave's matching), minus mag_bias_*, output "
                         "turned by declination and yaw_offset")
            if six:
                line += f"; {', '.join(six)} 6D (no magnetometer)"
        return line

    def calibrate(self, mag: np.ndarray) -> np.ndarray:
        """(K, 3) field minus the hard-iron offset, T."""
        return mag - np.asarray(self.mag_bias, dtype=np.float64)

    def to_output_frame(self, q: np.ndarray) -> np.ndarray:
        """(N, 4) a 9D peer's ENU output (``y`` = magnetic north) as ours is scored: turned
        to true north, ``q_z(−D) ⊗ q`` (D = declination, rad, positive east), then by
        ``yaw_offset`` ψ₀ as our output frame is: ``r* ⊗ r_ψ₀ ⊗ q`` with ``r`` the
        ``world_frame`` and ``r_ψ₀`` = ``r`` turned by ψ₀ (in ENU simply ``q_z(ψ₀) ⊗ q``)."""
        if self.declination != 0.0:
            turn = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), -self.declination)
            q = quat.multiply(np.tile(turn, (len(q), 1)), q)
        if self.yaw_offset != 0.0:
            from attitude_estimator.core.frames import world_frame

            frame = world_frame(self.world_frame)
            q = frame.orientations_to_enu(frame.turned(self.yaw_offset).orientations(q))
        return q

    def inputs(self, gyro: np.ndarray, stamps: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) rates to feed a peer from the (N, 3) fed samples' rates, rad/s: the rate
        whose step rotation is our core's (with ``stamps`` (N,) s for the parabolic curvature
        term and the coning term; peers subtract their own bias, so the coning term is of the
        raw rates: it differs from ours by (Δt/12) b × (ω_k − ω_{k−1}), a few 1e-5 rad/s at
        most for BROAD's ≈ 0.01 rad/s biases)."""
        rates = self._mean_rates(gyro, stamps)
        if self.coning and stamps is not None and len(gyro) > 1:
            h = np.diff(np.asarray(stamps, dtype=np.float64))
            rates = rates.copy()
            rates[1:] += (h / 12.0)[:, None] * np.cross(gyro[:-1], gyro[1:])
        return np.ascontiguousarray(rates)

    def _mean_rates(self, gyro: np.ndarray, stamps: np.ndarray | None) -> np.ndarray:
        """The interval's mean rate our core integrates for each sample (see :meth:`inputs`)."""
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
        return mean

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


MICROTESLA = 1e6  # µT per T: VQF takes "arbitrary units"; fed as BROAD records it (µT)


def _vqf9d(gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray, period: float,
           mag_period: float) -> PeerOutput:
    """VQF 9D: ``updateBatch(gyr, acc, mag)`` runs ``update(gyr_k, acc_k, mag_k)`` and
    ``getQuat9D()`` per sample in compiled code; rows of zeros (no magnetometer sample at
    that IMU sample) are skipped by VQF's ``updateMag`` ("ignore [0 0 0] samples", vqf.cpp),
    so those samples are 6D updates, as ``update(gyr_k, acc_k)``."""
    vqf = _require(PEER_MODULES["vqf"], "vqf")
    out = vqf.VQF(period, -1.0, mag_period).updateBatch(gyro, accel, mag)
    return np.asarray(out["quat9D"]), np.asarray(out["bias"])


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
MAG_PEERS: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray, float, float], PeerOutput]
                ] = {"vqf": _vqf9d}
"""Peers run in 9D when given the magnetometer: ``(gyro (N, 3) rad/s, accel (N, 3) m/s²,
mag (N, 3) µT per fed sample (zeros: none), period s, magnetometer period s) → PeerOutput``.
The others stay 6D."""


def mag_seconds(recording: Recording) -> np.ndarray:
    """(K,) magnetometer stamps, s: ``recording.stamps`` when sampled with the IMU, else
    ``mag_stamps_ns`` converted as the node converts stamps (what ``evaluate`` gives
    ``estimate_batch``)."""
    if recording.mag_stamps_ns is None:
        return np.asarray(recording.stamps, dtype=np.float64)
    return np.asarray(nanoseconds_to_seconds(int(t) for t in recording.mag_stamps_ns),
                      dtype=np.float64)


def magnetometer_rows(fed_stamps: np.ndarray, mag_stamps: np.ndarray, mag: np.ndarray
                      ) -> np.ndarray:
    """(N, 3) magnetometer input per fed IMU sample: each magnetometer sample ``j`` goes to
    the first fed IMU sample at or after its stamp, ``k = min{k : t_k ≥ s_j}`` (the sample
    :func:`attitude_estimator.core.batch.interleave` matches it with; VQF's ``update`` then
    uses it after that sample's gyro and accelerometer step, where on equal stamps our
    estimator does too); the latest one if several land on one sample; none after the last
    sample. Non-finite fields are dropped; rows without a sample are zeros.

    Args:
        fed_stamps: (N,) stamps of the IMU samples fed to the peer, s, non-decreasing.
        mag_stamps: (K,) magnetometer stamps, s, in input order.
        mag: (K, 3) field (any unit).
    """
    rows = np.zeros((len(fed_stamps), 3))
    ok = np.all(np.isfinite(mag), axis=1) & np.isfinite(mag_stamps)
    k = np.searchsorted(fed_stamps, mag_stamps[ok], side="left")
    values = mag[ok]
    inside = k < len(fed_stamps)
    k, values = k[inside], values[inside]
    last = len(k) - 1 - np.unique(k[::-1], return_index=True)[1]  # the latest per sample
    rows[k[last]] = values[last]
    return rows


def _mag_period(mag_stamps: np.ndarray, period: float, with_imu: bool) -> float:
    """The magnetometer's sampling period for VQF, s: the IMU's when sampled with it, else the
    median positive stamp step."""
    steps = np.diff(mag_stamps)
    steps = steps[np.isfinite(steps) & (steps > 0.0)]
    return period if with_imu or len(steps) == 0 else float(np.median(steps))


def run_peer(name: str, recording: Recording, treatment: Treatment = Treatment(),
             use_mag: bool = False) -> np.ndarray:
    """Run peer ``name`` on ``recording`` with ``treatment`` (default: as published); returns
    (N, 4) quaternions (w, x, y, z). With ``use_mag``, a :data:`MAG_PEERS` peer on a recording
    with a magnetometer runs in 9D (:func:`magnetometer_rows`); see :func:`runs_9d`.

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
    inputs, fed_accel = treatment.inputs(rates, stamps), np.ascontiguousarray(accel[usable])
    if runs_9d(name, recording, use_mag):
        mag_stamps = mag_seconds(recording)
        field = treatment.calibrate(np.asarray(recording.mag, dtype=np.float64)) * MICROTESLA
        rows = magnetometer_rows(stamps, mag_stamps, field)
        q, bias = MAG_PEERS[name](inputs, fed_accel, rows, period, _mag_period(
            mag_stamps, period, recording.mag_stamps_ns is None))
        q = treatment.to_output_frame(np.asarray(q, dtype=np.float64))
    else:
        q, bias = PEERS[name](inputs, fed_accel, period)
    fed = treatment.predict(np.asarray(q, dtype=np.float64), rates, bias)
    # Scatter back; unusable samples repeat the last estimate (NaN before the first).
    position = np.cumsum(usable) - 1  # index into `fed` of the latest usable sample
    out = np.full((len(gyro), 4), np.nan)
    has_estimate = position >= 0
    out[has_estimate] = fed[position[has_estimate]]
    return out


def runs_9d(name: str, recording: Recording, use_mag: bool) -> bool:
    """True if peer ``name`` runs in 9D: asked to (``use_mag``), it can (:data:`MAG_PEERS`)
    and the recording has a magnetometer."""
    return use_mag and name in MAG_PEERS and recording.mag is not None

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
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from attitude_estimator.data.recording import Recording

STANDARD_GRAVITY = 9.80665  # m/s², to turn specific force into g for Fusion


class PeerError(Exception):
    """A peer cannot run (library missing or unusable input); one-line message."""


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


def _vqf(gyro: np.ndarray, accel: np.ndarray, period: float) -> np.ndarray:
    vqf = _require(PEER_MODULES["vqf"], "vqf")
    return np.asarray(vqf.VQF(period).updateBatch(gyro, accel)["quat6D"])


def _fusion(gyro: np.ndarray, accel: np.ndarray, period: float) -> np.ndarray:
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
    return out


def _madgwick(gyro: np.ndarray, accel: np.ndarray, period: float) -> np.ndarray:
    filters = _require(PEER_MODULES["madgwick"], "madgwick")
    return np.asarray(filters.Madgwick(gyr=gyro, acc=accel, Dt=period).Q)


PEERS: dict[str, Callable[[np.ndarray, np.ndarray, float], np.ndarray]] = {
    "vqf": _vqf,
    "fusion": _fusion,
    "madgwick": _madgwick,
}


def run_peer(name: str, recording: Recording) -> np.ndarray:
    """Run peer ``name`` on ``recording``; returns (N, 4) quaternions (w, x, y, z).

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
    fed = PEERS[name](
        np.ascontiguousarray(gyro[usable]), np.ascontiguousarray(accel[usable]), period
    )
    # Scatter back; unusable samples repeat the last estimate (NaN before the first).
    position = np.cumsum(usable) - 1  # index into `fed` of the latest usable sample
    out = np.full((len(gyro), 4), np.nan)
    has_estimate = position >= 0
    out[has_estimate] = fed[position[has_estimate]]
    return out

"""The estimates CSV: one orientation estimate per row, written by ``evaluate --estimates`` and
by ``capture``, read back by :func:`read_estimates`. ROS-free.

Format: the header ``t,qw,qx,qy,qz``, then per estimate the stamp ``t`` in seconds as decimal
text and the quaternion (w, x, y, z), sensor → world. Two writers, two precisions:

* :func:`write_estimates` (``evaluate``): ``t`` with 9 decimals (``%.9f`` of the float
  seconds), the quaternion with 10 (``%.10f``; ``nan`` before the first estimate); lines end
  in ``\\n``. Stable text, so runs can be compared with ``cmp``.
* :class:`EstimatesWriter` (``capture``): ``t`` exactly as ``sec.nanosec`` (9 digits after the
  point), the quaternion as ``repr`` floats, so the file round-trips every bit; lines end in
  ``\\r\\n`` (Python's ``csv`` default).

:func:`read_estimates` reads both into integer-nanosecond stamps and (M, 4) quaternions.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from attitude_estimator.data.recording import LoadError
from attitude_estimator.data.ros_convention import stamp_to_nanoseconds

HEADER = ("t", "qw", "qx", "qy", "qz")
NANOSECOND_DIGITS = 9


class EstimatesCsvError(LoadError):
    """An estimates CSV cannot be read; one-line message naming the file."""


def write_estimates(path: str | Path, stamps: np.ndarray, quaternions: np.ndarray) -> Path:
    """Write ``stamps`` (N,) s and ``quaternions`` (N, 4) (w, x, y, z) as ``evaluate`` does."""
    path = Path(path)
    table = np.column_stack([stamps, quaternions])
    np.savetxt(path, table, delimiter=",", header=",".join(HEADER), comments="",
               fmt=["%.9f", "%.10f", "%.10f", "%.10f", "%.10f"])
    return path


def _stamp_text(sec: int, nanosec: int) -> str:
    """``builtin_interfaces/Time`` as exact decimal seconds: ``sec.nnnnnnnnn``."""
    return f"{sec}.{nanosec:0{NANOSECOND_DIGITS}d}"


def _parse_stamp(text: str) -> tuple[int, int]:
    """Decimal seconds text (``12.5``, ``12.000000001``) → ``(sec, nanosec)``, truncated to ns."""
    sec, _, fraction = text.strip().partition(".")
    if not sec.isdigit() or (fraction and not fraction.isdigit()):
        raise ValueError(f"not a stamp: {text!r}")
    return int(sec), int(fraction.ljust(NANOSECOND_DIGITS, "0")[:NANOSECOND_DIGITS])


class EstimatesWriter:
    """Writes an estimates CSV row by row, exactly (``capture``); use as a context manager or
    call :meth:`close`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = self.path.open("w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(HEADER)

    def write(self, sec: int, nanosec: int, wxyz: tuple[float, float, float, float]) -> None:
        """One row: stamp ``(sec, nanosec)``, quaternion (w, x, y, z)."""
        self._writer.writerow([_stamp_text(sec, nanosec)] + [repr(float(v)) for v in wxyz])

    def close(self) -> None:
        """Flush and close the file."""
        self._file.close()

    def __enter__(self) -> EstimatesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_estimates(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read an estimates CSV → (stamps (M,) int64 ns, quaternions (M, 4) w, x, y, z).

    Raises:
        EstimatesCsvError: unreadable file, wrong header, malformed row.
    """
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as error:
        raise EstimatesCsvError(f"{path}: cannot read ({error.strerror})") from None
    if not rows or tuple(rows[0]) != HEADER:
        raise EstimatesCsvError(
            f"{path}: not an estimates CSV (header must be {','.join(HEADER)})")
    try:
        if any(len(r) != len(HEADER) for r in rows[1:]):
            raise ValueError("wrong number of columns")
        ns = [stamp_to_nanoseconds(*_parse_stamp(r[0])) for r in rows[1:]]
        q = [[float(v) for v in r[1:]] for r in rows[1:]]
    except ValueError:
        raise EstimatesCsvError(f"{path}: malformed row") from None
    return np.asarray(ns, dtype=np.int64), np.asarray(q, dtype=np.float64).reshape(-1, 4)

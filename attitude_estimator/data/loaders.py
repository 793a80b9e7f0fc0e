"""The one registry of recording formats: file kind → loader, used by ``evaluate`` and ``convert``.

ROS-free. :data:`FORMATS` lists every format the tools read, one module each:

=========== ===================================================== ==============================
format      what                                                  loader
=========== ===================================================== ==============================
``broad``   BROAD benchmark trial, ``.hdf5`` / ``.h5``            :func:`.broad.load_broad`
``rosbag2`` bag folder with ``metadata.yaml``, ``.mcap``, ``.db3`` :func:`.bags.load_bag`
``px4``     PX4 flight log, ``.ulg``                              :func:`.px4.load_px4`
=========== ===================================================== ==============================

A new source format is one module with a ``load_<format>(path) -> Recording`` that raises
:class:`~attitude_estimator.data.recording.LoadError`, plus one :class:`Format` entry here.

:func:`load_file` reads one file (or bag folder); :func:`load` also takes a folder and reads
every member it recognises. Every failure is a :class:`LoadError` whose message is one line
naming the file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from attitude_estimator.data import broad, px4
from attitude_estimator.data.bags import is_bag, load_bag
from attitude_estimator.data.broad import load_broad
from attitude_estimator.data.px4 import load_px4
from attitude_estimator.data.recording import LoadError, Recording


def _has_suffix(suffixes: tuple[str, ...]) -> Callable[[Path], bool]:
    """``path → True`` for an existing file whose suffix (any case) is one of ``suffixes``."""
    return lambda path: path.is_file() and path.suffix.lower() in suffixes


@dataclass(frozen=True)
class Format:
    """One readable file format.

    Attributes:
        name: short name (``"broad"``, ``"rosbag2"``, ``"px4"``).
        description: what a file of it is, for messages.
        matches: ``path → True`` if the path is a file (or bag folder) of this format.
        load: ``path → Recording``; raises :class:`LoadError`.
    """

    name: str
    description: str
    matches: Callable[[Path], bool]
    load: Callable[[Path], Recording]


FORMATS: tuple[Format, ...] = (
    Format("broad", "BROAD .hdf5 trial", _has_suffix(broad.SUFFIXES), load_broad),
    Format("rosbag2", "rosbag2 bag", is_bag, load_bag),
    Format("px4", "PX4 .ulg log", _has_suffix(px4.SUFFIXES), load_px4),
)
"""Every format the tools read, in the order a path is tried."""

DESCRIPTION = ", ".join(f.description for f in FORMATS)
"""The readable formats, as one line of text for help and error messages."""


def format_of(path: str | Path) -> Format | None:
    """The :class:`Format` of an existing file or bag folder, ``None`` if none matches."""
    path = Path(path)
    return next((f for f in FORMATS if f.matches(path)), None)


def load_file(path: str | Path) -> Recording:
    """Read one file (or bag folder) of any format in :data:`FORMATS`.

    Raises:
        LoadError: missing path, unknown format, unreadable or corrupt file, the format's
            library not installed.
    """
    path = Path(path)
    if not path.exists():
        raise LoadError(f"{path}: no such file or directory")
    file_format = format_of(path)
    if file_format is None:
        raise LoadError(f"{path}: not a {DESCRIPTION.replace(', ', ' or ')}")
    try:
        return file_format.load(path)
    except ImportError as error:
        raise LoadError(f"{path}: cannot read a {file_format.description} ({error})") from None


def load(path: str | Path) -> list[Recording]:
    """Load one file or bag, or every file and bag in a folder (sorted by name; other members
    are skipped).

    Raises:
        LoadError: as :func:`load_file`, or a folder holding nothing readable.
    """
    path = Path(path)
    if path.is_dir() and format_of(path) is None:
        members = sorted(p for p in path.iterdir() if format_of(p) is not None)
        if not members:
            raise LoadError(f"{path}: folder holds no {DESCRIPTION}")
        return [load_file(member) for member in members]
    return [load_file(path)]

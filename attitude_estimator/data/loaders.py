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
:class:`~attitude_estimator.data.recording.LoadError`, plus one :class:`Format` entry here
(its loader takes the path and the :class:`LoadOptions`).

:func:`load_file` reads one file (or bag folder); :func:`load` also takes a folder and reads
every member it recognises (:func:`expand` lists them). :class:`LoadOptions` choose the topics
of a bag (the other formats have fixed streams and ignore them). Every failure is a
:class:`LoadError` whose message is one line naming the file.
"""

from __future__ import annotations

import argparse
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
class LoadOptions:
    """Which streams to read where a file holds several (rosbag2 bags; ignored otherwise).

    Attributes:
        imu_topic: ``sensor_msgs/msg/Imu`` topic of the IMU samples.
        reference_topic: orientation topic of the reference (see :mod:`.bags`).
        mag_topic: ``sensor_msgs/msg/MagneticField`` topic of the magnetometer.
        progress: called now and then with (messages read since its last call, messages in
            all) while a bag is read.

    ``None`` everywhere: the defaults of :func:`attitude_estimator.data.bags.load_bag`.
    """

    imu_topic: str | None = None
    reference_topic: str | None = None
    mag_topic: str | None = None
    progress: Callable[[int, int], None] | None = None


DEFAULT_OPTIONS = LoadOptions()
"""Every stream at its default."""


def _bag(path: Path, options: LoadOptions) -> Recording:
    return load_bag(path, options.imu_topic, options.reference_topic, options.mag_topic,
                    options.progress)


@dataclass(frozen=True)
class Format:
    """One readable file format.

    Attributes:
        name: short name (``"broad"``, ``"rosbag2"``, ``"px4"``).
        description: what a file of it is, for messages.
        matches: ``path → True`` if the path is a file (or bag folder) of this format.
        load: ``(path, options) → Recording``; raises :class:`LoadError`.
    """

    name: str
    description: str
    matches: Callable[[Path], bool]
    load: Callable[[Path, LoadOptions], Recording]


FORMATS: tuple[Format, ...] = (
    Format("broad", "BROAD .hdf5 trial", _has_suffix(broad.SUFFIXES),
           lambda path, _: load_broad(path)),
    Format("rosbag2", "rosbag2 bag", is_bag, _bag),
    Format("px4", "PX4 .ulg log", _has_suffix(px4.SUFFIXES), lambda path, _: load_px4(path)),
)
"""Every format the tools read, in the order a path is tried."""

DESCRIPTION = ", ".join(f.description for f in FORMATS)
"""The readable formats, as one line of text for help and error messages."""


def format_of(path: str | Path) -> Format | None:
    """The :class:`Format` of an existing file or bag folder, ``None`` if none matches."""
    path = Path(path)
    return next((f for f in FORMATS if f.matches(path)), None)


def load_file(path: str | Path, options: LoadOptions = DEFAULT_OPTIONS) -> Recording:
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
        return file_format.load(path, options)
    except ImportError as error:
        raise LoadError(f"{path}: cannot read a {file_format.description} ({error})") from None


def expand(path: str | Path) -> list[Path]:
    """The recordings a path names: itself, or for a folder that is not a bag every member
    of a known format (sorted by name; other members are skipped). A missing path is kept
    (:func:`load_file` reports it).

    Raises:
        LoadError: a folder holding nothing readable.
    """
    path = Path(path)
    if path.is_dir() and format_of(path) is None:
        members = sorted(p for p in path.iterdir() if format_of(p) is not None)
        if not members:
            raise LoadError(f"{path}: folder holds no {DESCRIPTION}")
        return members
    return [path]


def load(path: str | Path, options: LoadOptions = DEFAULT_OPTIONS) -> list[Recording]:
    """Load one file or bag, or every file and bag in a folder (:func:`expand`).

    Raises:
        LoadError: as :func:`load_file`, or a folder holding nothing readable.
    """
    return [load_file(member, options) for member in expand(path)]


def add_topic_arguments(parser: argparse.ArgumentParser, reference: bool = True) -> None:
    """``--imu-topic``, ``--reference-topic`` (if ``reference``) and ``--mag-topic``: the
    topics of a bag (:mod:`.bags`), shared by every tool that reads bags."""
    parser.add_argument("--imu-topic", metavar="TOPIC",
                        help="bags: the sensor_msgs/Imu topic of the IMU (default /imu/data_raw, "
                             "else the only Imu topic, else the only */data_raw one)")
    if reference:
        parser.add_argument("--reference-topic", metavar="TOPIC",
                            help="bags: the reference orientation: QuaternionStamped, "
                                 "PoseStamped, Odometry or an Imu's orientation "
                                 "(default /ground_truth/attitude)")
    parser.add_argument("--mag-topic", metavar="TOPIC",
                        help="bags: the sensor_msgs/MagneticField topic (default /imu/mag, "
                             "else the only one): the 9D heading, unless use_mag is false")


def topic_options(args: argparse.Namespace,
                  progress: Callable[[int, int], None] | None = None) -> LoadOptions:
    """The :class:`LoadOptions` of parsed :func:`add_topic_arguments`."""
    return LoadOptions(args.imu_topic, getattr(args, "reference_topic", None), args.mag_topic,
                       progress)

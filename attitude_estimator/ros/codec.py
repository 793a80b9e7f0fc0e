"""Raw CDR encode/decode of ``sensor_msgs/Imu``, ``geometry_msgs/QuaternionStamped`` and
(decode only) ``sensor_msgs/MagneticField``.

ROS-free (plain :mod:`struct`), so the node can take and publish serialised bytes and skip
rclpy's Python message conversion, which costs more than the whole filter update.

Wire format (OMG CDR / XCDR1 as produced by rmw_fastrtps and rmw_cyclonedds):

* 4-byte encapsulation header: ``00 01 00 00`` little endian (``00 00 ..`` big endian);
* every primitive is aligned to its own size, counted from the end of that header
  (absolute offset 4);
* ``std_msgs/Header``: ``stamp.sec`` int32, ``stamp.nanosec`` uint32, ``frame_id`` string =
  uint32 length *including* the terminating NUL, then the bytes and the NUL;
* then padding to the next multiple of 8 and the float64 fields in declaration order. For
  ``Imu``: orientation (x, y, z, w), orientation_covariance[9], angular_velocity (x, y, z),
  angular_velocity_covariance[9], linear_acceleration (x, y, z),
  linear_acceleration_covariance[9] = 37 doubles. For ``QuaternionStamped``: x, y, z, w.

Padding bytes carry no information (rclpy leaves them uninitialised); the encoders write zeros.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
ENCAPSULATION_BE = b"\x00\x00\x00\x00"
_HEADER_OFFSET = 4  # CDR alignment counts from here
IMU_DOUBLES = 37

# Offsets (in doubles) of the Imu fields inside the 37-double block.
ORIENTATION = 0
ORIENTATION_COVARIANCE = 4
ANGULAR_VELOCITY = 13
ANGULAR_VELOCITY_COVARIANCE = 16
LINEAR_ACCELERATION = 25
LINEAR_ACCELERATION_COVARIANCE = 28

_STAMP = {"<": struct.Struct("<iII"), ">": struct.Struct(">iII")}  # sec, nanosec, strlen
_IMU_BLOCK = {"<": struct.Struct("<37d"), ">": struct.Struct(">37d")}
# angular_velocity (3), angular_velocity_covariance[0], skip 8 doubles, linear_acceleration (3)
_IMU_USED = {"<": struct.Struct("<4d64x3d"), ">": struct.Struct(">4d64x3d")}
_ORIENTATION_BLOCK = struct.Struct(f"<{ANGULAR_VELOCITY}d")  # orientation + its covariance


class CodecError(ValueError):
    """The bytes are not a well-formed serialised message of the expected type."""


class ImuSample(NamedTuple):
    """The part of an Imu message the filter needs, decoded in one ``unpack_from``.

    ``gyro``/``accel`` in rad/s and m/s²; ``gyro_cov0`` is angular_velocity_covariance[0]
    (-1 means "no gyro" per the message definition); ``data_offset`` is where the 37-double
    block starts, so an output Imu can be spliced from the input bytes.
    """

    sec: int
    nanosec: int
    frame_id: str
    gx: float
    gy: float
    gz: float
    gyro_cov0: float
    ax: float
    ay: float
    az: float
    data_offset: int


class Imu(NamedTuple):
    """Every field of a ``sensor_msgs/Imu`` (quaternion in ROS order x, y, z, w)."""

    sec: int
    nanosec: int
    frame_id: str
    orientation: tuple[float, ...]
    orientation_covariance: tuple[float, ...]
    angular_velocity: tuple[float, ...]
    angular_velocity_covariance: tuple[float, ...]
    linear_acceleration: tuple[float, ...]
    linear_acceleration_covariance: tuple[float, ...]


MAX_FRAME_ID = 4096
"""Bytes (incl. NUL) above which a frame_id length field is taken as corrupt rather than as
the start of a truncated message."""


def _endianness(buf: bytes) -> str:
    if len(buf) >= 2 and buf[0] == 0 and buf[1] > 1:
        raise CodecError(f"unsupported CDR encapsulation {buf[:2].hex()}")
    if len(buf) >= 1 and buf[0] != 0:
        raise CodecError(f"not a CDR buffer (unknown encapsulation {buf[:2].hex()})")
    if len(buf) < 16:
        raise CodecError(f"truncated: {len(buf)} bytes, shorter than the 16 bytes of "
                         "encapsulation, stamp and frame_id length")
    return "<" if buf[1] == 1 else ">"


def _header(buf: bytes, order: str) -> tuple[int, int, str, int]:
    """Decode ``std_msgs/Header``: (sec, nanosec, frame_id, offset of the 8-aligned data)."""
    sec, nanosec, length = _STAMP[order].unpack_from(buf, 4)
    if length < 1 or length > MAX_FRAME_ID:
        raise CodecError(f"bad frame_id length {length}")
    if 16 + length > len(buf):
        raise CodecError(f"truncated: {len(buf)} bytes, its frame_id alone ends at byte "
                         f"{16 + length}")
    end = 16 + length  # one past the NUL
    frame_id = buf[16 : end - 1].decode("utf-8", "replace")
    data = end + (-(end - _HEADER_OFFSET) % 8)
    return sec, nanosec, frame_id, data


def _complete_header(buf: bytes, doubles: int, what: str) -> tuple[str, int, int, str, int]:
    """Byte order, ``(sec, nanosec, frame_id)`` and the offset of the float64 block of a
    message ``what`` (``"an Imu"``) whose header is followed by ``doubles`` float64; raises
    :class:`CodecError` if ``buf`` is not that (also if it ends before the block does)."""
    order = _endianness(buf)
    sec, nanosec, frame_id, data = _header(buf, order)
    size = data + 8 * doubles
    if size > len(buf):
        raise CodecError(f"truncated: {len(buf)} bytes, {what} with this frame_id has {size}")
    return order, sec, nanosec, frame_id, data


def decode_imu_sample(buf: bytes) -> ImuSample:
    """Decode stamp, frame_id, angular velocity (+ covariance[0]) and acceleration of an Imu."""
    order, sec, nanosec, frame_id, data = _complete_header(buf, IMU_DOUBLES, "an Imu")
    gx, gy, gz, gyro_cov0, ax, ay, az = _IMU_USED[order].unpack_from(
        buf, data + 8 * ANGULAR_VELOCITY
    )
    return ImuSample(sec, nanosec, frame_id, gx, gy, gz, gyro_cov0, ax, ay, az, data)


_U32 = struct.Struct("<I")
_fast_structs: dict[int, tuple[struct.Struct, int]] = {}
_MAX_CACHED = 64


def _fast_struct(length: int) -> tuple[struct.Struct, int]:
    """For a frame_id of ``length`` bytes (incl. NUL): the struct reading ``<4x i I`` stamp,
    skipping length + frame_id + pad + 13 doubles, then angular_velocity (3), covariance[0],
    8 skipped doubles, linear_acceleration (3); and the size of the whole message."""
    entry = _fast_structs.get(length)
    if entry is None:
        end = 16 + length
        pad = -(end - _HEADER_OFFSET) % 8
        entry = (struct.Struct(f"<4xiI{4 + length}x{pad}x104x4d64x3d"),
                 end + pad + 8 * IMU_DOUBLES)
        if len(_fast_structs) < _MAX_CACHED:
            _fast_structs[length] = entry
    return entry


def decode_imu_fast(buf: bytes) -> tuple:
    """Little-endian fast path of :func:`decode_imu_sample` in two ``unpack_from`` calls.

    Returns the plain tuple ``(sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az, header_end)``
    where ``header_end`` is the offset just past frame_id's NUL (see
    :func:`quaternion_stamped_from_header`). Raises :class:`CodecError` for anything that is
    not a complete little-endian Imu (use :func:`decode_imu_sample` for big endian).
    """
    try:
        if buf[0] != 0 or buf[1] != 1:
            raise CodecError("not little-endian CDR")
        (length,) = _U32.unpack_from(buf, 12)
        entry = _fast_structs.get(length)  # a frame_id length seen before: valid
        if entry is None:
            if length < 1 or 16 + length + 8 * IMU_DOUBLES > len(buf):
                raise CodecError(f"bad frame_id length {length} for {len(buf)} bytes")
            entry = _fast_struct(length)
        unpacker, size = entry
        if size > len(buf):
            raise CodecError(f"Imu buffer too short: {len(buf)} < {size} bytes")
        return (*unpacker.unpack_from(buf), 16 + length)
    except (struct.error, IndexError) as error:
        raise CodecError(str(error)) from None


_VECTOR = {"<": struct.Struct("<3d"), ">": struct.Struct(">3d")}
MAGNETIC_FIELD_DOUBLES = 12
"""``sensor_msgs/MagneticField`` after its header: magnetic_field (x, y, z), covariance[9]."""


def decode_magnetic_field(buf: bytes) -> tuple[int, int, str, float, float, float]:
    """``(sec, nanosec, frame_id, x, y, z)`` of a serialised ``sensor_msgs/MagneticField``
    (field in T, either byte order)."""
    order, sec, nanosec, frame_id, data = _complete_header(buf, MAGNETIC_FIELD_DOUBLES,
                                                           "a MagneticField")
    x, y, z = _VECTOR[order].unpack_from(buf, data)
    return sec, nanosec, frame_id, x, y, z


def stamp_of(buf: bytes) -> tuple[int, int]:
    """The header's ``(sec, nanosec)`` of a little-endian message."""
    sec, nanosec = struct.unpack_from("<iI", buf, 4)
    return sec, nanosec


def frame_id_of(buf: bytes) -> str:
    """The header's frame_id (either byte order)."""
    return _header(buf, _endianness(buf))[2]


_QUATERNION_AFTER_PAD = tuple(struct.Struct(f"<{pad}x4d") for pad in range(8))


def quaternion_stamped_from_header(
    buf: bytes, header_end: int, x: float, y: float, z: float, w: float
) -> bytes:
    """A serialised ``QuaternionStamped`` whose header is copied byte for byte from the
    little-endian message ``buf`` (any type starting with a ``std_msgs/Header``), followed by
    the quaternion; ``header_end`` as returned by :func:`decode_imu_fast`."""
    pad = -(header_end - _HEADER_OFFSET) % 8
    return ENCAPSULATION_LE + buf[4:header_end] + _QUATERNION_AFTER_PAD[pad].pack(x, y, z, w)


def data_offset(header_end: int) -> int:
    """Offset of the first float64 after a header ending at ``header_end`` (as returned by
    :func:`decode_imu_fast`): the next multiple of 8 counted from the encapsulation."""
    return header_end + (-(header_end - _HEADER_OFFSET) % 8)


def encode_header(sec: int, nanosec: int, frame_id: str) -> bytes:
    """Encapsulation + ``std_msgs/Header`` (little endian), padded to the next float64."""
    raw, pad = _string_field(frame_id)
    return struct.pack(f"<4siII{len(raw) + 1}s{pad}x", ENCAPSULATION_LE, sec, nanosec,
                       len(raw) + 1, raw)


def decode_imu(buf: bytes) -> Imu:
    """Decode every field of a serialised ``sensor_msgs/Imu``."""
    order, sec, nanosec, frame_id, data = _complete_header(buf, IMU_DOUBLES, "an Imu")
    v = _IMU_BLOCK[order].unpack_from(buf, data)
    return Imu(sec, nanosec, frame_id, v[ORIENTATION:ORIENTATION_COVARIANCE],
               v[ORIENTATION_COVARIANCE:ANGULAR_VELOCITY],
               v[ANGULAR_VELOCITY:ANGULAR_VELOCITY_COVARIANCE],
               v[ANGULAR_VELOCITY_COVARIANCE:LINEAR_ACCELERATION],
               v[LINEAR_ACCELERATION:LINEAR_ACCELERATION_COVARIANCE],
               v[LINEAR_ACCELERATION_COVARIANCE:IMU_DOUBLES])


def _string_field(frame_id: str) -> tuple[bytes, int]:
    """frame_id as CDR bytes (uint32 length incl. NUL + bytes + NUL) and the pad to 8 after it."""
    raw = frame_id.encode("utf-8")
    end = 16 + len(raw) + 1
    return raw, -(end - _HEADER_OFFSET) % 8


_quaternion_structs: dict[int, tuple[struct.Struct, int]] = {}


def encode_quaternion_stamped(
    sec: int, nanosec: int, frame_id: str, x: float, y: float, z: float, w: float
) -> bytes:
    """Serialise a ``geometry_msgs/QuaternionStamped`` (little-endian CDR)."""
    raw, pad = _string_field(frame_id)
    key = len(raw)
    entry = _quaternion_structs.get(key)
    if entry is None:
        entry = (struct.Struct(f"<4siII{key + 1}s{pad}x4d"), key)
        _quaternion_structs[key] = entry
    return entry[0].pack(ENCAPSULATION_LE, sec, nanosec, key + 1, raw, x, y, z, w)


def encode_imu(msg: Imu) -> bytes:
    """Serialise a ``sensor_msgs/Imu`` (little-endian CDR) from an :class:`Imu` tuple."""
    head = encode_header(msg.sec, msg.nanosec, msg.frame_id)
    body = (
        *msg.orientation, *msg.orientation_covariance, *msg.angular_velocity,
        *msg.angular_velocity_covariance, *msg.linear_acceleration,
        *msg.linear_acceleration_covariance,
    )
    if len(body) != IMU_DOUBLES:
        raise CodecError(f"Imu needs {IMU_DOUBLES} doubles, got {len(body)}")
    return head + _IMU_BLOCK["<"].pack(*body)


def with_orientation(
    buf: bytes,
    data_offset: int,
    xyzw: tuple[float, float, float, float],
    covariance: tuple[float, ...],
) -> bytes:
    """A copy of the serialised little-endian Imu ``buf`` with orientation and its covariance
    replaced (the first 13 doubles at ``data_offset``); everything else byte-identical."""
    if buf[1] != 1:
        raise CodecError("with_orientation needs a little-endian buffer")
    end = data_offset + 8 * ANGULAR_VELOCITY  # orientation and its covariance: 13 doubles
    return buf[:data_offset] + _ORIENTATION_BLOCK.pack(*xyzw, *covariance) + buf[end:]


def with_orientation_and_header(
    buf: bytes,
    data_offset: int,
    header: bytes,
    xyzw: tuple[float, float, float, float],
    covariance: tuple[float, ...],
) -> bytes:
    """Like :func:`with_orientation`, with the header bytes replaced by ``header`` (from
    :func:`encode_header`, e.g. another frame_id); rates and accelerations copied byte for
    byte."""
    if buf[1] != 1:
        raise CodecError("with_orientation_and_header needs a little-endian buffer")
    start = data_offset + 8 * ANGULAR_VELOCITY
    return (header + _ORIENTATION_BLOCK.pack(*xyzw, *covariance)
            + buf[start:data_offset + 8 * IMU_DOUBLES])

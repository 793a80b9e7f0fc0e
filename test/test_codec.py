"""The raw CDR codec (:mod:`attitude_estimator.ros.codec`) against rclpy's own
(de)serialisation, for random messages (hypothesis).

No DDS: ``rclpy.serialization`` works without ``rclpy.init()``.
"""

from __future__ import annotations

import struct

import pytest
from geometry_msgs.msg import QuaternionStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from attitude_estimator.ros import codec as ros_codec

frame_ids = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
    max_size=40,
)
doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)
secs = st.integers(-(2**31), 2**31 - 1)
nanosecs = st.integers(0, 2**32 - 1)


def bits(values) -> bytes:
    """Doubles as their exact bit pattern (so NaN == NaN, -0.0 != 0.0)."""
    values = tuple(values)
    return struct.pack(f"<{len(values)}d", *values)


@st.composite
def imu_messages(draw) -> Imu:
    msg = Imu()
    msg.header.stamp.sec = draw(secs)
    msg.header.stamp.nanosec = draw(nanosecs)
    msg.header.frame_id = draw(frame_ids)
    v = draw(st.lists(doubles, min_size=37, max_size=37))
    o = msg.orientation
    o.x, o.y, o.z, o.w = v[0:4]
    msg.orientation_covariance = v[4:13]
    g = msg.angular_velocity
    g.x, g.y, g.z = v[13:16]
    msg.angular_velocity_covariance = v[16:25]
    a = msg.linear_acceleration
    a.x, a.y, a.z = v[25:28]
    msg.linear_acceleration_covariance = v[28:37]
    return msg


def imu_fields(msg: Imu) -> ros_codec.Imu:
    o, g, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    return ros_codec.Imu(
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id,
        (o.x, o.y, o.z, o.w), tuple(msg.orientation_covariance), (g.x, g.y, g.z),
        tuple(msg.angular_velocity_covariance), (a.x, a.y, a.z),
        tuple(msg.linear_acceleration_covariance),
    )


def assert_same_imu(a: ros_codec.Imu, b: ros_codec.Imu) -> None:
    assert (a.sec, a.nanosec, a.frame_id) == (b.sec, b.nanosec, b.frame_id)
    for name in ros_codec.Imu._fields[3:]:
        assert bits(getattr(a, name)) == bits(getattr(b, name)), name


def without_padding(buf: bytes, frame_id: str) -> bytes:
    """Drop the alignment padding after frame_id (rclpy leaves it uninitialised)."""
    end = 16 + len(frame_id.encode()) + 1
    return buf[:end] + buf[end + (-(end - 4) % 8) :]


@settings(max_examples=300, deadline=None)
@given(imu_messages())
def test_decode_imu_equals_rclpy(msg: Imu) -> None:
    assert_same_imu(ros_codec.decode_imu(serialize_message(msg)), imu_fields(msg))


@settings(max_examples=300, deadline=None)
@given(imu_messages())
def test_decode_imu_sample_equals_rclpy(msg: Imu) -> None:
    s = ros_codec.decode_imu_sample(serialize_message(msg))
    g, a = msg.angular_velocity, msg.linear_acceleration
    assert (s.sec, s.nanosec, s.frame_id) == (
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id,
    )
    assert bits((s.gx, s.gy, s.gz, s.gyro_cov0, s.ax, s.ay, s.az)) == bits(
        (g.x, g.y, g.z, msg.angular_velocity_covariance[0], a.x, a.y, a.z)
    )


@settings(max_examples=300, deadline=None)
@given(imu_messages())
def test_encode_imu_equals_rclpy(msg: Imu) -> None:
    ours = ros_codec.encode_imu(imu_fields(msg))
    assert_same_imu(imu_fields(deserialize_message(ours, Imu)), imu_fields(msg))
    frame = msg.header.frame_id
    assert without_padding(ours, frame) == without_padding(serialize_message(msg), frame)


@settings(max_examples=300, deadline=None)
@given(secs, nanosecs, frame_ids, st.lists(doubles, min_size=4, max_size=4))
def test_encode_quaternion_stamped_equals_rclpy(sec, nanosec, frame_id, xyzw) -> None:
    ours = ros_codec.encode_quaternion_stamped(sec, nanosec, frame_id, *xyzw)
    back = deserialize_message(ours, QuaternionStamped)
    q = back.quaternion
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (
        sec, nanosec, frame_id,
    )
    assert bits((q.x, q.y, q.z, q.w)) == bits(xyzw)
    ref = QuaternionStamped()
    ref.header.stamp.sec, ref.header.stamp.nanosec, ref.header.frame_id = sec, nanosec, frame_id
    ref.quaternion.x, ref.quaternion.y, ref.quaternion.z, ref.quaternion.w = xyzw
    assert without_padding(ours, frame_id) == without_padding(serialize_message(ref), frame_id)


@settings(max_examples=200, deadline=None)
@given(imu_messages(), st.lists(doubles, min_size=13, max_size=13))
def test_with_orientation_replaces_only_orientation(msg: Imu, values) -> None:
    buf = serialize_message(msg)
    sample = ros_codec.decode_imu_sample(buf)
    out = ros_codec.with_orientation(buf, sample.data_offset, tuple(values[:4]), values[4:])
    expected = imu_fields(msg)._replace(
        orientation=tuple(values[:4]), orientation_covariance=tuple(values[4:])
    )
    assert_same_imu(imu_fields(deserialize_message(out, Imu)), expected)
    assert len(out) == len(buf)


@pytest.mark.parametrize(
    "buf",
    [b"", b"\x00\x01\x00\x00", b"\x00\x07" + bytes(400), b"\x00\x01\x00\x00" + bytes(12)],
)
def test_malformed_buffers_raise_codec_error(buf: bytes) -> None:
    with pytest.raises(ros_codec.CodecError):
        ros_codec.decode_imu_sample(buf)


def test_truncated_imu_raises_codec_error() -> None:
    buf = serialize_message(Imu())
    with pytest.raises(ros_codec.CodecError):
        ros_codec.decode_imu_sample(buf[:-8])
    huge_length = buf[:12] + struct.pack("<I", 10_000) + buf[16:]
    with pytest.raises(ros_codec.CodecError):
        ros_codec.decode_imu(huge_length)


@settings(max_examples=50, deadline=None)
@given(imu_messages())
def test_every_truncation_is_reported_as_truncated(msg: Imu) -> None:
    """Cut anywhere (also inside the frame_id, e.g. at 17–20 bytes): the reason says
    'truncated', never a misleading 'bad frame_id length'."""
    buf = serialize_message(msg)
    for size in range(len(buf)):
        with pytest.raises(ros_codec.CodecError, match=r"^truncated: "):
            ros_codec.decode_imu_sample(buf[:size])


def test_corrupt_frame_id_length_is_not_called_truncated() -> None:
    buf = serialize_message(Imu())
    for length in (0, ros_codec.MAX_FRAME_ID + 1, 0xFFFFFFFF):
        bad = buf[:12] + struct.pack("<I", length) + buf[16:]
        with pytest.raises(ros_codec.CodecError, match="bad frame_id length"):
            ros_codec.decode_imu_sample(bad)


@settings(max_examples=200, deadline=None)
@given(imu_messages(), st.text(st.characters(blacklist_characters="\x00",
                                            blacklist_categories=("Cs",)), max_size=20),
       st.lists(doubles, min_size=13, max_size=13))
def test_with_orientation_and_header_equals_rclpy(msg: Imu, frame_id: str, values) -> None:
    """imu/data with another frame_id: the new header, the new orientation and covariance,
    everything else of the input unchanged."""
    buf = serialize_message(msg)
    header_end = ros_codec.decode_imu_fast(buf)[9]
    header = ros_codec.encode_header(msg.header.stamp.sec, msg.header.stamp.nanosec, frame_id)
    out = ros_codec.with_orientation_and_header(
        buf, ros_codec.data_offset(header_end), header, tuple(values[:4]), tuple(values[4:]))
    back = deserialize_message(out, Imu)
    assert back.header.stamp == msg.header.stamp and back.header.frame_id == frame_id
    o = back.orientation
    assert bits((o.x, o.y, o.z, o.w, *back.orientation_covariance)) == bits(values)
    for name in ("angular_velocity_covariance", "linear_acceleration_covariance"):
        assert bits(getattr(back, name)) == bits(getattr(msg, name))
    for name in ("angular_velocity", "linear_acceleration"):
        a, b = getattr(back, name), getattr(msg, name)
        assert bits((a.x, a.y, a.z)) == bits((b.x, b.y, b.z))


def test_big_endian_decodes() -> None:
    """A hand-built big-endian buffer (other DDS vendors may send one)."""
    values = [float(i) for i in range(37)]
    buf = (
        ros_codec.ENCAPSULATION_BE + struct.pack(">iII", 7, 9, 3) + b"ab\x00" + bytes(1)
        + struct.pack(">37d", *values)
    )
    s = ros_codec.decode_imu_sample(buf)
    assert (s.sec, s.nanosec, s.frame_id) == (7, 9, "ab")
    assert (s.gx, s.gy, s.gz, s.gyro_cov0, s.ax, s.ay, s.az) == (13, 14, 15, 16, 25, 26, 27)


@settings(max_examples=300, deadline=None)
@given(imu_messages())
def test_decode_imu_fast_equals_decode_imu_sample(msg: Imu) -> None:
    buf = serialize_message(msg)
    fast = ros_codec.decode_imu_fast(buf)
    s = ros_codec.decode_imu_sample(buf)
    assert fast[:2] == (s.sec, s.nanosec)
    assert bits(fast[2:9]) == bits((s.gx, s.gy, s.gz, s.gyro_cov0, s.ax, s.ay, s.az))
    assert fast[9] == 16 + len(msg.header.frame_id.encode()) + 1
    assert ros_codec.frame_id_of(buf) == msg.header.frame_id


@settings(max_examples=300, deadline=None)
@given(imu_messages(), st.lists(doubles, min_size=4, max_size=4))
def test_quaternion_stamped_from_header_equals_rclpy(msg: Imu, xyzw) -> None:
    buf = serialize_message(msg)
    ours = ros_codec.quaternion_stamped_from_header(buf, ros_codec.decode_imu_fast(buf)[9], *xyzw)
    ref = QuaternionStamped(header=msg.header)
    ref.quaternion.x, ref.quaternion.y, ref.quaternion.z, ref.quaternion.w = xyzw
    frame = msg.header.frame_id
    assert without_padding(ours, frame) == without_padding(serialize_message(ref), frame)
    back = deserialize_message(ours, QuaternionStamped)
    assert back.header == msg.header
    q = back.quaternion
    assert bits((q.x, q.y, q.z, q.w)) == bits(xyzw)


@pytest.mark.parametrize(
    "buf",
    [b"", b"\x00\x01", b"\x00\x01\x00\x00" + bytes(12), b"\x00\x00" + bytes(400),
     serialize_message(Imu())[:-1], b"\x00\x01\x00\x00" + bytes(8) + b"\xff\xff\xff\xff"
     + bytes(400)],
)
def test_decode_imu_fast_refuses_what_it_cannot_read(buf: bytes) -> None:
    with pytest.raises(ros_codec.CodecError):
        ros_codec.decode_imu_fast(buf)

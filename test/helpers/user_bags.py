"""A user's own bag as a drone records it (MAVROS topic names, PX4's attitude as the
reference, a magnetometer), written with rosbags from the shared PX4 log (ROS-free)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from attitude_estimator.data.loaders import load_file
from attitude_estimator.data.ros_convention import nanoseconds_to_stamp, quaternion_to_ros
from helpers.paths import DATASETS

LOG = DATASETS / "px4" / "sample_appended_multiple.ulg"
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
IMU = "sensor_msgs/msg/Imu"


def _header(ns: int, frame: str = "base_link") -> object:
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        *nanoseconds_to_stamp(ns)), frame_id=frame)


def _quaternion(wxyz: np.ndarray) -> object:
    return T["geometry_msgs/msg/Quaternion"](*quaternion_to_ros(wxyz))


def imu_record(ns: int, gyro: np.ndarray, accel: np.ndarray,
               orientation: np.ndarray | None) -> object:
    """A rosbags ``sensor_msgs/Imu`` at ``ns``; no orientation: covariance[0] = −1."""
    vec = T["geometry_msgs/msg/Vector3"]
    cov = np.zeros(9)
    cov[0] = -1.0 if orientation is None else 0.0
    return T[IMU](header=_header(ns), orientation=_quaternion(
        orientation if orientation is not None else np.array([1.0, 0, 0, 0])),
        orientation_covariance=cov, angular_velocity=vec(*gyro),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(*accel),
        linear_acceleration_covariance=np.zeros(9))


def _pose(msgtype: str, ns: int, q: np.ndarray) -> object:
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0),
                                       orientation=_quaternion(q))
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return T[msgtype](header=_header(ns, "map"), pose=pose)
    if msgtype == "geometry_msgs/msg/QuaternionStamped":
        return T[msgtype](header=_header(ns, "map"), quaternion=_quaternion(q))
    if msgtype == "geometry_msgs/msg/TransformStamped":
        return T[msgtype](header=_header(ns, "map"), child_frame_id="body",
                          transform=T["geometry_msgs/msg/Transform"](
                              translation=T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                              rotation=_quaternion(q)))
    with_cov = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))
    if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
        return T[msgtype](header=_header(ns, "map"), pose=with_cov)
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](0, 0, 0),
                                          angular=T["geometry_msgs/msg/Vector3"](0, 0, 0)),
        covariance=np.zeros(36))
    return T[msgtype](header=_header(ns, "odom"), child_frame_id="base_link", pose=with_cov,
                      twist=twist)


def write_user_bag(path: Path, reference_type: str = IMU, reference_topic: str =
                   "/mavros/imu/data", raw_topic: str = "/mavros/imu/data_raw") -> Path:
    """The PX4 log as a drone bag would hold it: raw IMU on ``raw_topic``, PX4's attitude
    on ``reference_topic`` (as an Imu orientation — MAVROS — or another type), the
    magnetometer on /mavros/imu/mag."""
    rec = load_file(LOG)
    events = [(int(t), 0, k) for k, t in enumerate(rec.stamps_ns)]
    events += [(int(t), 1, k) for k, t in enumerate(rec.reference_stamps_ns)]
    events += [(int(t), 2, k) for k, t in enumerate(rec.mag_stamps_ns)]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        raw = writer.add_connection(raw_topic, IMU, typestore=TS)
        ref = writer.add_connection(reference_topic, reference_type, typestore=TS)
        mag = writer.add_connection("/mavros/imu/mag", "sensor_msgs/msg/MagneticField",
                                    typestore=TS)
        for t, kind, k in sorted(events):
            if kind == 0:
                conn, msg = raw, imu_record(t, rec.gyro[k], rec.accel[k], None)
            elif kind == 1 and reference_type == IMU:
                conn, msg = ref, imu_record(t, np.zeros(3), np.zeros(3), rec.reference_samples[k])
            elif kind == 1:
                conn, msg = ref, _pose(reference_type, t, rec.reference_samples[k])
            else:
                conn = mag
                msg = T["sensor_msgs/msg/MagneticField"](
                    header=_header(t), magnetic_field=T["geometry_msgs/msg/Vector3"](
                        *rec.mag[k]), magnetic_field_covariance=np.zeros(9))
            writer.write(conn, t, TS.serialize_cdr(msg, msg.__msgtype__))
    return path

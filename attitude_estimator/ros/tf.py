"""Optional TF output (``publish_tf``): ``fixed_frame`` → the IMU frame, rotation only.

``tf2_ros`` is part of an apt ROS 2 install but not of the PyPI wheels this repository's
``.venv`` uses, so it is imported only when ``publish_tf`` is true, and its absence is a
warning, not an error: the node runs and publishes everything else. Each transform carries the
orientation published on ``attitude`` (same stamp, same quaternion, zero translation), as
imu_filter_madgwick's ``publish_tf`` does. It goes out with every published attitude
(``publish_decimation`` thins both); a TF message costs an rclpy message conversion, so at
kHz rates prefer ``attitude`` or decimate.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from attitude_estimator.ros.node_parameters import NODE_PARAMETERS

DEFAULT_FIXED_FRAME = next(p.default for p in NODE_PARAMETERS if p.name == "fixed_frame")
"""``fixed_frame``'s default: given as is (the installed params file lists every parameter
with its default), it is no sign that TF was wanted, so it is not warned about."""

TF2_MISSING = ("publish_tf, fixed_frame: tf2_ros is not importable here ({error}); no TF is "
               "published. tf2_ros comes with an apt ROS 2 install (ros-jazzy-tf2-ros), not "
               "with the PyPI wheels; attitude and imu/data carry the same orientation")
"""Warning when ``publish_tf`` is requested without tf2_ros (``{error}``: the ImportError)."""
FIXED_FRAME_UNUSED = "parameter fixed_frame is not used: publish_tf is false"


class TfPublisher:
    """Broadcasts ``fixed_frame`` → child frame transforms through ``tf2_ros``."""

    def __init__(self, node: Any, fixed_frame: str, tf2_ros: Any) -> None:
        from geometry_msgs.msg import TransformStamped

        self._broadcaster = tf2_ros.TransformBroadcaster(node)
        self._type = TransformStamped
        self.fixed_frame = fixed_frame

    def publish(self, sec: int, nanosec: int, child_frame: str,
                xyzw: tuple[float, float, float, float]) -> None:
        """One transform stamped ``sec``/``nanosec`` with rotation ``xyzw`` (ROS order)."""
        t = self._type()
        t.header.stamp.sec, t.header.stamp.nanosec = sec, nanosec
        t.header.frame_id = self.fixed_frame
        t.child_frame_id = child_frame
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = xyzw
        self._broadcaster.sendTransform(t)


def make_tf_publisher(node: Any, publish_tf: bool, fixed_frame: str,
                      warn: Callable[[str], None]) -> TfPublisher | None:
    """A :class:`TfPublisher` if ``publish_tf`` and tf2_ros imports; otherwise None, after
    ``warn``-ing once why when TF was asked for (or a ``fixed_frame`` other than the default
    — so one given — without it)."""
    if not publish_tf:
        if fixed_frame != DEFAULT_FIXED_FRAME:
            warn(FIXED_FRAME_UNUSED)
        return None
    try:
        import tf2_ros
    except ImportError as error:
        warn(TF2_MISSING.format(error=error))
        return None
    return TfPublisher(node, fixed_frame, tf2_ros)

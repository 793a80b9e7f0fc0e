"""Baseline for the benchmark: the smallest Imu → QuaternionStamped node a user would write.

Subscribes ``sensor_msgs/Imu`` on ``imu/data_raw`` (sensor-data QoS), publishes
``geometry_msgs/QuaternionStamped`` on ``attitude`` (reliable, depth 10) with the input's
header and orientation copied, and runs ``rclpy.spin``: no filtering at all, so whatever it
costs per message is the price of rclpy message handling alone. Runs until SIGINT/SIGTERM;
ROS arguments (remaps) go after ``--ros-args``.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from geometry_msgs.msg import QuaternionStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu


class Relay(Node):
    """Copies ``header`` and ``orientation`` of every Imu into a QuaternionStamped."""

    def __init__(self) -> None:
        super().__init__("bench_relay")
        self.publisher = self.create_publisher(QuaternionStamped, "attitude", 10)
        self.create_subscription(Imu, "imu/data_raw", self.on_imu, qos_profile_sensor_data)

    def on_imu(self, msg: Imu) -> None:
        out = QuaternionStamped()
        out.header = msg.header
        out.quaternion = msg.orientation
        self.publisher.publish(out)


EXAMPLE = """\
example (inside scripts/isolated: DDS; feed it with bench/imu_source.py):
  scripts/isolated .venv/bin/python bench/relay.py --ros-args -r imu/data_raw:=/imu
"""


def main() -> None:
    own = sys.argv[1:sys.argv.index("--ros-args")] if "--ros-args" in sys.argv else sys.argv[1:]
    argparse.ArgumentParser(  # before rclpy.init: --help prints and exits, nothing spins
        description=__doc__.split("\n\n")[0], epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(own)
    rclpy.init()
    try:
        rclpy.spin(Relay())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

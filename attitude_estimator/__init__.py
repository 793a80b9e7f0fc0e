"""attitude_estimator: drone attitude from an IMU (gyro + accelerometer), ROS 2 Jazzy.

Four layers, imports pointing one way (``core ← data ← evaluation ← ros``; checked by
``test/test_architecture.py``):

* :mod:`.core`: the estimator, numpy + filterpy only;
* :mod:`.data`: recordings and file formats (BROAD, rosbag2, PX4 ULog), no rclpy;
* :mod:`.evaluation`: offline metrics, peer filters, plots and the ``evaluate`` CLI, no rclpy;
* :mod:`.ros`: the node and everything else that touches rclpy or a ROS message package.
"""

__version__ = "0.1.0"

"""attitude_estimator: drone attitude from an IMU (gyro + accelerometer).

Layers (arrows point one way):

* core, ROS-free (numpy + filterpy): :mod:`.quaternion`, :mod:`.parameters`,
  :mod:`.estimator`;
* offline tools, ROS-free: :mod:`.recording`, :mod:`.datasets`, :mod:`.metrics`,
  :mod:`.evaluate`, :mod:`.convert`, :mod:`.bagio`;
* ROS glue: :mod:`.ros_convention` (the one place that reorders quaternions),
  :mod:`.node` (thin rclpy wrapper), :mod:`.replay` and :mod:`.record` (publish / subscribe).
"""

__version__ = "0.1.0"

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>attitude_estimator</name>
  <version>0.1.0</version>
  <description>
    Drone attitude from an IMU: exponential-map gyro integration with an accelerometer
    error-state EKF (roll/pitch correction and gyro-bias estimation). Subscribes
    sensor_msgs/Imu (imu/data_raw), publishes geometry_msgs/QuaternionStamped (attitude),
    sensor_msgs/Imu with orientation (imu/data) and /diagnostics.
  </description>
  <maintainer email="maintainers@attitude-estimator.invalid">attitude_estimator maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the node -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-filterpy-pip</exec_depend>
  <!-- the offline tools (replay, capture, convert, evaluate) -->
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-pyulog-pip</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <!-- tests (scripts/test); vqf, imufusion, ahrs: also the optional peers of evaluate (compare) -->
  <test_depend>ament_index_python</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>python3-vqf-pip</test_depend>
  <test_depend>python3-imufusion-pip</test_depend>
  <test_depend>python3-ahrs-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

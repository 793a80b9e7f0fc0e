"""Launch the attitude estimator node.

    ros2 launch attitude_estimator attitude_estimator.launch.py \
        [params_file:=FILE] [imu_topic:=TOPIC] [mag_topic:=TOPIC] [attitude_topic:=TOPIC] \
        [imu_out_topic:=TOPIC] [namespace:=NS] [use_sim_time:=false] [log_level:=info]

With MAVROS (config/mavros.yaml has the QoS and stream-rate notes):

    share=$(ros2 pkg prefix attitude_estimator)/share/attitude_estimator
    ros2 launch attitude_estimator attitude_estimator.launch.py \
        params_file:=$share/config/mavros.yaml \
        imu_topic:=/mavros/imu/data_raw mag_topic:=/mavros/imu/mag

``params_file`` defaults to the installed ``config/attitude_estimator.yaml`` (every parameter
with its default); the topics are remaps of the node's relative names ``imu/data_raw``,
``imu/mag``, ``attitude`` and ``imu/data``.
"""

from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

PACKAGE = "attitude_estimator"
ARGUMENTS = {
    "params_file": "parameters file (ROS 2 YAML, e.g. config/mavros.yaml)",
    "imu_topic": "input sensor_msgs/Imu topic (remap of imu/data_raw)",
    "mag_topic": "input sensor_msgs/MagneticField topic (remap of imu/mag; use_mag)",
    "attitude_topic": "output geometry_msgs/QuaternionStamped topic (remap of attitude)",
    "imu_out_topic": "output sensor_msgs/Imu with orientation (remap of imu/data)",
    "namespace": "namespace of the node",
    "use_sim_time": "true: the node clock follows /clock (SITL, Gazebo)",
    "log_level": "debug, info, warn or error",
}


def generate_launch_description() -> LaunchDescription:
    """The launch arguments above and one attitude_estimator node using them."""
    default_params = PathJoinSubstitution(
        [FindPackageShare(PACKAGE), "config", "attitude_estimator.yaml"])
    defaults = {"params_file": default_params, "imu_topic": "imu/data_raw", "mag_topic": "imu/mag",
                "attitude_topic": "attitude", "imu_out_topic": "imu/data", "namespace": "",
                "use_sim_time": "false", "log_level": "info"}
    arguments = [DeclareLaunchArgument(name, default_value=defaults[name], description=text)
                 for name, text in ARGUMENTS.items()]
    node = Node(
        package=PACKAGE,
        executable="attitude_estimator",
        name="attitude_estimator",
        namespace=LaunchConfiguration("namespace"),
        parameters=[LaunchConfiguration("params_file"),
                    {"use_sim_time": LaunchConfiguration("use_sim_time")}],
        remappings=[("imu/data_raw", LaunchConfiguration("imu_topic")),
                    ("imu/mag", LaunchConfiguration("mag_topic")),
                    ("attitude", LaunchConfiguration("attitude_topic")),
                    ("imu/data", LaunchConfiguration("imu_out_topic"))],
        arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
        output="screen",
        emulate_tty=True,
    )
    return LaunchDescription([*arguments, node])

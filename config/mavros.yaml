# attitude_estimator fed by MAVROS (PX4 or ArduPilot over MAVLink).
#
#   ros2 launch attitude_estimator attitude_estimator.launch.py \
#       params_file:=$(ros2 pkg prefix attitude_estimator)/share/attitude_estimator/config/mavros.yaml \
#       imu_topic:=/mavros/imu/data_raw mag_topic:=/mavros/imu/mag
#
# Input: /mavros/imu/data_raw, sensor_msgs/Imu from HIGHRES_IMU (PX4) or RAW_IMU / SCALED_IMU
#   (ArduPilot), already in ROS conventions: FLU body frame "base_link" (MAVROS' imu plugin
#   parameter frame_id), rad/s, m/s², orientation_covariance[0] = -1. Not /mavros/imu/data: that
#   one carries the autopilot's own attitude estimate (a useful reference, not an input).
# Magnetometer: /mavros/imu/mag (sensor_msgs/MagneticField, T, same FLU frame and stamps as
#   data_raw: both come from HIGHRES_IMU) gives the absolute heading (use_mag). Set
#   declination for true north; calibrate the compass in the autopilot (MAVROS reports the
#   calibrated field), or give the hard-iron offsets as mag_bias_x/y/z (T).
# QoS: MAVROS publishes its IMU topics with the sensor-data profile (best effort, depth 5);
#   qos_reliability must stay best_effort (a reliable subscription would not match).
# Stream rate: MAVROS forwards what the autopilot streams over MAVLink, often only 10-50 Hz by
#   default. Ask for 100-250 Hz (the estimator is best at ≥ 100 Hz):
#   - any autopilot, through MAVROS (HIGHRES_IMU = 105, RAW_IMU = 27):
#       ros2 service call /mavros/set_message_interval mavros_msgs/srv/MessageInterval \
#           "{message_id: 105, message_rate: 200.0}"
#   - PX4 shell: mavlink stream -d /dev/ttyACM0 -s HIGHRES_IMU -r 200
#   - ArduPilot: SRn_RAW_SENS (Hz) for the serial port n MAVROS is on.
#   A serial link at 921600 baud carries HIGHRES_IMU at ≈ 250 Hz next to the usual telemetry.
# Stamps: MAVROS stamps with the autopilot's sample time translated to ROS time (timesync);
#   its corrections may step the stamps a little: small steps back are dropped as stale, jumps
#   show in /diagnostics.
/**:
  ros__parameters:
    qos_reliability: "best_effort"
    # 1 s of a 200 Hz stream: a scheduler stall of the companion computer loses nothing
    qos_depth: 200
    # MAVLink drops packets: a hole up to max(max_dt, 5 sample intervals) is stepped across,
    # a longer one re-aligns the tilt (bias and heading kept)
    max_dt: 0.1
    # MAVLink links pause: warn after 0.5 s without a message
    stale_input_timeout: 0.5
    # ours on imu/data (relative: /imu/data without a namespace), the autopilot's estimate
    # stays on /mavros/imu/data
    publish_imu: true
    use_mag: true
    # only the autopilot's IMU (a second publisher on the topic is refused and reported)
    expected_frame_id: "base_link"

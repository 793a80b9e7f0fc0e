# Parameters of the attitude_estimator node, every one with its default value.
# Use: ros2 run attitude_estimator attitude_estimator --ros-args --params-file <this file>
# Ranges are enforced (descriptor + estimator validation); read-only ones are fixed at start.
# Change at runtime with e.g.: ros2 param set /attitude_estimator use_ekf false
/**:
  ros__parameters:
    # ---- estimator core (attitude_estimator.parameters.EstimatorParameters) --------------
    # Fuse the accelerometer with an error-state EKF; false integrates the gyro only
    use_ekf: true
    # Gyro integrator: 'exponential' q⊗exp(½ωΔt) (eq 1.10) or 'first_order' q+½q⊗ωΔt normalised (eq
    # 1.9); one of: exponential, first_order
    integrator: "exponential"
    # World frame of the output orientation (REP-103 ENU, or NED); one of: enu, ned
    world_frame: "enu"
    # Latency of the gyro relative to the true motion (sensor filter group delay): the output
    # orientation is predicted this far ahead with the current bias-corrected rate, q ⊗ exp(½ ω
    # τ_lat); the internal state is not [s]; 0 ≤ value ≤ 0.05 s
    gyro_latency: 0.0025
    # Forward stamp gap above which the estimator re-initialises from the accelerometer (gyro bias
    # kept) [s]; 0.0001 ≤ value ≤ 10 s
    max_dt: 0.1
    # Backward stamp jump above which the estimator resets; smaller backward steps or equal stamps
    # are dropped as stale [s]; 0 ≤ value ≤ 1e+06 s
    time_jump_threshold: 1.0
    # Accelerometer norm below which a sample is rejected (zero / broken reading) [m/s²]; 0 ≤ value
    # ≤ 50 m/s²
    min_accel: 0.01
    # Accelerometer norm above which a sample is rejected (beyond a 16 g sensor range) [m/s²]; 1 ≤
    # value ≤ 2000 m/s²
    max_accel: 156.9064
    # Angular-rate norm above which a sample is rejected (beyond a 2000 °/s sensor range) [rad/s];
    # 0.1 ≤ value ≤ 200 rad/s
    max_rate: 35.0
    # Local gravity magnitude [m/s²]; 9.7 ≤ value ≤ 9.9 m/s²
    gravity: 9.80665
    # Gyro angle random walk (white rate noise density) driving the attitude error [rad/s/√Hz];
    # 1e-06 ≤ value ≤ 1 rad/s/√Hz
    gyro_noise_density: 0.004
    # Rate-proportional gyro error (scale factor, misalignment, g-sensitivity): adds (k·|ω|)² T to
    # the attitude process noise [√s]; 0 ≤ value ≤ 1 √s
    gyro_scale_noise: 0.0
    # Gyro bias random walk [rad/s²/√Hz]; 0 ≤ value ≤ 0.1 rad/s²/√Hz
    gyro_bias_random_walk: 2.0e-05
    # Initial standard deviation of each gyro bias component [rad/s]; 1e-06 ≤ value ≤ 1 rad/s
    gyro_bias_initial_sigma: 0.01
    # Clip of each gyro bias component [rad/s]; 0.0001 ≤ value ≤ 2 rad/s
    gyro_bias_max: 0.1
    # Roll/pitch standard deviation after aligning from the first accelerometer sample [rad]; 0.0001
    # ≤ value ≤ 3.2 rad
    init_tilt_sigma: 0.1
    # Time constant of the low-pass filter applied to the accelerometer rotated into the (almost
    # inertial) world frame: cancels linear accelerations that average out [s]; 0 ≤ value ≤ 60 s
    accel_lowpass_tau: 3.0
    # Accelerometer-norm deviation ||a|-g| beyond which a sample belongs to a shock / acceleration
    # episode [g]; 0.01 ≤ value ≤ 100 g
    shock_threshold: 0.5
    # Velocity change over a shock episode above which the episode counts as a sustained
    # acceleration and its samples are taken out of the gravity low-pass (smaller ones average out
    # and are kept) [m/s]; 0 ≤ value ≤ 1000 m/s
    shock_max_velocity: 8.0
    # Noise density of the filtered gravity direction at rest [rad/√Hz]; 1e-05 ≤ value ≤ 10 rad/√Hz
    gravity_direction_noise: 0.005
    # Factor on the gravity-direction noise while at rest (no linear acceleration); 0.01 ≤ value ≤
    # 10
    rest_gravity_noise_factor: 1.0
    # RMS over one correction interval of the normalised accelerometer-norm deviation (|a|-g)/g
    # above which the gravity correction is skipped; 0 ≤ value ≤ 20
    gate_accel_deviation: 1.0
    # Mahalanobis distance of the gravity innovation above which its noise is inflated so the
    # correction stays at the gate (soft gating) [σ]; 0.5 ≤ value ≤ 100 σ
    innovation_gate: 3.0
    # Rate of the Kalman predict/update (the gyro is integrated at the IMU rate in between) [Hz]; 1
    # ≤ value ≤ 1000 Hz
    correction_rate: 25.0
    # Fast-convergence phase after (re)initialisation: the low-pass filter averages and the
    # measurement noise is not motion-inflated [s]; 0 ≤ value ≤ 60 s
    init_time: 1.0
    # Rest if the angular rate deviates less than this from its mean (and the mean is below
    # gyro_bias_max) [rad/s]; 0 ≤ value ≤ 1 rad/s
    rest_rate_threshold: 0.03490658503988659
    # Rest if the accelerometer deviates less than this from its mean [m/s²]; 0 ≤ value ≤ 10 m/s²
    rest_accel_threshold: 0.5
    # Time the rest conditions must hold before the bias is updated from the gyro [s]; 0 ≤ value ≤
    # 60 s
    rest_min_time: 1.5
    # Allowance for residual motion in the rest bias measurement (added to the gyro noise) [rad/s];
    # 0 ≤ value ≤ 1 rad/s
    rest_rate_sigma: 0.0008726646259971648
    # ---- node ----------------------------------------------------------------------------
    # frame_id of the outputs; empty = the input's frame_id
    frame_id: ""
    # Also publish imu/data: the input Imu with orientation and orientation_covariance from the
    # filter
    publish_imu: false
    # Publish every n-th accepted estimate (1 = all); the filter still uses every sample; 1 ≤ value
    # ≤ 10000
    publish_decimation: 1
    # Diagnostics WARN when no IMU message arrived for longer than this [s]; 0.01 ≤ value ≤ 3600 s
    stale_input_timeout: 1.0
    # Period of the /diagnostics status [s]; 0.05 ≤ value ≤ 60 s (read-only)
    diagnostics_period: 1.0
    # History depth of the imu/data_raw subscription (sensor-data profile otherwise; 50 holds 12 ms
    # of a 4 kHz IMU); 1 ≤ value ≤ 100000 (read-only)
    qos_depth: 50
    # Reliability of the imu/data_raw subscription; best_effort matches every publisher, reliable
    # only reliable ones; one of: best_effort, reliable (read-only)
    qos_reliability: "best_effort"
    # History depth of the attitude and imu/data publishers (reliable); 1 ≤ value ≤ 100000 (read-
    # only)
    attitude_qos_depth: 100
    # Fast loop of main() only: how often timers (diagnostics), parameter services and QoS events
    # are polled between IMU messages. Smaller = quicker parameter/diagnostic response, more idle
    # CPU; IMU messages are always processed on arrival [s]; 0.001 ≤ value ≤ 1 s (read-only)
    executor_period: 0.02

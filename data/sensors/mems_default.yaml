# orthonav sensor datasheet (orthonav run/replay --sensors FILE): the noise the filter assumes.
# These are the built-in values (a consumer MEMS IMU of the ICM-42688-P / BMI088 class after the
# autopilot's calibration, a compass-based AHRS without GPS, a barometer); copy this file and put
# your sensors' datasheet values in it. Keys left out keep the built-in value. Units are in the
# key names; docs/estimation.md says what each one does in the filter.
imu:
  accel_noise_density_mps2_per_rthz: 1.5e-3    # velocity random walk
  gyro_noise_density_radps_per_rthz: 1.0e-4    # angle random walk
  accel_bias_random_walk_mps2_per_rts: 1.0e-4
  gyro_bias_random_walk_radps_per_rts: 3.0e-6
  accel_bias_initial_sigma_mps2: 0.10          # turn-on bias left after calibration (10 mg)
  gyro_bias_initial_sigma_radps: 1.0e-3        # 0.06 deg/s
ahrs:
  roll_pitch_sigma_deg: 0.5                    # the autopilot's reported roll and pitch
  heading_bias_initial_sigma_deg: 2.0054       # its heading error at start (0.035 rad)
  heading_bias_random_walk_deg_per_rts: 0.0974 # and how fast it wanders (0.0017 rad/sqrt(s))
  slow_tilt_sigma_deg: 0.3                     # its slow roll/pitch error (e.g. after turns without GPS; 0: none)
  slow_tilt_tau_s: 60                          # and how long that error lasts
baro:
  sigma_m: 1.0                                 # per sample (its slow drift is floored separately)
camera:
  scale_initial_sigma_percent: 2.0             # VO's scale: focal-length calibration and height bias
  scale_random_walk_percent_per_rts: 0.03      # and how fast it wanders (0.5 % in 5 min)
  tilt_initial_sigma_deg: 0.49847              # the camera's tilt off its configured mount, per axis (after calibration)
  tilt_random_walk_deg_per_rts: 0.020054       # and how fast it (with the autopilot attitude's slow error) wanders
  time_offset_initial_sigma_ms: 50             # exposure minus frame timestamp, beyond the camera config's time_offset_s (0: taken as exact)
  time_offset_random_walk_ms_per_rts: 0.1      # and how fast it wanders

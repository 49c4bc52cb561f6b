// ESKF prediction at IMU rate: the nominal state through the exact strapdown mechanisation of
// strapdown.hpp on bias-corrected samples, and the error-state covariance through the discrete
// transition F and process noise Q of that same discretisation (global attitude error).
// Equations: Sola 2017, §5.3 (error-state kinematics) and §7.2 (global angular error), re-derived
// for the sample-held discretisation p += v dt + a dt^2/2, v += a dt, q = q (x) Exp(w dt).
#pragma once

#include <numbers>

#include "estimation/eskf_state.hpp"

namespace orthonav::estimation::eskf {

// Noise model of one IMU (one-sided white-noise densities; a held sample at rate f has
// sigma = density * sqrt(f)). Biases are random walks. Defaults: a consumer MEMS of the
// ICM-42688-P / BMI088 class after the autopilot's calibration (the simulator's MEMS model, with
// margin for the scale-factor errors the filter does not estimate).
struct ImuNoise {
  double accel_noise_density_mps2_per_rthz = 1.5e-3;   // velocity random walk (sim: 0.98e-3)
  double gyro_noise_density_radps_per_rthz = 1.0e-4;   // angle random walk (sim: 0.87e-4)
  double accel_bias_random_walk_mps2_per_rts = 1.0e-4; // sim: 0.1 mg Gauss-Markov, tau 300 s ~ 0.8e-4
  double gyro_bias_random_walk_radps_per_rts = 3.0e-6; // sim: 5 deg/h Gauss-Markov, tau 300 s ~ 2e-6
  double accel_bias_initial_sigma_mps2 = 0.10;         // turn-on bias left after calibration (10 mg)
  double gyro_bias_initial_sigma_radps = 1.0e-3;       // 0.06 deg/s
};

// The autopilot's heading bias (its yaw minus true yaw) as a random walk. Defaults: a compass-based
// AHRS without GPS holds its heading to about 2 deg and wanders ~0.1 deg/sqrt(s) (the simulator's
// AHRS model: a constant offset plus a slower drift; kept from the scalar heading filter this state
// replaced).
struct HeadingBiasNoise {
  double initial_sigma_rad = 0.035;          // 2 deg
  double random_walk_rad_per_rts = 0.0017;   // 0.1 deg/sqrt(s)
};

// VO's scale k (measured ground displacement over the true one) as a random walk around 1. Its
// constant part is the focal length's calibration error (a few 0.1 % for a calibrated lens, more
// with focus and temperature) and the bias of the height above ground (baro offset, DEM bias); it
// wanders as they do. The frame-to-frame part of the height error stays in each VO covariance.
struct VoScaleNoise {
  double initial_sigma = 0.02;           // 2 %
  double random_walk_per_rts = 3.0e-4;   // 0.5 % in 5 min
};

// The camera's tilt that neither the filter's attitude nor the nominal mount has (about body x and
// y), as a random walk. Its constant part is the mount's misalignment left after the integrator's
// calibration (camera_to_body_rpy_deg); it wanders as the autopilot attitude's slow error does
// (vibration, acceleration in turns). At 800 m above ground 0.5 deg moves a satellite fix by 7 m.
struct CameraTiltNoise {
  double initial_sigma_rad = 0.0087;     // 0.5 deg per axis
  double random_walk_rad_per_rts = 3.5e-4;  // 0.02 deg/sqrt(s): 0.15 deg in a minute
};

// The camera's exposure time minus its frame timestamp, as a random walk around the camera config's
// time_offset_s (which the frame times already include). Unmeasured, a frame's stamp can be tens of
// milliseconds off its exposure (driver queueing, rolling readout, clock offset between the camera and
// the companion's clock); it wanders with exposure time and load. initial_sigma_s = 0 pins it at 0
// (the config's offset taken as exact).
struct CameraTimeNoise {
  double initial_sigma_s = 0.05;          // 50 ms: a judgment value for an unmeasured camera pipeline
  double random_walk_s_per_rts = 1.0e-4;  // 0.1 ms/sqrt(s): 3 ms in 15 min
  // The body rate behind the camera's pointing rate is the gyro averaged over this (first order):
  // a single sample's noise (vibration included) in the pointing rate biases the offset toward 0, the
  // errors-in-variables effect (measured: 5 % short at 100 ms on the test flights with single samples,
  // 0.1 % of MEMS noise density). A fixed wing's rates change over seconds; judgment value.
  double rate_smoothing_s = 0.05;
  // What a frame shows was exposed t_cam after its stamp, and the camera turns by the rate's integral
  // over [t, t + t_cam], not by t_cam times the rate at t: a roll-in or pull-up that begins inside the
  // window is seen by the frame but not by the stamp's rate, and biases t_cam low (docs/estimation.md).
  // So camera measurements (fixes, VO and its clones, the matcher's heading) wait until the IMU covers
  // this much after their stamp, and their body rate is the gyro's mean over the exposure's window
  // (at least rate_smoothing_s wide, centred on t + t_cam / 2, ending by t + this). It bounds the
  // |t_cam| the window follows exactly. 0: no wait, the smoothed gyro at the stamp (before session 18).
  double rate_window_s = 0.1;
};

// The autopilot's slow roll/pitch error (its reported angles minus the true ones), as a first-order
// Gauss-Markov process per axis: an AHRS without GPS velocity mistakes sustained acceleration (turns,
// climbs) for gravity and corrects it back over tens of seconds. Its white part is
// AttitudeAidConfig::sigma_roll_pitch_rad. sigma_rad = 0 disables the state (the AHRS tilt is then
// taken as unbiased, as before the state existed).
struct AhrsTiltNoise {
  double sigma_rad = 0.3 * std::numbers::pi / 180.0;  // per axis, stationary
  double tau_s = 60.0;        // correlation time
  // Discrete step: b' = phi b + w, phi = exp(-dt / tau), var(w) = sigma^2 (1 - phi^2).
  double phi(double dt_s) const;
  double step_variance(double dt_s) const;
};

// Uncertainty added while bridging an IMU gap at constant velocity (sample missing or late).
struct GapNoise {
  // A fixed wing manoeuvring unseen: a 35 deg banked turn is 6.9 m/s^2 of lateral acceleration, so a
  // gap during a turn leaves a velocity error of that order times the gap (live: a link outage).
  double accel_sigma_mps2 = 6.0;
  double rate_sigma_radps = 0.1;
};

// Nominal step over dt with the sample held: strapdown_step(x, gyro - b_g, accel - b_a, dt).
NominalState propagate_nominal(const NominalState& x, const Vector3d& gyro_meas_radps,
                               const Vector3d& accel_meas_mps2, double dt_s);

// Discrete error-state transition F (19x19) of that step, dx_{k+1} = F dx_k + w, evaluated at
// the nominal state x_k (before the step). With f = accel - b_a, w = gyro - b_g, R = R(q_k):
//   dp' = dp + dv dt - 1/2 dt^2 [R f]x dtheta - 1/2 dt^2 R db_a
//   dv' = dv        -      dt [R f]x dtheta -      dt R db_a
//   dtheta' = dtheta - dt R J_l(w dt) db_g          (global error: no rotation of dtheta itself)
//   db_a' = db_a,  db_g' = db_g,  db_yaw' = db_yaw,  dk' = dk,  db_tilt' = db_tilt,
//   db_ahrs_tilt' = phi db_ahrs_tilt                  (AhrsTiltNoise::phi),  dt_cam' = dt_cam
ErrCov error_transition(const NominalState& x, const Vector3d& gyro_meas_radps, const Vector3d& accel_meas_mps2,
                        double dt_s);

// Discrete process noise Q of one step: the accelerometer's sample noise n_a^2/dt held over dt
// enters v by dt and p by dt^2/2 (Qvv = n_a^2 dt, Qpv = n_a^2 dt^2/2, Qpp = n_a^2 dt^3/4), the
// gyro's enters dtheta by dt (Qθθ = n_g^2 dt), bias random walks add n_b^2 dt (Sola §5.4.3), the
// heading bias's, the VO scale's, the camera tilt's and the camera time offset's random walks
// likewise; the AHRS tilt's Gauss-Markov step adds sigma^2 (1 - phi^2).
ErrCov process_noise(const ImuNoise& noise, const HeadingBiasNoise& heading, const VoScaleNoise& scale,
                     const CameraTiltNoise& tilt, const AhrsTiltNoise& ahrs_tilt, const CameraTimeNoise& time,
                     double dt_s);

// P <- F P F^T + Q on the 22x22 filter block and P_xc <- F P_xc on the clone cross-covariance
// (clones do not move); block-sparse, no allocation. Equals the dense products exactly
// (tested), at about a quarter of the cost.
void propagate_covariance(AugCov& p, const NominalState& x, const Vector3d& gyro_meas_radps,
                          const Vector3d& accel_meas_mps2, double dt_s, const ImuNoise& noise,
                          const HeadingBiasNoise& heading, const VoScaleNoise& scale, const CameraTiltNoise& tilt,
                          const AhrsTiltNoise& ahrs_tilt, const CameraTimeNoise& time);

// The AHRS tilt error's expected value over dt: b' = phi b (applied after either nominal step).
void decay_ahrs_tilt(NominalState& x, const AhrsTiltNoise& ahrs_tilt, double dt_s);

// Bridging a gap of dt without IMU: constant velocity, attitude held, GapNoise added.
NominalState propagate_gap_nominal(const NominalState& x, double dt_s);
void propagate_gap_covariance(AugCov& p, double dt_s, const GapNoise& noise, const HeadingBiasNoise& heading,
                              const VoScaleNoise& scale, const CameraTiltNoise& tilt, const AhrsTiltNoise& ahrs_tilt,
                              const CameraTimeNoise& time);

// Keeps P symmetric (mirrors the average of the two triangles).
void symmetrize(AugCov& p);

}  // namespace orthonav::estimation::eskf

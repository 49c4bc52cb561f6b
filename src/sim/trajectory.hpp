// Fixed-wing kinematic flight model with waypoint/orbit guidance. It turns a flight plan in the
// local NED frame into the truth trajectory sampled at the IMU rate, generated so that the
// strapdown discretisation of estimation/strapdown.hpp reproduces it exactly from exact_imu().
#pragma once

#include <cstdint>
#include <memory>
#include <numbers>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace orthonav::sim {

inline constexpr double kDegToRad = std::numbers::pi / 180.0;
inline constexpr double kGravityMps2 = 9.80665;

// Limits and time constants of the airframe + autopilot inner loops (a 2-4 kg fixed wing).
struct AircraftLimits {
  double min_airspeed_mps = 15.0;
  double max_airspeed_mps = 35.0;
  double max_bank_rad = 35.0 * kDegToRad;
  double max_roll_rate_radps = 30.0 * kDegToRad;
  double max_climb_rate_mps = 3.0;
  double max_longitudinal_accel_mps2 = 1.5;
  double airspeed_time_constant_s = 3.0;      // first-order airspeed tracking
  double bank_time_constant_s = 0.5;          // first-order bank tracking (before the rate limit)
  double flight_path_time_constant_s = 1.5;   // first-order flight-path-angle tracking
  // Angle of attack at 1 g and the reference airspeed; it scales with load factor / airspeed^2.
  double trim_alpha_rad = 2.5 * kDegToRad;
  double alpha_reference_airspeed_mps = 25.0;
};

struct GuidanceParams {
  double max_bank_command_rad = 35.0 * kDegToRad;
  double course_gain_per_s = 0.35;               // commanded turn rate per radian of course error
  double approach_angle_rad = 60.0 * kDegToRad;  // course offset toward the leg when far from it
  double cross_track_scale_m = 60.0;             // cross-track error at which half that offset applies
  double acceptance_radius_m = 50.0;             // switch to the next waypoint inside this radius
  double orbit_gain = 2.5;                       // radial-error gain of the orbit vector field
  double altitude_gain_per_s = 0.25;             // commanded climb rate per metre of altitude error
  bool loop = true;  // at the end of the plan: repeat from the first item; false = orbit the last one
  double end_orbit_radius_m = 200.0;
};

// Constant wind plus mild, smooth gusts (a seeded sum of sinusoids, so velocity stays smooth).
class WindModel {
 public:
  WindModel() = default;
  // `from_deg`: direction the wind blows from, clockwise from north (meteorological convention).
  WindModel(double speed_mps, double from_deg, double gust_rms_mps, uint64_t seed);
  Eigen::Vector3d wind_ned_mps(double t_s) const;
  const Eigen::Vector3d& mean_ned_mps() const { return mean_ned_mps_; }

 private:
  struct Gust {
    int axis;
    double amplitude_mps, omega_radps, phase_rad;
  };
  Eigen::Vector3d mean_ned_mps_ = Eigen::Vector3d::Zero();
  std::vector<Gust> gusts_;
};

// One item of a flight plan, horizontal position in the local NED frame. An item with
// orbit_radius_m > 0 is an orbit about that point (clockwise when orbit_turns > 0, else
// counter-clockwise) for |orbit_turns| full turns; otherwise a waypoint to fly over.
struct PlanItem {
  Eigen::Vector2d ne_m = Eigen::Vector2d::Zero();
  double alt_agl_m = 400.0;
  double orbit_radius_m = 0.0;
  double orbit_turns = 0.0;
};

struct FlightParams {
  AircraftLimits limits;
  GuidanceParams guidance;
  WindModel wind;
  double airspeed_command_mps = 25.0;
  double ground_down_m = 0.0;  // NED down coordinate of the (flat) ground; altitude AGL = ground_down - p_down
};

// Truth at one IMU tick.
struct TruthState {
  double t_s = 0.0;
  Eigen::Vector3d p_ned_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q_body_to_ned = Eigen::Quaterniond::Identity();
  // Model internals, for checks and plots.
  double airspeed_mps = 0.0, bank_rad = 0.0, heading_rad = 0.0, flight_path_rad = 0.0;
  int plan_index = 0;
};

// Pose and velocity at an arbitrary time.
struct Pose {
  double t_s = 0.0;
  Eigen::Vector3d p_ned_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q_body_to_ned = Eigen::Quaterniond::Identity();
};

class Trajectory {
 public:
  Trajectory(std::vector<TruthState> states, double dt_s);

  const std::vector<TruthState>& states() const { return states_; }
  double dt_s() const { return dt_s_; }
  double end_time_s() const { return states_.back().t_s; }
  // Between ticks the motion follows the strapdown model (constant acceleration and body rate over
  // each tick), so the pose at any time is consistent with the IMU. Clamped to [0, end_time_s()].
  Pose at(double t_s) const;
  // Horizontal ground distance flown, metres.
  double ground_distance_m() const;

 private:
  std::vector<TruthState> states_;
  double dt_s_;
};

// The flight model stepped one tick at a time: guidance steers on the position and velocity it is
// given (the truth for a simulated flight; an autopilot's own estimate in closed loop, so that
// navigation errors move the aircraft). `fly` below is this model fed with its own truth.
class FlightModel {
 public:
  // Throws SimError on a plan with fewer than two items or non-finite inputs.
  FlightModel(std::vector<PlanItem> plan, const FlightParams& params, double rate_hz);
  ~FlightModel();
  FlightModel(FlightModel&&) noexcept;
  FlightModel& operator=(FlightModel&&) noexcept;

  // Truth at the current tick.
  TruthState state() const;
  // Advances one tick, steering on the truth.
  void step();
  // Advances one tick, steering on the given (perceived) horizontal position and velocity.
  void step(const Eigen::Vector2d& guide_ne_m, const Eigen::Vector2d& guide_v_ne_mps);
  double dt_s() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Flies `plan` from its first item (level, trimmed, heading toward the second item) for
// `duration_s`, sampling at `rate_hz`. The result has floor(duration * rate) + 2 ticks so the
// IMU (which needs tick k+1 for sample k) covers [0, duration]. Throws SimError on a plan
// with fewer than two items or non-finite inputs.
Trajectory fly(const std::vector<PlanItem>& plan, const FlightParams& params, double duration_s, double rate_hz);

// Attitude from the wind-axis angles: heading psi, flight path gamma, bank phi, then angle of
// attack alpha about the body y axis (coordinated flight: no sideslip).
Eigen::Quaterniond attitude_from_flight_angles(double heading_rad, double flight_path_rad, double bank_rad,
                                               double alpha_rad);

}  // namespace orthonav::sim

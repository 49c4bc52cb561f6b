#include "sim/trajectory.hpp"

#include <algorithm>
#include <cmath>

#include "geo/attitude.hpp"
#include "sim/random.hpp"
#include "sim/sim_error.hpp"

namespace orthonav::sim {

namespace {

constexpr double kPi = std::numbers::pi;

double sign_of(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }

// Continuous states of the point-mass model (air-relative).
struct ModelState {
  Eigen::Vector3d p_ned_m;
  double airspeed_mps, heading_rad, bank_rad, flight_path_rad;
};

Eigen::Vector3d air_velocity_ned(const ModelState& s) {
  const double cg = std::cos(s.flight_path_rad);
  return s.airspeed_mps *
         Eigen::Vector3d(cg * std::cos(s.heading_rad), cg * std::sin(s.heading_rad), -std::sin(s.flight_path_rad));
}

double alpha_rad(const ModelState& s, const AircraftLimits& lim) {
  // Lift ~ alpha * V^2 must carry the load factor n = cos(gamma) / cos(phi).
  const double n = std::cos(s.flight_path_rad) / std::cos(s.bank_rad);
  const double v_ratio = lim.alpha_reference_airspeed_mps / s.airspeed_mps;
  return lim.trim_alpha_rad * v_ratio * v_ratio * n;
}

struct Commands {
  double bank_rad = 0.0;
  double alt_agl_m = 0.0;
};

// Lateral guidance: course-error feedback on a path-following vector field (straight legs or orbits).
class Guidance {
 public:
  Guidance(const std::vector<PlanItem>& plan, const GuidanceParams& p) : plan_(plan), p_(p) {
    leg_start_ = plan_[0].ne_m;
    target_ = 1;
  }

  int target() const { return target_; }

  Commands update(const Eigen::Vector2d& ne_m, const Eigen::Vector2d& v_ne_mps) {
    const double ground_speed = std::max(v_ne_mps.norm(), 1.0);
    const double course = std::atan2(v_ne_mps.y(), v_ne_mps.x());
    double desired_course = course;
    double feedforward_rate = 0.0;
    double alt_cmd = plan_[target_ % plan_.size()].alt_agl_m;

    // At most a few item switches per tick (degenerate zero-length legs).
    for (int guard = 0; guard < 4; ++guard) {
      const PlanItem& item = current_item();
      alt_cmd = item.alt_agl_m;
      if (item.orbit_radius_m > 0.0) {
        const Eigen::Vector2d rel = ne_m - item.ne_m;
        const double d = rel.norm();
        const double theta = std::atan2(rel.y(), rel.x());
        const double lambda = item.orbit_turns >= 0.0 ? 1.0 : -1.0;  // +1 clockwise seen from above
        const double r = item.orbit_radius_m;
        if (!in_orbit_ && d < 1.5 * r) {
          in_orbit_ = true;
          orbit_angle_rad_ = 0.0;
          orbit_prev_theta_ = theta;
        }
        if (in_orbit_) {
          orbit_angle_rad_ += lambda * geo::wrap_pi(theta - orbit_prev_theta_);
          orbit_prev_theta_ = theta;
          if (!holding_ && orbit_angle_rad_ >= std::abs(item.orbit_turns) * 2.0 * kPi) {
            advance(ne_m);
            continue;
          }
          if (d > 0.5 * r && d < 1.5 * r) feedforward_rate = lambda * ground_speed / r;
        }
        desired_course = theta + lambda * (kPi / 2.0 + std::atan(p_.orbit_gain * (d - r) / r));
        break;
      }
      const Eigen::Vector2d leg = item.ne_m - leg_start_;
      const double leg_len = leg.norm();
      const double dist = (item.ne_m - ne_m).norm();
      const Eigen::Vector2d u = leg_len > 1e-6 ? Eigen::Vector2d(leg / leg_len) : Eigen::Vector2d(v_ne_mps / ground_speed);
      const Eigen::Vector2d rel = ne_m - leg_start_;
      const double along = u.dot(rel);
      if (dist < p_.acceptance_radius_m || along >= leg_len) {
        advance(item.ne_m);
        continue;
      }
      const double cross = u.x() * rel.y() - u.y() * rel.x();  // > 0 right of the leg
      const double leg_course = std::atan2(u.y(), u.x());
      desired_course = leg_course - p_.approach_angle_rad * (2.0 / kPi) * std::atan(cross / p_.cross_track_scale_m);
      break;
    }

    double err = geo::wrap_pi(desired_course - course);
    // Near +-180 deg keep turning the way we already turn instead of dithering.
    if (std::abs(err) > 150.0 * kDegToRad && turn_sign_ != 0.0 && sign_of(err) != turn_sign_) {
      err += turn_sign_ * 2.0 * kPi;
    }
    turn_sign_ = std::abs(err) > 20.0 * kDegToRad ? sign_of(err) : 0.0;
    const double rate_cmd = p_.course_gain_per_s * err + feedforward_rate;
    Commands c;
    c.bank_rad = std::clamp(std::atan(ground_speed * rate_cmd / kGravityMps2), -p_.max_bank_command_rad,
                            p_.max_bank_command_rad);
    c.alt_agl_m = alt_cmd;
    return c;
  }

 private:
  const PlanItem& current_item() const {
    if (holding_) return hold_item_;
    return plan_[target_];
  }

  void advance(const Eigen::Vector2d& leg_start) {
    leg_start_ = leg_start;
    in_orbit_ = false;
    if (target_ + 1 < static_cast<int>(plan_.size())) {
      ++target_;
    } else if (p_.loop) {
      target_ = 0;
    } else {
      holding_ = true;
      hold_item_ = plan_.back();
      hold_item_.orbit_radius_m = hold_item_.orbit_radius_m > 0.0 ? hold_item_.orbit_radius_m : p_.end_orbit_radius_m;
      hold_item_.orbit_turns = 1.0;
    }
  }

  const std::vector<PlanItem>& plan_;
  GuidanceParams p_;
  Eigen::Vector2d leg_start_;
  int target_;
  double turn_sign_ = 0.0;
  bool in_orbit_ = false;
  double orbit_angle_rad_ = 0.0, orbit_prev_theta_ = 0.0;
  bool holding_ = false;
  PlanItem hold_item_;
};

}  // namespace

WindModel::WindModel(double speed_mps, double from_deg, double gust_rms_mps, uint64_t seed) {
  const double from = from_deg * kDegToRad;
  // Blowing *from* `from`: the air moves toward from + 180 deg.
  mean_ned_mps_ = Eigen::Vector3d(-speed_mps * std::cos(from), -speed_mps * std::sin(from), 0.0);
  Rng rng(seed);
  constexpr int kPerAxis = 4;
  for (int axis = 0; axis < 3; ++axis) {
    const double axis_rms = axis == 2 ? 0.4 * gust_rms_mps : gust_rms_mps;
    // kPerAxis sinusoids of amplitude A have RMS A * sqrt(kPerAxis / 2).
    const double amplitude = axis_rms / std::sqrt(kPerAxis / 2.0);
    for (int i = 0; i < kPerAxis; ++i) {
      const double period_s = rng.uniform(6.0, 60.0);
      gusts_.push_back({axis, amplitude, 2.0 * kPi / period_s, rng.uniform(0.0, 2.0 * kPi)});
    }
  }
}

Eigen::Vector3d WindModel::wind_ned_mps(double t_s) const {
  Eigen::Vector3d w = mean_ned_mps_;
  for (const Gust& g : gusts_) w[g.axis] += g.amplitude_mps * std::sin(g.omega_radps * t_s + g.phase_rad);
  return w;
}

Eigen::Quaterniond attitude_from_flight_angles(double heading_rad, double flight_path_rad, double bank_rad,
                                               double alpha_rad) {
  return (Eigen::AngleAxisd(heading_rad, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(flight_path_rad, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(bank_rad, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(alpha_rad, Eigen::Vector3d::UnitY()))
      .normalized();
}

Trajectory::Trajectory(std::vector<TruthState> states, double dt_s) : states_(std::move(states)), dt_s_(dt_s) {
  if (states_.size() < 2) throw SimError("trajectory needs at least two samples");
}

Pose Trajectory::at(double t_s) const {
  const double t = std::clamp(t_s, 0.0, end_time_s());
  const auto last = static_cast<long>(states_.size()) - 2;
  const long k = std::clamp(static_cast<long>(std::floor(t / dt_s_)), 0L, last);
  const TruthState& s0 = states_[k];
  const TruthState& s1 = states_[k + 1];
  const double tau = t - s0.t_s;
  const Eigen::Vector3d a = (s1.v_ned_mps - s0.v_ned_mps) / dt_s_;
  Pose p;
  p.t_s = t;
  p.p_ned_m = s0.p_ned_m + s0.v_ned_mps * tau + 0.5 * a * tau * tau;
  p.v_ned_mps = s0.v_ned_mps + a * tau;
  const Eigen::Vector3d omega_dt = geo::quat_log(s0.q_body_to_ned.conjugate() * s1.q_body_to_ned);
  p.q_body_to_ned = (s0.q_body_to_ned * geo::quat_exp(omega_dt * (tau / dt_s_))).normalized();
  return p;
}

double Trajectory::ground_distance_m() const {
  double d = 0.0;
  for (size_t k = 1; k < states_.size(); ++k) d += (states_[k].p_ned_m - states_[k - 1].p_ned_m).head<2>().norm();
  return d;
}

namespace {

void check_plan(const std::vector<PlanItem>& plan, double rate_hz) {
  if (plan.size() < 2) throw SimError("a flight plan needs at least two items (waypoints)");
  if (!(rate_hz > 0.0) || !std::isfinite(rate_hz)) throw SimError("trajectory sample rate must be positive");
  for (const PlanItem& it : plan) {
    if (!it.ne_m.allFinite() || !std::isfinite(it.alt_agl_m) || it.alt_agl_m <= 0.0) {
      throw SimError("flight plan item with non-finite position or non-positive altitude above ground");
    }
  }
}

}  // namespace

struct FlightModel::Impl {
  Impl(std::vector<PlanItem> plan_in, const FlightParams& params_in, double rate_hz)
      : plan(std::move(plan_in)), params(params_in), dt(1.0 / rate_hz), rate(rate_hz), guidance(plan, params.guidance) {}
  std::vector<PlanItem> plan;  // Guidance keeps a reference: owned here, never resized
  FlightParams params;
  double dt, rate;
  double v_cmd = 0.0;
  long k = 0;
  ModelState s{};
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  Guidance guidance;
};

FlightModel::FlightModel(std::vector<PlanItem> plan, const FlightParams& params, double rate_hz) {
  check_plan(plan, rate_hz);
  impl_ = std::make_unique<Impl>(std::move(plan), params, rate_hz);
  Impl& m = *impl_;
  const AircraftLimits& lim = m.params.limits;
  m.v_cmd = std::clamp(m.params.airspeed_command_mps, lim.min_airspeed_mps, lim.max_airspeed_mps);
  ModelState& s = m.s;
  s.p_ned_m = Eigen::Vector3d(m.plan[0].ne_m.x(), m.plan[0].ne_m.y(), m.params.ground_down_m - m.plan[0].alt_agl_m);
  s.airspeed_mps = m.v_cmd;
  s.bank_rad = 0.0;
  s.flight_path_rad = 0.0;
  {
    // Heading that puts the ground track on the first leg (wind triangle).
    const Eigen::Vector2d to = m.plan[1].ne_m - m.plan[0].ne_m;
    const double course = to.norm() > 1e-6 ? std::atan2(to.y(), to.x()) : 0.0;
    const Eigen::Vector3d w = m.params.wind.wind_ned_mps(0.0);
    const double w_cross = -w.x() * std::sin(course) + w.y() * std::cos(course);
    s.heading_rad = course - std::asin(std::clamp(w_cross / s.airspeed_mps, -0.9, 0.9));
  }
  m.v = air_velocity_ned(s) + m.params.wind.wind_ned_mps(0.0);
}

FlightModel::~FlightModel() = default;
FlightModel::FlightModel(FlightModel&&) noexcept = default;
FlightModel& FlightModel::operator=(FlightModel&&) noexcept = default;

double FlightModel::dt_s() const { return impl_->dt; }

TruthState FlightModel::state() const {
  const Impl& m = *impl_;
  const ModelState& s = m.s;
  TruthState ts;
  ts.t_s = static_cast<double>(m.k) / m.rate;
  ts.p_ned_m = s.p_ned_m;
  ts.v_ned_mps = m.v;
  ts.q_body_to_ned = attitude_from_flight_angles(s.heading_rad, s.flight_path_rad, s.bank_rad, alpha_rad(s, m.params.limits));
  ts.airspeed_mps = s.airspeed_mps;
  ts.bank_rad = s.bank_rad;
  ts.heading_rad = s.heading_rad;
  ts.flight_path_rad = s.flight_path_rad;
  ts.plan_index = m.guidance.target();
  return ts;
}

void FlightModel::step() { step(impl_->s.p_ned_m.head<2>(), impl_->v.head<2>()); }

void FlightModel::step(const Eigen::Vector2d& guide_ne_m, const Eigen::Vector2d& guide_v_ne_mps) {
  Impl& m = *impl_;
  ModelState& s = m.s;
  const AircraftLimits& lim = m.params.limits;
  const double dt = m.dt;
  const double t = static_cast<double>(m.k) / m.rate;
  const Eigen::Vector3d wind = m.params.wind.wind_ned_mps(t);
  const Commands cmd = m.guidance.update(guide_ne_m, guide_v_ne_mps);

  // Airspeed: first-order with an acceleration limit.
  s.airspeed_mps += dt * std::clamp((m.v_cmd - s.airspeed_mps) / lim.airspeed_time_constant_s,
                                    -lim.max_longitudinal_accel_mps2, lim.max_longitudinal_accel_mps2);
  // Bank: first-order, roll-rate limited, hard bank limit.
  const double bank_cmd = std::clamp(cmd.bank_rad, -lim.max_bank_rad, lim.max_bank_rad);
  const double roll_rate = std::clamp((bank_cmd - s.bank_rad) / lim.bank_time_constant_s, -lim.max_roll_rate_radps,
                                      lim.max_roll_rate_radps);
  const double bank_before = s.bank_rad;
  s.bank_rad = std::clamp(s.bank_rad + dt * roll_rate, -lim.max_bank_rad, lim.max_bank_rad);
  // Coordinated turn (trapezoidal in bank so the heading rate follows the bank smoothly).
  const double tan_bank = 0.5 * (std::tan(bank_before) + std::tan(s.bank_rad));
  s.heading_rad = geo::wrap_pi(s.heading_rad + dt * kGravityMps2 * tan_bank / s.airspeed_mps);
  // Altitude hold through the flight-path angle; the vertical wind is compensated.
  const double alt_agl = m.params.ground_down_m - s.p_ned_m.z();
  const double climb_cmd = std::clamp(m.params.guidance.altitude_gain_per_s * (cmd.alt_agl_m - alt_agl),
                                      -lim.max_climb_rate_mps, lim.max_climb_rate_mps);
  const double sin_gamma_cmd = std::clamp((climb_cmd + wind.z()) / s.airspeed_mps, -0.3, 0.3);
  s.flight_path_rad += dt * (std::asin(sin_gamma_cmd) - s.flight_path_rad) / lim.flight_path_time_constant_s;

  // Exact-IMU contract: position from the velocity sequence with a_k = (v_{k+1} - v_k) / dt.
  const Eigen::Vector3d v_next = air_velocity_ned(s) + m.params.wind.wind_ned_mps(static_cast<double>(m.k + 1) / m.rate);
  const Eigen::Vector3d a = (v_next - m.v) / dt;
  s.p_ned_m = s.p_ned_m + m.v * dt + 0.5 * a * dt * dt;
  m.v = v_next;
  ++m.k;
}

Trajectory fly(const std::vector<PlanItem>& plan, const FlightParams& params, double duration_s, double rate_hz) {
  check_plan(plan, rate_hz);
  if (!(duration_s > 0.0) || !std::isfinite(duration_s)) throw SimError("flight duration must be positive");
  const long n_ticks = static_cast<long>(std::floor(duration_s * rate_hz + 1e-9)) + 2;
  FlightModel model(plan, params, rate_hz);
  std::vector<TruthState> out;
  out.reserve(static_cast<size_t>(n_ticks));
  for (long k = 0; k < n_ticks; ++k) {
    out.push_back(model.state());
    if (k + 1 == n_ticks) break;
    model.step();
  }
  return Trajectory(std::move(out), 1.0 / rate_hz);
}

}  // namespace orthonav::sim

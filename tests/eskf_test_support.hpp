// Test support for the ESKF: an in-memory fixed-wing flight generator whose IMU satisfies the
// strapdown contract exactly (turns, climbs, wind), IMU/telemetry noise drawn from the filter's
// own noise model (for consistency tests), TEST measurement sources built from truth + noise
// (VO displacement, satellite fixes: clearly test sources, not vision), and a runner that feeds
// a filter in time order and records errors against truth. Fast: no images.
#pragma once

#include <cmath>
#include <complex>
#include <deque>
#include <functional>
#include <numbers>
#include <optional>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include "estimation/chi_square.hpp"
#include "estimation/eskf.hpp"
#include "estimation/eskf_measurements.hpp"
#include "estimation/strapdown.hpp"
#include "geo/attitude.hpp"

namespace eskf_test {

using namespace orthonav::estimation;
using namespace orthonav::estimation::eskf;
namespace geo = orthonav::geo;

inline constexpr double kDeg = 0.017453292519943295;

// One flight segment; turn and climb are commanded smoothly over the segment.
struct Segment {
  double duration_s = 10.0;
  double turn_deg = 0.0;     // total heading change (positive = right / clockwise)
  double climb_mps = 0.0;    // target climb rate (first-order, 2 s)
  double accel_mps2 = 0.0;   // airspeed change rate
};

struct Profile {
  double airspeed_mps = 25.0;
  Eigen::Vector3d wind_ned_mps = Eigen::Vector3d::Zero();
  double heading0_deg = 0.0;
  double rate_hz = 200.0;
  double t0_s = 0.0;
  std::vector<Segment> segments;
};

struct Truth {
  double t_s = 0.0;
  Eigen::Vector3d p_ned_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
};

struct Sample {
  double t_s = 0.0;
  Eigen::Vector3d gyro_radps = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_mps2 = Eigen::Vector3d::Zero();
};

struct Flight {
  double dt_s = 0.005;
  std::vector<Truth> truth;   // one per tick
  std::vector<Sample> imu;    // exact, imu[k] held over [t_k, t_k+1]

  double end_s() const { return truth.back().t_s; }
  // Truth at any time between ticks, by the same mechanisation (exact); before the first tick and after
  // the last, the end's sample extrapolated (a late camera's first frame shows the world before t0).
  Truth at(double t_s) const {
    const double rel = (t_s - truth.front().t_s) / dt_s;
    size_t k = rel <= 0.0 ? 0 : static_cast<size_t>(std::floor(rel + 1e-9));
    if (k >= imu.size()) k = imu.size() - 1;
    const double tau = t_s - truth[k].t_s;
    NavState s{truth[k].p_ned_m, truth[k].v_ned_mps, truth[k].q};
    if (tau != 0.0) s = strapdown_step(s, imu[k].gyro_radps, imu[k].accel_mps2, tau);
    Truth out;
    out.t_s = t_s;
    out.p_ned_m = s.p_ned_m;
    out.v_ned_mps = s.v_ned_mps;
    out.q = s.q_body_to_ned;
    return out;
  }
};

inline Flight generate(const Profile& prof) {
  Flight f;
  f.dt_s = 1.0 / prof.rate_hz;
  const double dt = f.dt_s;
  double total = 0.0;
  for (const Segment& s : prof.segments) total += s.duration_s;
  const size_t n = static_cast<size_t>(std::llround(total / dt)) + 2;
  std::vector<Eigen::Quaterniond> q(n);
  std::vector<Eigen::Vector3d> v(n);
  double psi = prof.heading0_deg * kDeg, airspeed = prof.airspeed_mps, hdot = 0.0;
  size_t seg = 0;
  double seg_start = 0.0;
  for (size_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * dt;
    while (seg + 1 < prof.segments.size() && t >= seg_start + prof.segments[seg].duration_s) {
      seg_start += prof.segments[seg].duration_s;
      ++seg;
    }
    const Segment& s = prof.segments[seg];
    const double tau = std::clamp((t - seg_start) / s.duration_s, 0.0, 1.0);
    const double psi_dot = s.turn_deg * kDeg / s.duration_s * (1.0 - std::cos(2.0 * std::numbers::pi * tau));
    const double gamma = std::asin(std::clamp(hdot / airspeed, -0.5, 0.5));
    const Eigen::Vector3d v_air(airspeed * std::cos(gamma) * std::cos(psi), airspeed * std::cos(gamma) * std::sin(psi),
                                -airspeed * std::sin(gamma));
    v[k] = v_air + prof.wind_ned_mps;
    const double bank = std::atan(airspeed * psi_dot / kGravityMps2);
    q[k] = geo::quat_from_euler({bank, gamma + 3.0 * kDeg, psi});
    // advance the commands
    psi += psi_dot * dt;
    airspeed += s.accel_mps2 * dt;
    hdot += (s.climb_mps - hdot) * dt / 2.0;
  }
  f.truth.resize(n);
  f.imu.resize(n - 1);
  f.truth[0].t_s = prof.t0_s;
  f.truth[0].v_ned_mps = v[0];
  f.truth[0].q = q[0];
  for (size_t k = 0; k + 1 < n; ++k) {
    Sample& s = f.imu[k];
    s.t_s = f.truth[k].t_s;
    const Eigen::Quaterniond& qk = f.truth[k].q;
    s.gyro_radps = geo::quat_log(qk.conjugate() * q[k + 1]) / dt;
    const Eigen::Vector3d a_ned = (v[k + 1] - f.truth[k].v_ned_mps) / dt;
    s.accel_mps2 = qk.conjugate() * (a_ned - kGravityNed);
    // The truth IS the mechanisation of the exact IMU (the simulator's contract).
    const NavState next = strapdown_step({f.truth[k].p_ned_m, f.truth[k].v_ned_mps, qk}, s.gyro_radps, s.accel_mps2, dt);
    f.truth[k + 1].t_s = prof.t0_s + static_cast<double>(k + 1) * dt;
    f.truth[k + 1].p_ned_m = next.p_ned_m;
    f.truth[k + 1].v_ned_mps = next.v_ned_mps;
    f.truth[k + 1].q = next.q_body_to_ned;
  }
  return f;
}

// Draws from the filter's own noise model: biases start ~N(0, initial sigma) and random-walk,
// each sample gets white noise of density * sqrt(rate).
struct ImuErrorsDrawn {
  std::vector<Eigen::Vector3d> b_accel, b_gyro;  // per sample, the true bias
};

inline std::vector<Sample> noisy_imu(const Flight& f, const ImuNoise& n, std::mt19937_64& rng,
                                     ImuErrorsDrawn* drawn = nullptr, bool start_with_bias = true) {
  std::normal_distribution<double> nd(0.0, 1.0);
  auto v3 = [&](double s) { return Eigen::Vector3d(s * nd(rng), s * nd(rng), s * nd(rng)); };
  const double dt = f.dt_s;
  Eigen::Vector3d ba = start_with_bias ? v3(n.accel_bias_initial_sigma_mps2) : Eigen::Vector3d::Zero();
  Eigen::Vector3d bg = start_with_bias ? v3(n.gyro_bias_initial_sigma_radps) : Eigen::Vector3d::Zero();
  std::vector<Sample> out(f.imu.size());
  if (drawn) {
    drawn->b_accel.resize(f.imu.size());
    drawn->b_gyro.resize(f.imu.size());
  }
  for (size_t k = 0; k < f.imu.size(); ++k) {
    out[k].t_s = f.imu[k].t_s;
    out[k].gyro_radps = f.imu[k].gyro_radps + bg + v3(n.gyro_noise_density_radps_per_rthz / std::sqrt(dt));
    out[k].accel_mps2 = f.imu[k].accel_mps2 + ba + v3(n.accel_noise_density_mps2_per_rthz / std::sqrt(dt));
    if (drawn) {
      drawn->b_accel[k] = ba;
      drawn->b_gyro[k] = bg;
    }
    ba += v3(n.accel_bias_random_walk_mps2_per_rts * std::sqrt(dt));
    bg += v3(n.gyro_bias_random_walk_radps_per_rts * std::sqrt(dt));
  }
  return out;
}

// A config whose noise model matches what noisy_imu/the runner draw (for NEES/consistency): no
// floors for correlated errors, because the test errors are white (the AHRS heading bias the
// runner draws is the filter's own random-walk model).
inline EskfConfig matched_config() {
  EskfConfig c;
  c.altitude.floor_sigma_m = 0.0;
  return c;
}

// What a nadir measurement (the matcher's fix, VO's pair) makes of a frame, computed exactly: the
// frame was exposed at p_cam with the camera along q_cam, but the pipeline puts each ground point on the
// flat ground (height_m below the camera) with the attitude q_placed, relative to the camera's nadir,
// and fits a similarity through such points (here a 9 x 9 grid, +-0.3 height round the line of sight).
// The filter's model of it (nadir_fit_gain, camera_pointing_rate_ne) is first order; this is not.
struct PlacedFrame {
  Eigen::Vector3d p_cam_ned_m = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q_cam = Eigen::Quaterniond::Identity();
  Eigen::Quaterniond q_placed = Eigen::Quaterniond::Identity();
  double height_m = 0.0;

  Eigen::Vector2d place(const Eigen::Vector3d& g_ned) const {
    const Eigen::Vector3d w = q_placed * (q_cam.conjugate() * (g_ned - p_cam_ned_m));
    return height_m * w.head<2>() / w.z();
  }
  std::vector<Eigen::Vector3d> ground_grid() const {
    const Eigen::Vector3d ray = q_cam * Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d centre = p_cam_ned_m + height_m / ray.z() * ray;
    std::vector<Eigen::Vector3d> g;
    for (int i = -4; i <= 4; ++i)
      for (int j = -4; j <= 4; ++j) g.push_back(centre + 0.3 * height_m / 4.0 * Eigen::Vector3d(i, j, 0.0));
    return g;
  }
};

// A frame from a camera tilted off its mount by b (about body x, y), placed with x's attitude alone.
inline PlacedFrame tilted_frame(const NominalState& x, const Eigen::Vector2d& b, double height_m) {
  PlacedFrame f;
  f.q_placed = x.q_body_to_ned;
  f.q_cam = x.q_body_to_ned * geo::quat_exp(Eigen::Vector3d(b.x(), b.y(), 0.0));
  f.height_m = height_m;
  return f;
}

// The least-squares similarity b = s R a + t (complex numbers: b = z a + t); where a = 0 lands.
inline Eigen::Vector2d similarity_origin(const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b) {
  using C = std::complex<double>;
  C ma(0, 0), mb(0, 0);
  for (size_t i = 0; i < a.size(); ++i) ma += C(a[i].x(), a[i].y()), mb += C(b[i].x(), b[i].y());
  ma /= double(a.size()), mb /= double(b.size());
  C num(0, 0);
  double den = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    const C da = C(a[i].x(), a[i].y()) - ma, db = C(b[i].x(), b[i].y()) - mb;
    num += db * std::conj(da), den += std::norm(da);
  }
  const C t = mb - num / den * ma;
  return {t.real(), t.imag()};
}

// The rotation of that fit, b = s R(angle) a + t: how far the placed frame is turned against the world
// (the matcher reads it as heading).
inline double similarity_angle(const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b) {
  using C = std::complex<double>;
  C ma(0, 0), mb(0, 0);
  for (size_t i = 0; i < a.size(); ++i) ma += C(a[i].x(), a[i].y()), mb += C(b[i].x(), b[i].y());
  ma /= double(a.size()), mb /= double(b.size());
  C num(0, 0);
  for (size_t i = 0; i < a.size(); ++i) num += (C(b[i].x(), b[i].y()) - mb) * std::conj(C(a[i].x(), a[i].y()) - ma);
  return std::arg(num);
}

inline double fitted_turn_rad(const PlacedFrame& f) {
  std::vector<Eigen::Vector2d> a, b;
  for (const Eigen::Vector3d& g : f.ground_grid()) a.push_back(f.place(g)), b.push_back(g.head<2>());
  return similarity_angle(a, b);
}

// The matcher's fix: where the frame's placed nadir lands in the world (north, east).
inline Eigen::Vector2d fitted_nadir_ne(const PlacedFrame& f) {
  std::vector<Eigen::Vector2d> a, b;
  for (const Eigen::Vector3d& g : f.ground_grid()) a.push_back(f.place(g)), b.push_back(g.head<2>());
  return similarity_origin(a, b);
}

// VO's displacement: where frame 1's placed nadir lands in frame 0's placed coordinates.
inline Eigen::Vector2d fitted_displacement_ne(const PlacedFrame& f0, const PlacedFrame& f1) {
  std::vector<Eigen::Vector2d> a, b;
  for (const Eigen::Vector3d& g : f1.ground_grid()) a.push_back(f1.place(g)), b.push_back(f0.place(g));
  return similarity_origin(a, b);
}

struct RunOptions {
  double frame_rate_hz = 3.0;
  bool attitude = true;
  bool altitude = true;
  double vo_sigma_m = 0.0;          // > 0: TEST VO displacement source (truth + noise)
  double vo_scale = 1.0;            // VO's true scale k (measured displacement over true)
  // VO rotated with the AHRS yaw minus the filter's heading bias so far, as the pipeline does
  // (false: with the raw AHRS yaw, so the measurements do not depend on the filter's state)
  bool vo_corrected_by_filter = true;
  double sat_every_s = 0.0;         // > 0: TEST satellite fixes (truth + noise)
  double sat_sigma_m = 5.0;         // per axis
  double sat_delay_s = 0.0;         // arrival latency (0: fused at its frame time, before the next IMU)
  double vo_delay_s = 0.0;          // VO arrival latency
  double sat_start_s = 0.0;         // no fixes before this time
  double sat_stop_s = 1e9;          // no fixes after this time
  bool sat_geodetic = false;        // lat/lon path (else local NE)
  // > 0 (with sat_geodetic): each fix is taken by a camera this high above the ground, tilted off its
  // mount by camera_tilt_rad (about body x, y), and says so (the filter's camera-tilt lever).
  double sat_camera_height_m = 0.0;
  Eigen::Vector2d camera_tilt_rad = Eigen::Vector2d::Zero();
  // With sat_camera_height_m: each fix's frame was placed with the filter's roll/pitch (as the
  // pipeline does), so the filter's tilt error moves it too, and the fix says so.
  bool sat_tilt_from_filter = false;
  // > 0: VO's frames come from that tilted camera at this height too, so in a turn VO sees the
  // change of the tilt's shift (a straight leg's cancels); vo_lever_told: and the filter is told the
  // lever (mark_frame, fuse_vo), as the pipeline does (the tilt term also needs EskfConfig::vo_camera_tilt).
  double vo_camera_height_m = 0.0;
  bool vo_lever_told = true;
  // The camera's exposure this long after each frame's stamp (the filter's t_cam state): VO, the
  // satellite fixes from a camera height and the matcher's headings show the world then, while the
  // frame's attitude and stamp are the stamp's; so what they show moves with the aircraft and, at a
  // height, with the line of sight's swing over that time.
  double camera_time_offset_s = 0.0;
  // > 0: the autopilot's roll and pitch carry a slow error (reported minus true), a Gauss-Markov
  // process of this sigma and ahrs_tilt_tau_s per axis, started in its stationary distribution.
  double ahrs_tilt_sigma_rad = 0.0;
  double ahrs_tilt_tau_s = 30.0;
  double init_sigma_h_m = 5.0;      // start-up fix DRMS (position error drawn accordingly)
  double init_sigma_v_mps = 0.5;
  double alt0_m = 500.0;
  geo::LatLonAlt origin{46.80, 10.20, 500.0};
  double eval_every_s = 1.0;
  double eval_offset_s = 0.0;       // first evaluation at t0 + eval_every_s + eval_offset_s
  // The AHRS heading bias (reported yaw minus true yaw) drawn from the filter's HeadingBiasNoise:
  // N(0, initial sigma) at the start, then its random walk; ahrs_yaw_bias_rad overrides the start.
  bool ahrs_yaw_bias = true;
  std::optional<double> ahrs_yaw_bias_rad;
  double heading_every_s = 0.0;     // > 0: TEST true-heading source (the matcher's yaw: truth + noise)
  double heading_sigma_rad = 0.5 * kDeg;
  // Optional: replaces the fix about to be fused (integrity tests). Return false to drop it.
  std::function<bool(double t, Eigen::Vector2d& z_ne, Eigen::Matrix2d& r)> sat_hook;
  // Optional: the autopilot's ATTITUDE and altitude at a frame time from another error model (the
  // simulator's); given the truth attitude and altitude, fills what the autopilot reports.
  std::function<void(double t, const Eigen::Quaterniond& q, double alt_m, geo::EulerRad& att, double& alt_out)>
      telemetry;
  // Optional: told the outcome of every satellite fix when it is submitted.
  std::function<void(double t, FusionOutcome outcome)> sat_outcome;
};

// The tilt tests' flight aids: VO every frame, a satellite fix every 3 s (3 m per axis, 0.5 s late)
// from a camera camera_height_m above the ground, evaluated every 2 s.
inline RunOptions vo_and_fixes_from_height(double camera_height_m) {
  RunOptions o;
  o.vo_sigma_m = 0.5;
  o.sat_every_s = 3.0;
  o.sat_sigma_m = 3.0;
  o.sat_delay_s = 0.5;
  o.sat_geodetic = true;
  o.sat_camera_height_m = camera_height_m;
  o.eval_every_s = 2.0;
  return o;
}

struct Epoch {
  double t_s = 0.0;
  double ahrs_yaw_bias_rad = 0.0;       // the true bias then
  ErrVector error = ErrVector::Zero();  // truth (-) estimate
  ErrCov p = ErrCov::Zero();
};

struct RunResult {
  std::vector<Epoch> epochs;
  std::vector<GpsOutputSnapshot> outputs;  // predictor at each evaluation time
  std::vector<double> horiz_error_m;       // true horizontal error at each evaluation time
};

// RMS of the true horizontal error over the evaluations at or after t_s.
inline double rms_error_after(const RunResult& r, double t_s) {
  double s = 0.0;
  int n = 0;
  for (size_t k = 0; k < r.epochs.size(); ++k) {
    if (r.epochs[k].t_s < t_s) continue;
    s += r.horiz_error_m[k] * r.horiz_error_m[k];
    ++n;
  }
  return n ? std::sqrt(s / n) : 0.0;
}

inline double nees(const Epoch& e, int offset, int size) {
  const Eigen::MatrixXd p = e.p.block(offset, offset, size, size);
  const Eigen::VectorXd x = e.error.segment(offset, size);
  return x.dot(p.ldlt().solve(x));
}

// Consistency of one state block over seeded runs: add each run's NEES of the block at every
// evaluation epoch, then compare the run average at each epoch with the chi-square 95 % band of
// dof x runs (divided by runs).
struct NeesOverRuns {
  std::vector<std::vector<double>> per_epoch;  // [epoch][run]
  void add(const RunResult& r, int offset, int size) {
    if (per_epoch.empty()) per_epoch.resize(r.epochs.size());
    for (size_t k = 0; k < r.epochs.size() && k < per_epoch.size(); ++k)
      per_epoch[k].push_back(nees(r.epochs[k], offset, size));
  }
  struct Band {
    double mean = 0.0, lo = 0.0, hi = 0.0;  // mean over the epochs of the run average; the band
    int inside = 0, epochs = 0;             // epochs whose run average lies inside it
  };
  Band band(int dof) const {
    Band b;
    b.epochs = static_cast<int>(per_epoch.size());
    for (const auto& v : per_epoch) {
      const int runs = static_cast<int>(v.size());
      const double lo = chi2_quantile(dof * runs, 0.025) / runs, hi = chi2_quantile(dof * runs, 0.975) / runs;
      double m = 0.0;
      for (double x : v) m += x / runs;
      b.mean += m / b.epochs;
      b.inside += m >= lo && m <= hi;
      b.lo = lo, b.hi = hi;
    }
    return b;
  }
};

// The filter started exactly on the flight's first truth (at the tests' origin, with its velocity and
// attitude): for tests of the filter's mechanics rather than of its start-up.
inline void start_at_truth(Eskf& filter, const Flight& f) {
  InitialFix fix;
  fix.position = {46.8, 10.2, 500.0};
  fix.v_ned_mps = f.truth.front().v_ned_mps;
  filter.initialize(fix);
  filter.fuse_attitude(0.0, geo::euler_from_quat(f.truth.front().q));
}

inline RunResult run(const Flight& f, const std::vector<Sample>& imu, Eskf& filter, const RunOptions& o,
                     std::mt19937_64& rng, const ImuErrorsDrawn* bias_truth = nullptr) {
  std::normal_distribution<double> nd(0.0, 1.0);
  const geo::LocalFrame frame(o.origin);
  const Truth t0 = f.truth.front();
  InitialFix fix;
  fix.t_s = t0.t_s;
  const double s_axis = o.init_sigma_h_m / std::sqrt(2.0);
  const Eigen::Vector3d p0_est(t0.p_ned_m.x() + s_axis * nd(rng), t0.p_ned_m.y() + s_axis * nd(rng), t0.p_ned_m.z());
  // The local frame origin is the *estimated* start: the truth is shifted into that frame.
  fix.position = frame.from_ned(p0_est);
  fix.sigma_h_m = o.init_sigma_h_m;
  fix.v_ned_mps = t0.v_ned_mps + Eigen::Vector3d(nd(rng), nd(rng), nd(rng)) * o.init_sigma_v_mps;
  fix.sigma_v_mps = o.init_sigma_v_mps;
  filter.initialize(fix);
  const HeadingBiasNoise& hb = filter.config().heading_bias;
  double b_yaw = !o.ahrs_yaw_bias ? 0.0 : o.ahrs_yaw_bias_rad ? *o.ahrs_yaw_bias_rad : hb.initial_sigma_rad * nd(rng);
  Eigen::Vector2d b_tilt = Eigen::Vector2d::Zero();
  if (o.ahrs_tilt_sigma_rad > 0.0) b_tilt = o.ahrs_tilt_sigma_rad * Eigen::Vector2d(nd(rng), nd(rng));
  if (o.attitude) {
    // The autopilot's attitude at start-up aligns the filter at once.
    const geo::EulerRad e = geo::euler_from_quat(t0.q);
    const EskfConfig& cfg = filter.config();
    filter.fuse_attitude(t0.t_s, {e.roll + b_tilt.x() + cfg.attitude.sigma_roll_pitch_rad * nd(rng),
                                  e.pitch + b_tilt.y() + cfg.attitude.sigma_roll_pitch_rad * nd(rng),
                                  e.yaw + b_yaw + cfg.attitude.sigma_yaw_rad * nd(rng)});
  }
  const geo::LocalFrame est_frame(fix.position);
  const Eigen::Vector3d shift = -p0_est;  // truth in the filter's frame: p_true + shift (flat approx.)
  const double alt0 = fix.position.alt_m;
  const EskfConfig& c = filter.config();

  struct Pending {
    double arrive_s;
    double t_s;
    Eigen::Vector2d z;
    Eigen::Matrix2d r;
    double t0_s = 0.0;  // VO only
    double heading_offset_rad = 0.0;  // VO only: the heading bias it was rotated with
    double lever_m = 0.0;             // VO only: the camera's height told at t1
  };
  std::deque<Pending> sats, vos;
  auto deliver_sat = [&](const Pending& s) {
    FusionOutcome out;
    if (o.sat_geodetic) {
      const geo::LatLonAlt ll = est_frame.from_ned({s.z.x(), s.z.y(), f.at(s.t_s).p_ned_m.z() + shift.z()});
      out = filter.fuse_satellite(s.t_s, {ll.lat_deg, ll.lon_deg}, s.r,
                                  CameraPointing{o.sat_camera_height_m, o.sat_tilt_from_filter});
    } else {
      out = filter.fuse_position_ne(s.t_s, s.z, s.r);
    }
    if (o.sat_outcome) o.sat_outcome(s.t_s, out);
  };
  RunResult res;
  const double frame_dt = 1.0 / o.frame_rate_hz;
  double next_frame = t0.t_s + frame_dt, next_sat = t0.t_s + o.sat_every_s, next_eval = t0.t_s + o.eval_every_s + o.eval_offset_s;
  double next_heading = t0.t_s + o.heading_every_s;
  double last_frame = t0.t_s;
  const double vo_lever_m = o.vo_lever_told ? o.vo_camera_height_m : 0.0;
  // The frame stamped t as a nadir measurement sees it (PlacedFrame): exposed camera_time_offset_s
  // later, from a camera tilted off its mount by camera_tilt_rad, over flat ground height_m below it
  // then; placed with q_placed (the stamp's attitude, or the filter's).
  auto placed_frame = [&f, &o, &shift](double height_m, double t, const Eigen::Quaterniond& q_placed) {
    const Truth exposed = f.at(t + o.camera_time_offset_s);
    PlacedFrame p;
    p.p_cam_ned_m = exposed.p_ned_m + shift;
    p.q_cam = exposed.q * geo::quat_exp(Eigen::Vector3d(o.camera_tilt_rad.x(), o.camera_tilt_rad.y(), 0.0));
    p.q_placed = q_placed;
    p.height_m = height_m;
    return p;
  };
  filter.mark_frame(t0.t_s, vo_lever_m);
  for (size_t k = 0; k < imu.size(); ++k) {
    const double t = imu[k].t_s;
    filter.on_imu(t, imu[k].gyro_radps, imu[k].accel_mps2);
    while (!sats.empty() && sats.front().arrive_s <= t) {
      deliver_sat(sats.front());
      sats.pop_front();
    }
    while (!vos.empty() && vos.front().arrive_s <= t) {
      filter.fuse_vo(vos.front().t0_s, vos.front().t_s, vos.front().z, vos.front().r, vos.front().heading_offset_rad,
                     vos.front().lever_m);
      vos.pop_front();
    }
    if (t + 1e-9 >= next_eval) {
      Truth tr = f.at(t);
      NominalState truth;
      truth.p_ned_m = tr.p_ned_m + shift;
      truth.v_ned_mps = tr.v_ned_mps;
      truth.q_body_to_ned = tr.q;
      if (bias_truth) {
        truth.b_accel_mps2 = bias_truth->b_accel[k];
        truth.b_gyro_radps = bias_truth->b_gyro[k];
      }
      truth.b_ahrs_yaw_rad = b_yaw;
      truth.k_vo = o.vo_scale;
      truth.b_cam_tilt_rad = o.camera_tilt_rad;
      truth.b_ahrs_tilt_rad = b_tilt;
      truth.t_cam_s = o.camera_time_offset_s;
      Epoch e;
      e.t_s = t;
      e.ahrs_yaw_bias_rad = b_yaw;
      e.error = difference(truth, filter.state());
      e.p = filter.covariance();
      res.epochs.push_back(e);
      res.outputs.push_back(filter.predictor().predict(t));
      res.horiz_error_m.push_back(e.error.head<2>().norm());
      next_eval += o.eval_every_s;
    }
    // Frame-time telemetry and test aids, stamped at the frame time (between IMU ticks).
    const double t_next = k + 1 < imu.size() ? imu[k + 1].t_s : t + f.dt_s;
    while (next_frame < t_next && next_frame <= f.end_s()) {
      const double tf = next_frame;
      const Truth tr = f.at(tf);
      if (o.ahrs_yaw_bias) b_yaw += hb.random_walk_rad_per_rts * std::sqrt(frame_dt) * nd(rng);
      if (o.ahrs_tilt_sigma_rad > 0.0) {
        const double phi = std::exp(-frame_dt / o.ahrs_tilt_tau_s);
        b_tilt = phi * b_tilt + o.ahrs_tilt_sigma_rad * std::sqrt(1.0 - phi * phi) * Eigen::Vector2d(nd(rng), nd(rng));
      }
      const Eigen::Vector3d p_true = tr.p_ned_m + shift;
      const double alt_true = alt0 - p_true.z() + p_true.head<2>().squaredNorm() / (2.0 * kEarthRadiusM);
      if (o.telemetry) {
        geo::EulerRad att;
        double alt = 0.0;
        o.telemetry(tf, tr.q, alt_true, att, alt);
        if (o.attitude) filter.fuse_attitude(tf, att);
        if (o.altitude) filter.fuse_altitude(tf, alt);
      } else {
        if (o.attitude) {
          const geo::EulerRad e = geo::euler_from_quat(tr.q);
          filter.fuse_attitude(tf, {e.roll + b_tilt.x() + c.attitude.sigma_roll_pitch_rad * nd(rng),
                                    e.pitch + b_tilt.y() + c.attitude.sigma_roll_pitch_rad * nd(rng),
                                    e.yaw + b_yaw + c.attitude.sigma_yaw_rad * nd(rng)});
        }
        if (o.altitude) filter.fuse_altitude(tf, alt_true + c.altitude.sigma_m * nd(rng));
      }
      if (o.vo_sigma_m > 0.0) {
        // As the pipeline makes it: scaled by VO's k, rotated with the AHRS yaw (truth + b) minus
        // the heading bias the filter has estimated so far.
        const double used = o.vo_corrected_by_filter ? filter.ahrs_yaw_bias_rad() : 0.0, a = b_yaw - used;
        Eigen::Matrix2d rot;
        rot << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
        Eigen::Vector2d seen;
        if (o.vo_camera_height_m > 0.0) {
          // Both frames over the ground height_m below the later one; each placed with its stamp's attitude.
          const Truth before = f.at(last_frame);
          PlacedFrame f1 = placed_frame(o.vo_camera_height_m, tf, tr.q), f0 = placed_frame(0.0, last_frame, before.q);
          f0.height_m = o.vo_camera_height_m + f1.p_cam_ned_m.z() - f0.p_cam_ned_m.z();
          seen = fitted_displacement_ne(f0, f1);
        } else {
          seen = (f.at(tf + o.camera_time_offset_s).p_ned_m - f.at(last_frame + o.camera_time_offset_s).p_ned_m).head<2>();
        }
        const Eigen::Vector2d d = o.vo_scale * rot * seen + o.vo_sigma_m * Eigen::Vector2d(nd(rng), nd(rng));
        const Eigen::Matrix2d r = o.vo_sigma_m * o.vo_sigma_m * Eigen::Matrix2d::Identity();
        if (o.vo_delay_s > 0.0) {
          vos.push_back({tf + o.vo_delay_s, tf, d, r, last_frame, used, vo_lever_m});
        } else {
          filter.fuse_vo(last_frame, tf, d, r, used, vo_lever_m);
        }
      }
      filter.mark_frame(tf, vo_lever_m);
      if (o.heading_every_s > 0.0 && tf + 1e-9 >= next_heading) {
        next_heading += o.heading_every_s;
        // The matcher's heading: the stamp's yaw it placed the frame with, plus the turn its fit finds.
        const double cam_height = o.sat_camera_height_m > 0.0 ? o.sat_camera_height_m : 500.0;
        const double yaw_seen = geo::euler_from_quat(tr.q).yaw + fitted_turn_rad(placed_frame(cam_height, tf, tr.q));
        filter.fuse_heading(tf, yaw_seen + o.heading_sigma_rad * nd(rng), o.heading_sigma_rad);
      }
      if (o.sat_every_s > 0.0 && tf + 1e-9 >= next_sat) {
        next_sat += o.sat_every_s;
        if (tf >= o.sat_start_s && tf <= o.sat_stop_s) {
          Pending s;
          s.t_s = tf;
          s.arrive_s = tf + o.sat_delay_s;
          s.z = (tr.p_ned_m + shift).head<2>() + o.sat_sigma_m * Eigen::Vector2d(nd(rng), nd(rng));
          if (o.sat_camera_height_m > 0.0) {
            // Placed with the stamp's attitude, or the filter's (as the pipeline does with sat_tilt_from_filter:
            // the filter is at the frame's epoch); the noise-free fix is the fitted nadir.
            const Eigen::Quaterniond placed = o.sat_tilt_from_filter ? filter.state().q_body_to_ned : tr.q;
            s.z += fitted_nadir_ne(placed_frame(o.sat_camera_height_m, tf, placed)) - (tr.p_ned_m + shift).head<2>();
          }
          s.r = o.sat_sigma_m * o.sat_sigma_m * Eigen::Matrix2d::Identity();
          if (!o.sat_hook || o.sat_hook(tf, s.z, s.r)) {
            if (o.sat_delay_s > 0.0) {
              sats.push_back(s);
            } else {
              deliver_sat(s);
            }
          }
        }
      }
      last_frame = tf;
      next_frame += frame_dt;
    }
  }
  // Whatever is still in flight arrives after the last IMU sample (late, through the history).
  for (const Pending& s : sats) deliver_sat(s);
  for (const Pending& v : vos) filter.fuse_vo(v.t0_s, v.t_s, v.z, v.r, v.heading_offset_rad, v.lever_m);
  return res;
}

// The set-up most filter tests share: a seeded IMU drawn from the config's noise model over a flight,
// and a filter with that config; fr(options) runs it (truth biases included in the errors).
struct FilterRun {
  FilterRun(const Flight& flight, uint64_t seed, const EskfConfig& config = matched_config())
      : f(flight), rng(seed), cfg(config), imu(noisy_imu(f, cfg.imu, rng, &drawn)), filter(cfg) {}
  RunResult operator()(const RunOptions& o) { return run(f, imu, filter, o, rng, &drawn); }
  const Flight& f;
  std::mt19937_64 rng;
  EskfConfig cfg;
  ImuErrorsDrawn drawn;  // before imu: noisy_imu fills it
  std::vector<Sample> imu;
  Eskf filter;
};

// Profiles used across the tests.
inline Profile straight(double duration_s, double heading_deg = 30.0) {
  Profile p;
  p.heading0_deg = heading_deg;
  p.segments = {{duration_s, 0.0, 0.0, 0.0}};
  return p;
}

inline Profile mixed(double duration_s) {
  // Straight, 90 deg right, climb, 180 deg left, descent, straight; in a 6 m/s wind.
  Profile p;
  p.heading0_deg = 10.0;
  p.wind_ned_mps = Eigen::Vector3d(-3.0, 5.2, 0.0);
  const double u = duration_s / 6.0;
  p.segments = {{u, 0, 0, 0}, {u, 90, 0, 0}, {u, 0, 2.0, 0.1}, {u, -180, 0, 0}, {u, 0, -1.5, -0.1}, {u, 0, 0, 0}};
  return p;
}

}  // namespace eskf_test

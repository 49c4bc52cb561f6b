// Simulator trajectory and IMU: the noiseless IMU integrates back to the truth through the
// estimator's own strapdown step, the noisy IMU matches its documented model, and the flight
// model respects the airframe's limits.
#include <gtest/gtest.h>

#include <cmath>

#include "estimation/strapdown.hpp"
#include "geo/attitude.hpp"
#include "sim/imu.hpp"
#include "sim/sim_error.hpp"
#include "sim/trajectory.hpp"

namespace orthonav::sim {
namespace {

// A flight with a ~165 deg reversal, 90 deg turns, a 60 m climb and a full orbit, in wind.
std::vector<PlanItem> demanding_plan() {
  return {
      {{0.0, 0.0}, 400.0, 0.0, 0.0},
      {{1000.0, 0.0}, 400.0, 0.0, 0.0},
      {{0.0, 250.0}, 400.0, 0.0, 0.0},      // reversal
      {{0.0, 1000.0}, 460.0, 0.0, 0.0},     // 90 deg left and a climb
      {{800.0, 1000.0}, 460.0, 0.0, 0.0},   // 90 deg left
      {{800.0, 1250.0}, 460.0, 200.0, 1.0}, // one clockwise orbit
      {{-200.0, 500.0}, 430.0, 0.0, 0.0},
  };
}

FlightParams windy_params() {
  FlightParams p;
  p.wind = WindModel(6.0, 250.0, 0.9, 42);
  p.airspeed_command_mps = 24.0;
  return p;
}

class SimImu : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { traj_ = new Trajectory(fly(demanding_plan(), windy_params(), 240.0, 200.0)); }
  static void TearDownTestSuite() { delete traj_; }
  static Trajectory* traj_;
};
Trajectory* SimImu::traj_ = nullptr;

TEST_F(SimImu, NoiselessImuIntegratesBackToTruth) {
  const auto& st = traj_->states();
  const std::vector<dataset::ImuSample> imu = exact_imu(*traj_);
  ASSERT_EQ(imu.size() + 1, st.size());
  estimation::NavState s;
  s.p_ned_m = st[0].p_ned_m;
  s.v_ned_mps = st[0].v_ned_mps;
  s.q_body_to_ned = st[0].q_body_to_ned;
  double max_p_err = 0.0, max_v_err = 0.0, max_att_err = 0.0;
  for (size_t k = 0; k < imu.size(); ++k) {
    s = estimation::strapdown_step(s, imu[k].gyro_radps, imu[k].accel_mps2, traj_->dt_s());
    max_p_err = std::max(max_p_err, (s.p_ned_m - st[k + 1].p_ned_m).norm());
    max_v_err = std::max(max_v_err, (s.v_ned_mps - st[k + 1].v_ned_mps).norm());
    max_att_err = std::max(max_att_err, geo::quat_log(s.q_body_to_ned.conjugate() * st[k + 1].q_body_to_ned).norm());
  }
  EXPECT_GT(traj_->end_time_s(), 239.9);
  EXPECT_LT(max_p_err, 1e-3) << "position drift over 4 min of exact IMU";
  EXPECT_LT(max_v_err, 1e-5);
  EXPECT_LT(max_att_err, 1e-9);
}

TEST_F(SimImu, FlightContainsSharpTurnsClimbAndOrbit) {
  const auto& st = traj_->states();
  // Largest heading change within any 25 s window, and total turning.
  double max_window_turn = 0.0, total_turn = 0.0, max_alt = 0.0;
  const size_t window = static_cast<size_t>(25.0 / traj_->dt_s());
  std::vector<double> cumulative(st.size(), 0.0);
  for (size_t k = 1; k < st.size(); ++k) {
    const double d = geo::wrap_pi(st[k].heading_rad - st[k - 1].heading_rad);
    total_turn += std::abs(d);
    cumulative[k] = cumulative[k - 1] + d;
    max_alt = std::max(max_alt, -st[k].p_ned_m.z());
  }
  for (size_t k = window; k < st.size(); ++k) max_window_turn = std::max(max_window_turn, std::abs(cumulative[k] - cumulative[k - window]));
  EXPECT_GT(geo::rad2deg(max_window_turn), 160.0);
  EXPECT_GT(geo::rad2deg(total_turn), 360.0 + 90.0 + 90.0 + 150.0);
  EXPECT_GT(max_alt, 455.0);
}

TEST_F(SimImu, KinematicLimitsHold) {
  const AircraftLimits lim;
  double prev_bank = traj_->states().front().bank_rad;
  for (const TruthState& s : traj_->states()) {
    EXPECT_LE(std::abs(s.bank_rad), lim.max_bank_rad + 1e-12);
    EXPECT_GE(s.airspeed_mps, lim.min_airspeed_mps);
    EXPECT_LE(s.airspeed_mps, lim.max_airspeed_mps);
    EXPECT_LE(std::abs(s.v_ned_mps.z()), lim.max_climb_rate_mps + 0.6);  // climb plus vertical gusts
    EXPECT_LE(std::abs(s.bank_rad - prev_bank) / traj_->dt_s(), lim.max_roll_rate_radps + 1e-9);
    prev_bank = s.bank_rad;
    const geo::EulerRad e = geo::euler_from_quat(s.q_body_to_ned);
    EXPECT_LE(std::abs(e.roll), lim.max_bank_rad + 0.01);
  }
  // Velocity continuity: no jumps between ticks (accelerations stay physical).
  const auto& st = traj_->states();
  for (size_t k = 1; k < st.size(); ++k) {
    ASSERT_LT((st[k].v_ned_mps - st[k - 1].v_ned_mps).norm() / traj_->dt_s(), 15.0) << "at t=" << st[k].t_s;
  }
}

TEST_F(SimImu, PoseBetweenTicksFollowsStrapdownModel) {
  const auto& st = traj_->states();
  const size_t k = 12345;
  const Pose mid = traj_->at(st[k].t_s + 0.5 * traj_->dt_s());
  const std::vector<dataset::ImuSample> imu = exact_imu(*traj_);
  estimation::NavState s{st[k].p_ned_m, st[k].v_ned_mps, st[k].q_body_to_ned};
  const estimation::NavState half = estimation::strapdown_step(s, imu[k].gyro_radps, imu[k].accel_mps2, 0.5 * traj_->dt_s());
  EXPECT_LT((half.p_ned_m - mid.p_ned_m).norm(), 1e-9);
  EXPECT_LT((half.v_ned_mps - mid.v_ned_mps).norm(), 1e-9);
  EXPECT_LT(geo::quat_log(half.q_body_to_ned.conjugate() * mid.q_body_to_ned).norm(), 1e-12);
}

TEST_F(SimImu, NoisyImuMatchesModel) {
  const std::vector<dataset::ImuSample> exact = exact_imu(*traj_);
  const ImuNoiseModel model = ImuNoiseModel::mems();
  ImuErrors errors;
  const std::vector<dataset::ImuSample> noisy = add_imu_errors(exact, model, 7, &errors);
  ASSERT_EQ(noisy.size(), exact.size());
  const double rate = 1.0 / traj_->dt_s();
  const double gyro_sigma = model.gyro_noise_density_radps_per_rthz * std::sqrt(rate);
  const double accel_sigma = model.accel_noise_density_mps2_per_rthz * std::sqrt(rate);
  // White noise from first differences of the error (slow bias terms cancel): var(diff) = 2 sigma^2.
  for (int axis = 0; axis < 3; ++axis) {
    double sg = 0.0, sa = 0.0;
    for (size_t k = 1; k < noisy.size(); ++k) {
      const double dg = (noisy[k].gyro_radps[axis] - exact[k].gyro_radps[axis]) -
                        (noisy[k - 1].gyro_radps[axis] - exact[k - 1].gyro_radps[axis]);
      const double da = (noisy[k].accel_mps2[axis] - exact[k].accel_mps2[axis]) -
                        (noisy[k - 1].accel_mps2[axis] - exact[k - 1].accel_mps2[axis]);
      sg += dg * dg;
      sa += da * da;
    }
    const double n = static_cast<double>(noisy.size() - 1);
    EXPECT_NEAR(std::sqrt(sg / n / 2.0) / gyro_sigma, 1.0, 0.10) << "gyro axis " << axis;
    EXPECT_NEAR(std::sqrt(sa / n / 2.0) / accel_sigma, 1.0, 0.10) << "accel axis " << axis;
  }
  // The mean error is dominated by the turn-on bias drawn for this flight.
  for (int axis = 0; axis < 3; ++axis) {
    double mean = 0.0;
    for (size_t k = 0; k < noisy.size(); ++k) mean += noisy[k].gyro_radps[axis] - errors.gyro_scale[axis] * exact[k].gyro_radps[axis];
    mean /= static_cast<double>(noisy.size());
    EXPECT_NEAR(mean, errors.gyro_turn_on_bias_radps[axis], 4.0 * model.gyro_bias_instability_radps + 1e-5);
  }
  // Noiseless model adds nothing.
  const auto same = add_imu_errors(exact, ImuNoiseModel::noiseless(), 7);
  for (size_t k = 0; k < exact.size(); k += 997) {
    EXPECT_EQ(same[k].gyro_radps, exact[k].gyro_radps);
    EXPECT_EQ(same[k].accel_mps2, exact[k].accel_mps2);
  }
}

TEST(SimTelemetry, ReportedAttitudeNoiseMatchesModel) {
  TelemetryNoiseModel m;
  m.yaw_bias_turn_on_sigma_rad = 0.0;
  m.yaw_bias_random_walk_rad_per_rts = 0.0;
  m.baro_drift_random_walk_m_per_rts = 0.0;
  TelemetrySynth synth(m, 3);
  const Eigen::Quaterniond q = geo::quat_from_euler({0.2, 0.05, 1.0});
  double sr = 0.0, sy = 0.0, sb = 0.0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const AutopilotReport r = synth.report(i / 3.0, 500.0, q);
    sr += std::pow(r.roll_deg - geo::rad2deg(0.2), 2);
    sy += std::pow(r.yaw_deg - geo::rad2deg(1.0), 2);
    sb += std::pow(r.alt_m - 500.0, 2);
  }
  EXPECT_NEAR(std::sqrt(sr / n), 0.3, 0.03);
  EXPECT_NEAR(std::sqrt(sy / n), 1.0, 0.1);
  EXPECT_NEAR(std::sqrt(sb / n), 0.5, 0.05);
}

TEST(SimTelemetry, SlowRollPitchErrorIsAGaussMarkovProcessOfItsSigmaAndTime) {
  // GIVEN the white roll/pitch noise off and a slow error of 0.5 deg, 30 s
  TelemetryNoiseModel white;
  white.roll_pitch_noise_sigma_rad = 0.0;
  TelemetryNoiseModel slow = white;
  slow.roll_pitch_slow_sigma_rad = geo::deg2rad(0.5);
  slow.roll_pitch_slow_tau_s = 30.0;
  TelemetrySynth a(white, 11), b(slow, 11);
  const Eigen::Quaterniond q = geo::quat_from_euler({0.1, -0.05, 0.5});
  const int n = 30000;  // 10000 s at 3 Hz: 333 correlation times
  std::vector<double> err(n);
  for (int i = 0; i < n; ++i) {
    const AutopilotReport ra = a.report(i / 3.0, 500.0, q), rb = b.report(i / 3.0, 500.0, q);
    // THEN heading and altitude are drawn as without it (their own stream) ...
    ASSERT_EQ(ra.yaw_deg, rb.yaw_deg);
    ASSERT_EQ(ra.alt_m, rb.alt_m);
    err[i] = rb.roll_deg - geo::rad2deg(0.1);
  }
  // ... and the roll error has the process's sigma and correlation: exp(-1/30) after 1 s, exp(-1/3) after 10 s
  auto corr = [&err, n](int lag) {
    double s = 0.0, v = 0.0;
    for (int i = 0; i + lag < n; ++i) s += err[i] * err[i + lag];
    for (double e : err) v += e * e;
    return (s / (n - lag)) / (v / n);
  };
  double v = 0.0;
  for (double e : err) v += e * e;
  EXPECT_NEAR(std::sqrt(v / n), 0.5, 0.06);
  EXPECT_NEAR(corr(3), std::exp(-1.0 / 30.0), 0.02);
  EXPECT_NEAR(corr(30), std::exp(-1.0 / 3.0), 0.1);
}

TEST(SimTrajectory, RejectsBadPlans) {
  EXPECT_THROW(fly({{{0, 0}, 400, 0, 0}}, FlightParams{}, 10.0, 200.0), SimError);
  EXPECT_THROW(fly({{{0, 0}, 400, 0, 0}, {{100, 0}, -5, 0, 0}}, FlightParams{}, 10.0, 200.0), SimError);
}

}  // namespace
}  // namespace orthonav::sim

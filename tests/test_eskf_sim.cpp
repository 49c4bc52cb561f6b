// The ESKF with its default configuration on the simulator's own flight model (waypoint
// guidance, coordinated turns, wind with gusts) and error models (MEMS IMU with turn-on biases,
// scale factors and Gauss-Markov drift; autopilot AHRS with a heading offset; drifting baro):
// errors the filter does not model exactly, so this checks that the reported accuracy stays honest.
#include <gtest/gtest.h>

#include <cstdio>

#include "eskf_test_support.hpp"
#include "sim/imu.hpp"
#include "sim/trajectory.hpp"

using namespace eskf_test;
namespace sim = orthonav::sim;

namespace {

struct SimFlight {
  Flight flight;
  std::vector<orthonav::dataset::ImuSample> exact;
};

SimFlight fly_sim(double duration_s, uint64_t seed) {
  // A 1.6 km triangle with a 180 deg reversal and a climb, in a 6 m/s gusty wind from 250 deg.
  std::vector<sim::PlanItem> plan(4);
  plan[0].ne_m = {0.0, 0.0};
  plan[1].ne_m = {1600.0, 0.0};
  plan[2].ne_m = {1600.0, 900.0};
  plan[2].alt_agl_m = 480.0;
  plan[3].ne_m = {0.0, 200.0};
  sim::FlightParams params;
  params.wind = sim::WindModel(6.0, 250.0, 1.0, seed);
  const sim::Trajectory traj = sim::fly(plan, params, duration_s, 200.0);
  SimFlight out;
  out.exact = sim::exact_imu(traj);
  Flight& f = out.flight;
  f.dt_s = traj.dt_s();
  for (const sim::TruthState& s : traj.states()) f.truth.push_back({s.t_s, s.p_ned_m, s.v_ned_mps, s.q_body_to_ned});
  for (const auto& s : out.exact) f.imu.push_back({s.t_s, s.gyro_radps, s.accel_mps2});
  return out;
}

std::vector<Sample> sim_noisy(const SimFlight& sf, uint64_t seed) {
  const auto noisy = sim::add_imu_errors(sf.exact, sim::ImuNoiseModel::mems(), seed);
  std::vector<Sample> out;
  for (const auto& s : noisy) out.push_back({s.t_s, s.gyro_radps, s.accel_mps2});
  return out;
}

struct Shares {
  int within1 = 0, within2 = 0, total = 0;
  void add(const RunResult& r, size_t from = 0) {
    for (size_t k = from; k < r.outputs.size(); ++k) {
      if (!r.outputs[k].valid) continue;
      within1 += r.horiz_error_m[k] <= r.outputs[k].horiz_accuracy_m;
      within2 += r.horiz_error_m[k] <= 2.0 * r.outputs[k].horiz_accuracy_m;
      ++total;
    }
  }
  double s1() const { return static_cast<double>(within1) / total; }
  double s2() const { return static_cast<double>(within2) / total; }
};

}  // namespace

TEST(EskfOnSimulator, ReportedAccuracyStaysHonestWithTheSimulatorsErrorModels) {
  // GIVEN 8 simulated flights of 150 s; in each, satellite fixes (5 m, 400 ms late, every 1 s)
  // for the first 40 s with a TEST VO source (truth + 0.5 m), then VO alone, or IMU alone
  Shares aided, imu_only;
  double worst_vo_err = 0.0, worst_imu_sigma = 0.0;
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    const SimFlight sf = fly_sim(150.0, seed);
    for (const bool with_vo : {true, false}) {
      std::mt19937_64 rng(seed * 31 + with_vo);
      sim::TelemetrySynth ahrs(sim::TelemetryNoiseModel{}, seed * 7 + with_vo);
      const auto imu = sim_noisy(sf, seed * 13 + with_vo);
      Eskf filter;  // default configuration
      RunOptions o;
      o.telemetry = [&](double t, const Eigen::Quaterniond& q, double alt, geo::EulerRad& att, double& alt_out) {
        const sim::AutopilotReport rep = ahrs.report(t, alt, q);
        att = {rep.roll_deg * kDeg, rep.pitch_deg * kDeg, rep.yaw_deg * kDeg};
        alt_out = rep.alt_m;
      };
      o.sat_every_s = 1.0;
      o.sat_delay_s = 0.4;
      o.sat_stop_s = 40.0;
      o.sat_geodetic = true;
      o.vo_sigma_m = with_vo ? 0.5 : 0.0;
      // WHEN flown with the default configuration
      const RunResult r = run(sf.flight, imu, filter, o, rng);
      // THEN the share of epochs whose true error lies inside horiz_accuracy is as claimed
      (with_vo ? aided : imu_only).add(r, 41);  // after the fixes stop
      if (with_vo) worst_vo_err = std::max(worst_vo_err, *std::max_element(r.horiz_error_m.begin(), r.horiz_error_m.end()));
      if (!with_vo) worst_imu_sigma = std::max(worst_imu_sigma, r.outputs.back().sigma_h_m);
      EXPECT_EQ(filter.covariance_repairs(), 0);
    }
  }
  std::printf("simulator error models, default config: VO phase error <= 1x accuracy %.1f %%, <= 2x %.1f %% (%d epochs, "
              "worst error %.1f m); IMU-only phase <= 1x %.1f %%, <= 2x %.1f %% (%d epochs, sigma_h up to %.0f m)\n",
              100 * aided.s1(), 100 * aided.s2(), aided.total, worst_vo_err, 100 * imu_only.s1(), 100 * imu_only.s2(),
              imu_only.total, worst_imu_sigma);
  // Not optimistic (the autopilot would fuse it hard) and not grossly padded either.
  EXPECT_GT(aided.s1(), 0.5);
  EXPECT_GT(aided.s2(), 0.9);
  EXPECT_GT(imu_only.s1(), 0.5);
  EXPECT_GT(imu_only.s2(), 0.9);
  EXPECT_LT(imu_only.s1(), 0.95);
}

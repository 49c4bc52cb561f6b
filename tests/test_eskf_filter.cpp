// ESKF behaviour on simulated flights (in-memory generator, strapdown-exact IMU, noise drawn from
// the filter's model): IMU-only error grows inside the reported covariance on straight flight,
// 90/180 deg turns, climbs and in wind; satellite fixes make it converge; Monte-Carlo NEES.
#include <gtest/gtest.h>

#include <cstdio>

#include "eskf_test_support.hpp"
#include "estimation/chi_square.hpp"

using namespace eskf_test;

namespace {

struct Scenario {
  const char* name;
  Profile profile;
};

Profile turn(double deg, double duration_s) {
  Profile p;
  p.heading0_deg = 45.0;
  const double u = duration_s / 4.0;
  p.segments = {{u, 0, 0, 0}, {u, deg, 0, 0}, {2 * u, 0, 0, 0}};
  return p;
}

Profile climb(double duration_s) {
  Profile p;
  p.heading0_deg = -60.0;
  const double u = duration_s / 4.0;
  p.segments = {{u, 0, 0, 0}, {u, 0, 3.0, 0.2}, {u, 30, -2.0, -0.2}, {u, 0, 0, 0}};
  return p;
}

Profile windy(double duration_s) {
  Profile p = turn(90.0, duration_s);
  p.wind_ned_mps = Eigen::Vector3d(6.0, -4.0, 0.0);  // 7 m/s: a 16 deg crab at 25 m/s
  return p;
}

std::vector<Scenario> scenarios(double duration_s) {
  return {{"straight", straight(duration_s)}, {"turn_90", turn(90.0, duration_s)},
          {"turn_180", turn(-180.0, duration_s)}, {"climb", climb(duration_s)}, {"wind", windy(duration_s)}};
}

}  // namespace

TEST(EskfFlight, ImuOnlyErrorGrowsAndStaysInsideTheReportedCovariance) {
  for (const Scenario& sc : scenarios(90.0)) {
    // GIVEN a flight with IMU, autopilot attitude and baro only (no VO, no satellite fix)
    const Flight f = generate(sc.profile);
    int inside = 0, total = 0;
    double sigma_10 = 0.0, sigma_end = 0.0, err_end = 0.0;
    for (uint64_t seed = 1; seed <= 4; ++seed) {
      FilterRun fr(f, seed * 1000 + 17);
      RunOptions o;
      o.eval_every_s = 2.0;
      // WHEN it dead-reckons for 90 s
      const RunResult r = fr(o);
      // THEN the horizontal error stays inside the covariance (3-D position NEES <= 99 % quantile)
      for (const Epoch& e : r.epochs) {
        inside += nees(e, err::kP.offset, 3) <= chi2_quantile(3, 0.99);
        ++total;
      }
      sigma_10 += std::sqrt(r.epochs[4].p(0, 0) + r.epochs[4].p(1, 1)) / 4.0;
      sigma_end += std::sqrt(r.epochs.back().p(0, 0) + r.epochs.back().p(1, 1)) / 4.0;
      err_end += r.horiz_error_m.back() / 4.0;
    }
    std::printf("[ %-8s ] IMU only: sigma_h %.1f m at 10 s -> %.1f m at 90 s, mean error %.1f m, inside %d/%d\n",
                sc.name, sigma_10, sigma_end, err_end, inside, total);
    EXPECT_GE(inside, 0.93 * total) << sc.name;
    // ...and the error and its sigma grow (unaided position is not observable)
    EXPECT_GT(sigma_end, 3.0 * sigma_10) << sc.name;
  }
}

TEST(EskfFlight, SatelliteFixesMakeTheErrorConverge) {
  for (const Scenario& sc : scenarios(120.0)) {
    // GIVEN a 60 m start-up error and a delayed satellite fix every 2 s (sigma 5 m, 400 ms late)
    const Flight f = generate(sc.profile);
    FilterRun fr(f, 99);
    Eskf& filter = fr.filter;
    RunOptions o;
    o.init_sigma_h_m = 60.0;
    o.sat_every_s = 2.0;
    o.sat_delay_s = 0.4;
    o.vo_sigma_m = 0.5;
    const RunResult r = fr(o);
    // THEN after 30 s the error is a few metres, and sigma_h agrees
    double max_err = 0.0, max_sigma = 0.0;
    for (size_t i = 30; i < r.epochs.size(); ++i) {
      max_err = std::max(max_err, r.horiz_error_m[i]);
      max_sigma = std::max(max_sigma, r.outputs[i].sigma_h_m);
    }
    std::printf("[ %-8s ] sat fixes: error %.1f m at 0 s, max %.1f m after 30 s, max sigma_h %.1f m, rejected %u/%u\n",
                sc.name, r.horiz_error_m.front(), max_err, max_sigma, filter.aid(AidKind::kSatellite).n_rejected_gate,
                filter.aid(AidKind::kSatellite).n_received);
    EXPECT_LT(max_err, 10.0) << sc.name;
    EXPECT_LT(max_sigma, 8.0) << sc.name;
    EXPECT_LE(filter.aid(AidKind::kSatellite).n_rejected_gate, 1u) << sc.name;
  }
}

TEST(EskfFlight, MonteCarloNeesInsideTheChiSquareBand) {
  // GIVEN 50 seeded runs of a 60 s flight with turns, climb and wind: 20 s with delayed satellite
  // fixes + VO, then 40 s of VO only (so the covariance both shrinks and grows); the AHRS's slow
  // roll/pitch error drawn from the filter's own model
  const int runs = 50;
  const Flight f = generate(mixed(60.0));
  std::vector<std::vector<double>> nees_full, nees_pos;
  // Every state but the camera tilt and time offset: these fixes carry no camera lever, so neither is
  // simulated nor observed by them (their estimates stay near the truth, 0, and would add almost
  // nothing to a chi2 of their dof; test_eskf_camera_time.cpp checks the time offset's NEES).
  std::vector<int> modelled;
  for (int i = 0; i < err::kSize; ++i)
    if ((i < err::kCt.offset || i >= err::kCt.end()) && i != err::kTc.offset) modelled.push_back(i);
  const int kModelled = static_cast<int>(modelled.size());
  auto nees_modelled = [&](const Epoch& e) {
    Eigen::MatrixXd p(kModelled, kModelled);
    Eigen::VectorXd x(kModelled);
    for (int a = 0; a < kModelled; ++a) {
      x(a) = e.error(modelled[a]);
      for (int b = 0; b < kModelled; ++b) p(a, b) = e.p(modelled[a], modelled[b]);
    }
    return x.dot(p.ldlt().solve(x));
  };
  for (int i = 0; i < runs; ++i) {
    FilterRun fr(f, 5000 + i);
    RunOptions o;
    o.ahrs_tilt_sigma_rad = fr.cfg.ahrs_tilt.sigma_rad;
    o.ahrs_tilt_tau_s = fr.cfg.ahrs_tilt.tau_s;
    o.init_sigma_h_m = 10.0;
    o.sat_every_s = 1.0;
    o.sat_delay_s = 0.4;
    o.sat_stop_s = 20.0;
    o.vo_sigma_m = 0.5;
    o.eval_every_s = 2.0;
    const RunResult r = fr(o);
    if (nees_full.empty()) nees_full.resize(r.epochs.size()), nees_pos.resize(r.epochs.size());
    for (size_t k = 0; k < r.epochs.size(); ++k) {
      nees_full[k].push_back(nees_modelled(r.epochs[k]));
      nees_pos[k].push_back(nees(r.epochs[k], err::kP.offset, 3));
    }
  }
  // WHEN the average NEES over the runs is compared with the 95 % band of chi2(runs * dim) / runs
  auto band = [&](int dim) {
    return std::pair{chi2_quantile(runs * dim, 0.025) / runs, chi2_quantile(runs * dim, 0.975) / runs};
  };
  const auto [lo_full, hi_full] = band(kModelled);
  const auto [lo3, hi3] = band(3);
  int in_full = 0, in3 = 0;
  double mean_full = 0.0, mean3 = 0.0;
  const size_t epochs = nees_full.size();
  const double n_epochs = static_cast<double>(epochs);
  for (size_t k = 0; k < epochs; ++k) {
    double a_full = 0.0, a3 = 0.0;
    for (int i = 0; i < runs; ++i) a_full += nees_full[k][i] / runs, a3 += nees_pos[k][i] / runs;
    in_full += a_full >= lo_full && a_full <= hi_full;
    in3 += a3 >= lo3 && a3 <= hi3;
    mean_full += a_full / n_epochs;
    mean3 += a3 / n_epochs;
  }
  std::printf("NEES (%d runs, %zu epochs): full-state mean %.2f (band %.2f-%.2f) inside %d/%zu; position mean %.2f "
              "(band %.2f-%.2f) inside %d/%zu\n",
              runs, epochs, mean_full, lo_full, hi_full, in_full, epochs, mean3, lo3, hi3, in3, epochs);
  // THEN it lies inside the band at (nearly) every epoch: 95 % bands, so ~5 % may fall out by chance
  EXPECT_GE(in_full, 0.85 * n_epochs);
  EXPECT_GE(in3, 0.85 * n_epochs);
  EXPECT_GT(mean_full, lo_full);
  EXPECT_LT(mean_full, hi_full);
}

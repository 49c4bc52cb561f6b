// The autopilot's slow roll/pitch error as an ESKF state. Without GPS an AHRS mistakes sustained
// acceleration for gravity: its roll and pitch are off by a slowly varying few tenths of a degree.
// A frame placed with that tilt lands height x error off (7 m at 800 m for 0.5 deg), and the offset
// wanders with the error, so fixes cannot average it out. With the error as a Gauss-Markov state the
// filter separates it from the position (VO and the IMU see the true motion; the fixes see the tilt
// through the camera lever): position better than with the AHRS tilt taken as unbiased, NEES in band.
#include <gtest/gtest.h>

#include <cstdio>

#include "eskf_test_support.hpp"

using namespace eskf_test;

namespace {

constexpr double kHeightM = 800.0;  // the NAIP evaluation flights' height above ground
constexpr double kSigmaRad = 0.5 * kDeg, kTauS = 30.0;  // the simulator's --attitude-error-deg 0.5

struct SlowTiltRun {
  RunResult r;
  Eigen::Vector2d estimate = Eigen::Vector2d::Zero();
};

// A 120 s flight with a 90 and a 180 deg turn in wind: VO every frame, a satellite fix every 3 s
// (3 m per axis) from a camera 800 m above the ground, placed with the filter's tilt, while the
// autopilot's roll and pitch carry the slow error.
SlowTiltRun fly(uint64_t seed, const EskfConfig& config) {
  static const Flight f = generate(mixed(120.0));
  FilterRun fr(f, seed, config);
  RunOptions o = vo_and_fixes_from_height(kHeightM);
  o.sat_tilt_from_filter = true;
  o.ahrs_tilt_sigma_rad = kSigmaRad;
  o.ahrs_tilt_tau_s = kTauS;
  SlowTiltRun out;
  out.r = fr(o);
  out.estimate = fr.filter.ahrs_tilt_rad();
  return out;
}

EskfConfig told(double sigma_rad) {
  EskfConfig c = matched_config();
  c.ahrs_tilt.sigma_rad = sigma_rad;
  c.ahrs_tilt.tau_s = kTauS;
  return c;
}

}  // namespace

TEST(EskfAhrsTilt, ASlowAutopilotTiltErrorNoLongerLeansThePosition) {
  // GIVEN 8 seeded flights whose AHRS roll/pitch wander by 0.5 deg (tau 30 s), flown by a filter that
  // models that error and by one that takes the AHRS tilt as unbiased
  constexpr int kRuns = 8;
  double ms_with = 0.0, ms_without = 0.0;
  int better = 0;
  for (int run = 0; run < kRuns; ++run) {
    const double with = rms_error_after(fly(400 + run, told(kSigmaRad)).r, 30.0);
    const double without = rms_error_after(fly(400 + run, told(0.0)).r, 30.0);
    ms_with += with * with / kRuns;
    ms_without += without * without / kRuns;
    better += with < without;
  }
  std::printf("[ahrs tilt] position RMS after 30 s over %d runs: %.1f m modelled, %.1f m taken as unbiased; "
              "better in %d\n",
              kRuns, std::sqrt(ms_with), std::sqrt(ms_without), better);
  // THEN the modelled error gives the better position overall and in most runs
  EXPECT_LT(std::sqrt(ms_with), 0.8 * std::sqrt(ms_without));
  EXPECT_GE(better, kRuns - 2);
}

TEST(EskfAhrsTilt, NeesOfTheTiltErrorIsInsideItsBand) {
  // GIVEN 30 runs whose slow AHRS error follows the filter's own model
  constexpr int kRuns = 30;
  NeesOverRuns nees_t;
  for (int run = 0; run < kRuns; ++run) nees_t.add(fly(500 + run, told(kSigmaRad)).r, err::kAt.offset, err::kAt.size);
  // THEN the NEES (2 dof) averaged over runs and epochs lies inside the chi-square 95 % band, and so
  // does the run average at most epochs (neighbouring epochs are correlated)
  const auto b = nees_t.band(err::kAt.size);
  std::printf("[ahrs tilt] NEES (%d runs, %d epochs): mean %.2f (band %.2f-%.2f) inside %d/%d\n", kRuns, b.epochs,
              b.mean, b.lo, b.hi, b.inside, b.epochs);
  EXPECT_GT(b.mean, b.lo);
  EXPECT_LT(b.mean, b.hi);
  EXPECT_GE(b.inside, int(0.75 * b.epochs));
}

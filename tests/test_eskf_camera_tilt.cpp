// The camera's tilt off its mount as an ESKF state: a camera tilted by b sees the ground height x b
// off nadir, so every satellite fix lands that far off in a direction that turns with the heading.
// The test world computes what the matcher and VO fit exactly (eskf_test_support.hpp, PlacedFrame), banks
// and perspective included. Over seeded runs the filter learns a 1 deg tilt from fixes at different
// headings, its NEES stays in band (measured 2.41, band 1.35-2.78, inside at 45 of 60 epochs: the 75 %
// threshold exactly), and the position is better than with the tilt pinned at 0 (a mount believed exact).
#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "eskf_test_support.hpp"

using namespace eskf_test;

namespace {

constexpr double kHeightM = 800.0;  // the NAIP evaluation flights' height above ground

struct TiltRun {
  RunResult r;
  Eigen::Vector2d tilt = Eigen::Vector2d::Zero(), tilt_sigma = Eigen::Vector2d::Zero();
};

// A 120 s flight with a 90 and a 180 deg turn in wind: VO every frame, a satellite fix every 3 s
// (3 m per axis), both from a camera 800 m above the ground tilted by tilt_true (vo_lever_told: the
// filter is told VO's lever and models the tilt in VO, EskfConfig::vo_camera_tilt; else its VO model
// is blind to the tilt).
TiltRun fly(uint64_t seed, const Eigen::Vector2d& tilt_true, const EskfConfig& config = matched_config(),
            bool vo_lever_told = true) {
  static const Flight f = generate(mixed(120.0));
  EskfConfig cfg = config;
  cfg.vo_camera_tilt = true;
  FilterRun fr(f, seed, cfg);
  RunOptions o = vo_and_fixes_from_height(kHeightM);
  o.camera_tilt_rad = tilt_true;
  o.vo_camera_height_m = kHeightM;
  o.vo_lever_told = vo_lever_told;
  TiltRun out;
  out.r = fr(o);
  out.tilt = fr.filter.camera_tilt_rad();
  out.tilt_sigma = fr.filter.camera_tilt_sigma_rad();
  return out;
}

}  // namespace

TEST(EskfCameraTilt, AOneDegreeMountErrorIsLearnedFromFixesAtOtherHeadings) {
  // GIVEN a camera pitched up 1 deg and rolled left 0.6 deg off its mount (2 and 1.2 sigma of the
  // datasheet's prior): every fix 14 m ahead and 8 m to the left of the aircraft, at 800 m
  const Eigen::Vector2d truth(-0.6 * kDeg, 1.0 * kDeg);
  const TiltRun learned = fly(71, truth);
  EskfConfig pinned = matched_config();
  pinned.camera_tilt.initial_sigma_rad = 1e-6;  // the mount believed exact
  pinned.camera_tilt.random_walk_rad_per_rts = 0.0;
  const TiltRun fixed = fly(71, truth, pinned);
  std::printf("[camera tilt] true (%.2f, %.2f) deg, estimate (%.2f, %.2f) +- (%.2f, %.2f) deg; position RMS after "
              "60 s %.1f m (tilt pinned: %.1f m)\n",
              truth.x() / kDeg, truth.y() / kDeg, learned.tilt.x() / kDeg, learned.tilt.y() / kDeg,
              learned.tilt_sigma.x() / kDeg, learned.tilt_sigma.y() / kDeg, rms_error_after(learned.r, 60.0),
              rms_error_after(fixed.r, 60.0));
  // THEN both axes are learned to within 3 sigma, and sigma is well under the 0.5 deg prior (the turns
  // separate the tilt from the position)...
  for (int i = 0; i < 2; ++i) {
    EXPECT_LT(std::abs(learned.tilt(i) - truth(i)), 3.0 * learned.tilt_sigma(i)) << "axis " << i;
    EXPECT_LT(learned.tilt_sigma(i), 0.25 * kDeg) << "axis " << i;
  }
  // ...and the aircraft's position is better than with a mount believed exact, whose fixes lean 16 m
  EXPECT_LT(rms_error_after(learned.r, 60.0), 0.6 * rms_error_after(fixed.r, 60.0));
}

TEST(EskfCameraTilt, VoThroughATurnSeesTheTiltsShiftTurnWithIt) {
  // GIVEN the same tilt (16 m of shift at 800 m): through the 90 and 180 deg turns what the camera sees
  // swings round the aircraft, and VO's chain carries that swing (up to 33 m in the 180 deg turn)
  const Eigen::Vector2d truth(-0.6 * kDeg, 1.0 * kDeg);
  constexpr int kRuns = 6;
  int better = 0;
  double rms_told = 0.0, rms_blind = 0.0;
  for (int run = 0; run < kRuns; ++run) {
    const TiltRun told = fly(300 + run, truth);
    const TiltRun blind = fly(300 + run, truth, matched_config(), false);
    const double a = rms_error_after(told.r, 20.0), b = rms_error_after(blind.r, 20.0);
    rms_told += a / kRuns;
    rms_blind += b / kRuns;
    better += a < b;
  }
  std::printf("[camera tilt] VO through turns, position RMS after 20 s over %d runs: %.1f m with the tilt in VO's "
              "model, %.1f m without; better in %d/%d\n",
              kRuns, rms_told, rms_blind, better, kRuns);
  // THEN with the tilt in VO's model the position is better on average and in most runs
  EXPECT_LT(rms_told, 0.8 * rms_blind);
  EXPECT_GE(better, kRuns - 1);
}

TEST(EskfCameraTilt, NeesOfTheTiltIsInsideItsBand) {
  // GIVEN 30 runs whose camera tilt is drawn from the filter's own prior and held (the filter told so:
  // no random walk)
  constexpr int kRuns = 30;
  EskfConfig cfg = matched_config();
  cfg.camera_tilt.random_walk_rad_per_rts = 0.0;
  std::mt19937_64 rng(9);
  std::normal_distribution<double> nd(0.0, cfg.camera_tilt.initial_sigma_rad);
  NeesOverRuns nees_t;
  for (int run = 0; run < kRuns; ++run)
    nees_t.add(fly(200 + run, Eigen::Vector2d(nd(rng), nd(rng)), cfg).r, err::kCt.offset, err::kCt.size);
  // THEN the NEES (2 dof) averaged over runs and epochs lies inside the chi-square 95 % band, and so
  // does the run average at most epochs (neighbouring epochs are correlated)
  const auto b = nees_t.band(err::kCt.size);
  std::printf("[camera tilt] NEES (%d runs, %d epochs): mean %.2f (band %.2f-%.2f) inside %d/%d\n", kRuns, b.epochs,
              b.mean, b.lo, b.hi, b.inside, b.epochs);
  EXPECT_GT(b.mean, b.lo);
  EXPECT_LT(b.mean, b.hi);
  EXPECT_GE(b.inside, int(0.75 * b.epochs));
}

// The autopilot heading-offset estimator: converges on a constant offset from noisy per-keyframe
// yaw-error measurements, tracks a slow wander, states an honest sigma, and ignores wild or
// non-finite measurements (a wrong fix must not turn the heading).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "estimation/heading_offset.hpp"

using orthonav::estimation::HeadingOffsetConfig;
using orthonav::estimation::HeadingOffsetEstimator;

namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
}

TEST(HeadingOffset, ConvergesOnAConstantOffsetWithAnHonestSigma) {
  // 500 runs of 30 keyframes 1.7 s apart; offset 2.5 deg, per-frame AHRS noise 1 deg, matcher 0.25 deg.
  std::mt19937 rng(3);
  std::normal_distribution<double> white(0.0, 1.0 * kDeg), meas(0.0, 0.25 * kDeg);
  int within_2sigma = 0, runs = 500;
  double worst = 0.0;
  for (int run = 0; run < runs; ++run) {
    HeadingOffsetEstimator h;
    EXPECT_EQ(h.sigma_rad(0.0), HeadingOffsetConfig{}.initial_sigma_rad);
    double t = 0;
    for (int k = 0; k < 30; ++k, t += 1.7) ASSERT_TRUE(h.update(t, 2.5 * kDeg + white(rng) + meas(rng), 0.25 * kDeg));
    const double err = std::abs(h.offset_rad() - 2.5 * kDeg);
    worst = std::max(worst, err);
    within_2sigma += err <= 2.0 * h.sigma_rad(t);
  }
  HeadingOffsetEstimator h;
  for (int k = 0; k < 30; ++k) h.update(1.7 * k, 2.5 * kDeg, 0.25 * kDeg);
  std::printf("[heading] sigma after 30 keyframes %.2f deg, worst error %.2f deg, within 2 sigma %d/%d\n",
              h.sigma_rad(51.0) / kDeg, worst / kDeg, within_2sigma, runs);
  EXPECT_LT(h.sigma_rad(51.0), 0.4 * kDeg);
  EXPECT_LT(worst, 1.0 * kDeg);
  EXPECT_GE(within_2sigma, int(0.93 * runs));  // Gaussian: 95 %
}

TEST(HeadingOffset, TracksAWanderAndSigmaGrowsWithoutMeasurements) {
  HeadingOffsetEstimator h;
  double t = 0, truth = 1.0 * kDeg;
  for (int k = 0; k < 200; ++k, t += 1.7) {
    truth += 0.01 * kDeg;  // 2 deg over the run
    h.update(t, truth, 0.25 * kDeg);
  }
  EXPECT_NEAR(h.offset_rad(), truth, 0.3 * kDeg);
  const double s_now = h.sigma_rad(t), s_later = h.sigma_rad(t + 600.0);
  EXPECT_GT(s_later, 2.0 * s_now);  // ten minutes without a fix: the random walk shows
}

TEST(HeadingOffset, IgnoresWildAndNonFiniteMeasurements) {
  HeadingOffsetEstimator h;
  for (int k = 0; k < 20; ++k) h.update(k, 1.0 * kDeg, 0.25 * kDeg);
  const double before = h.offset_rad();
  EXPECT_FALSE(h.update(21, 40.0 * kDeg, 0.25 * kDeg));  // beyond the 15 deg bound
  EXPECT_FALSE(h.update(22, 9.0 * kDeg, 0.25 * kDeg));   // 8 deg from a confident estimate: gated
  EXPECT_FALSE(h.update(23, std::nan(""), 0.25 * kDeg));
  EXPECT_FALSE(h.update(24, 1.0 * kDeg, -1.0));
  EXPECT_FALSE(h.update(std::nan(""), 1.0 * kDeg, 0.25 * kDeg));
  EXPECT_EQ(h.offset_rad(), before);
  EXPECT_EQ(h.rejected(), 5);
  EXPECT_EQ(h.updates(), 20);
}

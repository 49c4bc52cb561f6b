// VO's scale as an ESKF state: VO measures k times the true ground displacement (focal-length and
// height errors); a fix at each end of a VO chain observes k along track. Over seeded runs the filter
// learns a 2 % scale error to within 3 sigma, its NEES stays in band, and the position between fixes
// is better than with the scale pinned at 1.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "eskf_test_support.hpp"

using namespace eskf_test;

namespace {

struct ScaleRun {
  RunResult r;
  double k = 1.0, k_sigma = 0.0;
};

// A 240 s flight with turns and wind: VO every frame, a satellite fix every 20 s (a VO chain of
// ~500 m between them), VO's true scale k_true.
ScaleRun fly(uint64_t seed, double k_true, const EskfConfig& config = matched_config()) {
  static const Flight f = generate(mixed(240.0));
  FilterRun fr(f, seed, config);
  RunOptions o;
  o.vo_sigma_m = 0.5;
  o.vo_scale = k_true;
  o.sat_every_s = 20.0;
  o.sat_delay_s = 0.5;
  o.eval_every_s = 2.0;
  ScaleRun out;
  out.r = fr(o);
  out.k = fr.filter.vo_scale();
  out.k_sigma = fr.filter.vo_scale_sigma();
  return out;
}

}  // namespace

TEST(EskfVoScale, ATwoPercentScaleErrorIsLearnedBetweenFixes) {
  // GIVEN VO 2 % long (one sigma of the datasheet's prior), fixes 20 s apart
  const ScaleRun learned = fly(61, 1.02);
  EskfConfig pinned = matched_config();
  pinned.vo_scale.initial_sigma = 1e-6;  // the scale believed exactly 1
  pinned.vo_scale.random_walk_per_rts = 0.0;
  const ScaleRun fixed = fly(61, 1.02, pinned);
  std::printf("[vo scale] true 1.020, estimate %.4f (sigma %.4f); position RMS after 60 s %.1f m (scale pinned: %.1f m)\n",
              learned.k, learned.k_sigma, rms_error_after(learned.r, 60.0), rms_error_after(fixed.r, 60.0));
  // THEN the scale is learned to within 3 sigma, far better than its 2 % prior...
  EXPECT_LT(std::abs(learned.k - 1.02), 3.0 * learned.k_sigma);
  EXPECT_LT(learned.k_sigma, 0.005);
  // ...and the position between fixes is better than with the scale pinned
  EXPECT_LT(rms_error_after(learned.r, 60.0), 0.8 * rms_error_after(fixed.r, 60.0));
}

TEST(EskfVoScale, NeesOfTheScaleIsInsideItsBand) {
  // GIVEN 40 runs whose VO scale is drawn from the filter's own prior and held (the filter told so:
  // no random walk)
  constexpr int kRuns = 40;
  EskfConfig cfg = matched_config();
  cfg.vo_scale.random_walk_per_rts = 0.0;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> nd(0.0, cfg.vo_scale.initial_sigma);
  NeesOverRuns nees_k;
  for (int run = 0; run < kRuns; ++run) nees_k.add(fly(100 + run, 1.0 + nd(rng), cfg).r, err::kK.offset, 1);
  // THEN the NEES averaged over runs and epochs lies inside the chi-square 95 % band, and so does the
  // run average at most epochs (neighbouring epochs are correlated, so not at 95 % of them)
  const auto b = nees_k.band(1);
  std::printf("[vo scale] NEES (%d runs, %d epochs): mean %.2f (band %.2f-%.2f) inside %d/%d\n", kRuns, b.epochs,
              b.mean, b.lo, b.hi, b.inside, b.epochs);
  EXPECT_GT(b.mean, b.lo);
  EXPECT_LT(b.mean, b.hi);
  EXPECT_GE(b.inside, int(0.75 * b.epochs));
}

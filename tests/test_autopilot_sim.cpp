// The simulated autopilot's GPS_INPUT scoring (pure): accuracy keys as replay reports them, rate and
// gaps outside outages, and how long GPS_INPUT went on into an outage and how soon it came back.
#include <gtest/gtest.h>

#include <cmath>

#include "autopilot_sim/autopilot_sim.hpp"

using namespace orthonav::autopilot_sim;

TEST(AutopilotSimScore, AccuracyRateGapsAndOutages) {
  std::vector<ReceivedFix> fixes;
  // 10 Hz for 60 s; silent from 30.5 s (outage 30..40 s) to 41.0 s; errors 1..4 m, one 30 m.
  for (int i = 0; i < 600; ++i) {
    const double t = 0.1 * i;
    if (t > 30.45 && t < 40.95) continue;
    ReceivedFix f;
    f.t_s = t;
    f.error_m = 1.0 + (i % 4);
    if (i == 100) f.error_m = 30.0;
    f.horiz_accuracy_m = 3.0;
    f.age_ms = 2.0;
    fixes.push_back(f);
  }
  const auto s = score_gps_input(fixes, {{30.0, 40.0}}, 0.0, 60.0);
  const double n = s["frames"].get<double>();
  EXPECT_EQ(n, 600 - 105 - 5);  // 105 never sent; 30.0-30.4 s arrived inside the outage: not scored
  EXPECT_NEAR(s["within_20m"].get<double>(), (n - 1) / n, 1e-12);
  EXPECT_NEAR(s["median_m"].get<double>(), 2.5, 0.51);
  EXPECT_EQ(s["max_m"].get<double>(), 30.0);
  EXPECT_NEAR(s["calib_1x"].get<double>(), 0.75, 0.01);  // errors 1, 2, 3 of 1..4 within 3 m
  EXPECT_NEAR(s["rate_hz"].get<double>(), n / 50.0, 1e-9);
  EXPECT_NEAR(s["gap_p99_ms"].get<double>(), 100.0, 1e-6);  // the outage's own gap is not a gap
  ASSERT_EQ(s["outages"].size(), 1u);
  EXPECT_NEAR(s["outages"][0]["sent_for_s_after_start"].get<double>(), 0.4, 1e-9);
  EXPECT_NEAR(s["outages"][0]["resumed_after_s"].get<double>(), 1.0, 1e-9);
  EXPECT_EQ(s["age_p50_ms"].get<double>(), 2.0);
}

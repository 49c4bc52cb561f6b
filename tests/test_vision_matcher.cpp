// Satellite matcher on real multi-date imagery: NAIP farmland years apart (camera rendered from one
// year, matched against another), LEVIR-CD cross-time pairs, same-epoch sanity, unrelated imagery and
// wrong priors (no fix may be accepted), relief inside the frame, bad input. Thresholds sit below
// what was measured (docs/vision.md), so a regression shows while run-to-run noise does not.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <filesystem>
#include <limits>
#include <random>

#include "maps/geo_raster.hpp"
#include "vision/camera_geometry.hpp"
#include "vision/cpu_matcher.hpp"
#include "vision_test_support.hpp"

using namespace orthonav;
using namespace orthonav::vision;
using namespace orthonav::vision::vtest;

namespace {

const std::string kShared = ORTHONAV_SHARED_DIR;
const std::string kNaip = kShared + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_";

const maps::GeoRaster& naip(int year) {
  static std::map<int, maps::GeoRaster> cache;
  static const std::map<int, std::string> dates{{2009, "20090818"}, {2012, "20120731"}, {2016, "20160816"}, {2020, "20200831"}};
  auto it = cache.find(year);
  if (it == cache.end()) it = cache.emplace(year, maps::GeoRaster::open(kNaip + dates.at(year) + ".tif")).first;
  return it->second;
}

void report(const char* what, const RateCounter& c) {
  std::printf("[vision] %-34s trials %3d  hits %3d (%.0f%%)  false %d  accepted %d  median err %.1f m  within 3 sigma %d/%d  %.0f ms/match\n",
              what, c.trials, c.hits, 100.0 * c.hit_rate(), c.false_fixes, c.accepted, c.median_error(), c.within_3sigma,
              c.accepted, c.trials ? c.ms_total / c.trials : 0.0);
}

}  // namespace

TEST(SatelliteMatcher, CrossDateNaipFarmland) {
  // Camera sees one year, the map is another, 4-11 years apart; heading random, yaw error 3 deg,
  // tilt 2 deg (0.3 deg error), height error 3 %, prior sigma 50 m.
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(2024);
  RateCounter c;
  const std::vector<std::pair<int, int>> pairs{{2020, 2012}, {2016, 2009}, {2012, 2020}};
  for (const auto& [q, mp] : pairs)
    for (int i = 0; i < 10; ++i) {
      const Trial t = make_trial(naip(q), cam, rng, TrialOptions{});
      c.add(m.match(t.request, naip(mp)), t.truth, 20.0);
    }
  report("NAIP cross-date (3 year pairs)", c);
  EXPECT_EQ(c.false_fixes, 0);
  EXPECT_GE(c.hit_rate(), 0.70);  // measured 0.87 over 96 trials
  EXPECT_LE(c.median_error(), 10.0);
  EXPECT_GE(c.within_3sigma, int(0.8 * c.accepted));  // covariance not over-optimistic
}

TEST(SatelliteMatcher, SameEpochNaipSanity) {
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(7);
  RateCounter c;
  for (int i = 0; i < 10; ++i) {
    const Trial t = make_trial(naip(2016), cam, rng, TrialOptions{});
    c.add(m.match(t.request, naip(2016)), t.truth, 20.0);
  }
  report("NAIP same-epoch", c);
  EXPECT_EQ(c.false_fixes, 0);
  EXPECT_GE(c.hit_rate(), 0.8);
}

TEST(SatelliteMatcher, HeadingSweepFollowsTheHeadingSigma) {
  CpuMatcherOptions o;
  using V = std::vector<double>;
  // The narrowest sweep unless the request says its heading is uncertain; 2 sigma, capped.
  EXPECT_EQ(yaw_hypotheses_deg(o, 0.0), (V{0, -3, 3}));
  EXPECT_EQ(yaw_hypotheses_deg(o, std::nan("")), (V{0, -3, 3}));
  EXPECT_EQ(yaw_hypotheses_deg(o, geo::deg2rad(2.24)), (V{0, -3, 3}));
  EXPECT_EQ(yaw_hypotheses_deg(o, geo::deg2rad(3.0)), (V{0, -3, 3}));
  EXPECT_EQ(yaw_hypotheses_deg(o, geo::deg2rad(4.5)), (V{0, -3, 3, -9, 9}));
  EXPECT_EQ(yaw_hypotheses_deg(o, geo::deg2rad(7.5)), (V{0, -3, 3, -9, 9, -15, 15}));
  EXPECT_EQ(yaw_hypotheses_deg(o, geo::deg2rad(40.0)).size(), 7u);

  // GIVEN frames whose given yaw is 10 deg off (a compass-only heading), same-epoch imagery
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(11);
  RateCounter narrow, wide;
  std::vector<double> rot_err_deg;
  int hypotheses_narrow = 0;
  for (int i = 0; i < 8; ++i) {
    TrialOptions to;
    to.yaw_sigma_deg = 0.0;
    Trial t = make_trial(naip(2016), cam, rng, to);
    t.request.attitude.yaw += geo::deg2rad(10.0);
    // WHEN the request says the heading is good (the default sweep) and when it says it is uncertain
    const SatelliteFix a = m.match(t.request, naip(2016));
    narrow.add(a, t.truth, 20.0);
    hypotheses_narrow = std::max(hypotheses_narrow, a.diag.yaw_hypotheses);
    t.request.yaw_sigma_rad = geo::deg2rad(7.5);
    const SatelliteFix b = m.match(t.request, naip(2016));
    wide.add(b, t.truth, 20.0);
    // the measured heading (given + rotation) is the true one
    if (b.ok) rot_err_deg.push_back(b.diag.rotation_deg + 10.0);
  }
  report("10 deg yaw error, narrow sweep", narrow);
  report("10 deg yaw error, +-15 deg sweep", wide);
  // THEN only the wide sweep fixes them, with the heading error measured
  EXPECT_LE(hypotheses_narrow, 3);
  EXPECT_LE(narrow.hit_rate(), 0.25);
  EXPECT_GE(wide.hit_rate(), 0.75);
  EXPECT_EQ(wide.false_fixes, 0);
  for (double e : rot_err_deg) EXPECT_LT(std::abs(e), 1.5);
}

// Relief inside the frame (hills of +-30 % of the height above ground, 1.6 km apart): orthorectified
// on the flat plane under the prediction, the frame no longer lies on the orthophoto; given the
// terrain around the prediction (as from a DEM), it is placed as the map was made.
TEST(SatelliteMatcher, OrthorectifiesOntoTheGivenTerrain) {
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(31);
  RateCounter flat, terrain;
  for (int i = 0; i < 8; ++i) {
    TrialOptions to;
    to.height_error_rel = 0.0;
    Trial t = make_trial(naip(2016), cam, rng, to);
    const double h = t.request.height_agl_m;
    // Terrain height (m) at (east, north) metres from the truth's nadir; zero under the nadir.
    const double amp = 0.3 * h, k = 2 * M_PI / 1600.0, e0 = 400.0 * (i % 3), n0 = 250.0 * (i % 4);
    auto ground_m = [=](double e, double n) {
      return amp * (std::sin(k * (e + e0)) * std::cos(k * (n + n0)) - std::sin(k * e0) * std::cos(k * n0));
    };
    const HeightBelow below_truth = [=](const Eigen::Vector2d& en) { return h - ground_m(en.x(), en.y()); };
    const cv::Mat img = render_view(naip(2016), cam, {t.truth, t.request.attitude, h, below_truth});
    ASSERT_FALSE(img.empty());
    t.request.image = img;
    t.request.attitude.yaw += geo::deg2rad(1.0 * (i % 3 - 1));  // the autopilot heading error
    flat.add(m.match(t.request, naip(2016)), t.truth, 20.0);
    // The DEM around the prediction (which is off the truth by the prior error).
    const geo::LocalFrame lf({t.truth.lat_deg, t.truth.lon_deg, 0.0});
    const Eigen::Vector3d p = lf.to_ned({t.request.predicted.lat_deg, t.request.predicted.lon_deg, 0.0});
    const Eigen::Vector2d pred_en(p.y(), p.x());
    t.request.height_agl_m = below_truth(pred_en);
    t.request.height_below = [=](const Eigen::Vector2d& en) { return below_truth(en + pred_en); };
    terrain.add(m.match(t.request, naip(2016)), t.truth, 20.0);
  }
  report("hills +-30 % of AGL, flat ground", flat);
  report("hills +-30 % of AGL, given terrain", terrain);
  EXPECT_EQ(terrain.false_fixes, 0);
  EXPECT_GE(terrain.hits, 7);
  EXPECT_LE(terrain.median_error(), 5.0);
  EXPECT_GE(terrain.hits, flat.hits + 2);
}

TEST(SatelliteMatcher, WrongPriorNeverFixes) {
  // The truth lies 700-1000 m from a prior that claims 50 m: whatever the window holds is wrong.
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(99);
  RateCounter c;
  TrialOptions o;
  o.wrong_prior_min_m = 700.0;
  for (int i = 0; i < 20; ++i) {
    const Trial t = make_trial(naip(2012 + 4 * (i % 3 == 0)), cam, rng, o);
    c.add(m.match(t.request, naip(i % 2 ? 2009 : 2020)), t.truth, 20.0, /*any_fix_is_false=*/true);
  }
  report("NAIP wrong prior (no fix allowed)", c);
  EXPECT_EQ(c.accepted, 0);
}

TEST(SatelliteMatcher, UnrelatedImageryNeverFixes) {
  // Texas suburb frames (the Caliterra orthomosaic preview, taken as 1.5 m/px) against North Dakota
  // farmland, placed at the prior.
  const cv::Mat suburb = cv::imread(kShared + "/data/caliterra_rgb_sequence/odm_orthomosaic_overview.png");
  ASSERT_FALSE(suburb.empty());
  const geo::LatLon tl{30.2, -98.0};
  const geo::LatLon br = geo::destination(geo::destination(tl, 180.0, 1.5 * suburb.rows), 90.0, 1.5 * suburb.cols);
  const ImageMapSource query(suburb, tl, br);
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(5);
  int accepted = 0;
  for (int i = 0; i < 8; ++i) {
    TrialOptions o;
    o.min_height_m = 600, o.max_height_m = 800, o.margin_frac = 0.35;
    Trial t = make_trial(query, cam, rng, o);
    const auto b = naip(2012).bounds();
    t.request.predicted = {b.min_lat_deg + (0.25 + 0.07 * i) * (b.max_lat_deg - b.min_lat_deg), b.center().lon_deg};
    const SatelliteFix f = m.match(t.request, naip(2012));
    accepted += f.ok;
    EXPECT_NE(f.reason, NoFixReason::kNone);
  }
  EXPECT_EQ(accepted, 0);
}

TEST(SatelliteMatcher, LevirCrossTimePairs) {
  // 0.5 m Google Earth crops 5-14 years apart (Austin, TX): construction, vegetation, shadows.
  struct Pair {
    const char* name;
    double lon_left, lat_top, lon_right, lat_bottom;  // the 1024 px tile
    int row, col;                                     // crop offset in the tile
  };
  const std::vector<Pair> pairs{
      {"train_36_0512_0512", -97.90878027677536, 30.198666751384735, -97.90328711271286, 30.193173587322235, 512, 512},
      {"train_386_0512_0768", -97.82363623380661, 30.066830813884735, -97.81814306974411, 30.061337649822235, 512, 768},
      {"train_412_0512_0768", -97.87582129240036, 29.973447024822235, -97.87032812833786, 29.967953860759735, 512, 768},
      {"val_27_0000_0256", -97.57781714200974, 30.454098880290985, -97.57232397794724, 30.448605716228485, 0, 256}};
  const std::string dir = kShared + "/data/levir_cd_samples/";
  CpuSatelliteMatcher m;
  NaiveSiftMatcher naive;
  const auto cam = test_camera(640, 480, 640.0);
  std::mt19937 rng(3);
  RateCounter c, same, base;
  for (const auto& p : pairs)
    for (int swap = 0; swap < 2; ++swap) {
      cv::Mat a = cv::imread(dir + "A/" + p.name + ".png"), b = cv::imread(dir + "B/" + p.name + ".png");
      ASSERT_FALSE(a.empty() || b.empty()) << p.name;
      if (swap) std::swap(a, b);
      const double dlon = (p.lon_right - p.lon_left) / 1024, dlat = (p.lat_top - p.lat_bottom) / 1024;
      const geo::LatLon tl{p.lat_top - (p.row + 0.5) * dlat, p.lon_left + (p.col + 0.5) * dlon};
      const geo::LatLon br{p.lat_top - (p.row + a.rows - 0.5) * dlat, p.lon_left + (p.col + a.cols - 0.5) * dlon};
      const ImageMapSource query(a, tl, br), map(b, tl, br);
      TrialOptions o;
      o.prior_sigma_m = 5.0, o.min_height_m = o.max_height_m = 60.0, o.margin_frac = 0.42;
      o.tilt_sigma_deg = 1.0, o.yaw_sigma_deg = 2.0;
      for (int i = 0; i < 2; ++i) {
        const Trial t = make_trial(query, cam, rng, o);
        c.add(m.match(t.request, map), t.truth, 5.0);
        same.add(m.match(t.request, query), t.truth, 5.0);
        if (i == 0) base.add(naive.match(t.request, map), t.truth, 5.0);
      }
    }
  report("LEVIR cross-time", c);
  report("LEVIR same-epoch", same);
  report("LEVIR naive baseline", base);
  EXPECT_EQ(c.false_fixes, 0);
  EXPECT_GE(c.hits, 3);  // measured 12/32 (two of the four sites changed beyond recognition)
  EXPECT_EQ(same.false_fixes, 0);
  EXPECT_GE(same.hit_rate(), 0.9);
}

TEST(SatelliteMatcher, BadInputIsNoFixNeverThrows) {
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(1);
  const Trial good = make_trial(naip(2012), cam, rng, TrialOptions{});
  auto expect_reason = [&](MatchRequest r, NoFixReason want, const char* what) {
    SatelliteFix f;
    EXPECT_NO_THROW(f = m.match(r, naip(2012))) << what;
    EXPECT_FALSE(f.ok) << what;
    EXPECT_EQ(f.reason, want) << what << ": " << f.detail;
    EXPECT_FALSE(f.detail.empty()) << what;
  };
  MatchRequest r = good.request;
  r.image = cv::Mat();
  expect_reason(r, NoFixReason::kBadInput, "empty image");
  r = good.request;
  r.height_agl_m = std::numeric_limits<double>::quiet_NaN();
  expect_reason(r, NoFixReason::kBadInput, "NaN height");
  r = good.request;
  r.camera.fx_px = 0;
  expect_reason(r, NoFixReason::kBadInput, "no intrinsics");
  r = good.request;
  r.predicted = {123.0, 0.0};
  expect_reason(r, NoFixReason::kBadInput, "bad prior");
  r = good.request;
  r.image = cv::Mat(300, 200, CV_8UC3, cv::Scalar(1, 2, 3));
  expect_reason(r, NoFixReason::kBadInput, "aspect mismatch");
  r = good.request;
  r.attitude.roll = 3.0;  // inverted: the camera looks at the sky
  expect_reason(r, NoFixReason::kBadInput, "no ground in view");
  r = good.request;
  r.image = cv::Mat(720, 960, CV_8UC3, cv::Scalar(90, 120, 100));  // cloud / blank frame
  expect_reason(r, NoFixReason::kLowStructure, "uniform frame");
  r = good.request;
  r.predicted = {10.0, 10.0};  // far outside the map
  expect_reason(r, NoFixReason::kNoMapCoverage, "outside the map");
  // Noise frame (corrupt sensor data): may be low structure, weak or ambiguous, never a fix.
  r = good.request;
  cv::randu(r.image, cv::Scalar::all(0), cv::Scalar::all(255));
  const SatelliteFix noise = m.match(r, naip(2012));
  EXPECT_FALSE(noise.ok) << noise.detail;
}

TEST(SatelliteMatcher, ResultStampedWithFrameTimeAndDiagnostics) {
  CpuSatelliteMatcher m;
  const auto cam = test_camera();
  std::mt19937 rng(11);
  Trial t = make_trial(naip(2016), cam, rng, TrialOptions{}, 123.25);
  const SatelliteFix f = m.match(t.request, naip(2016));
  EXPECT_EQ(f.t_frame_s, 123.25);
  ASSERT_TRUE(f.ok) << f.detail;
  EXPECT_LT(geo::horizontal_error_m(f.position, t.truth), 20.0);
  EXPECT_GT(f.cov_ne_m2(0, 0), 0.0);
  EXPECT_GE(f.diag.patches_inliers, 5);
  EXPECT_GT(f.diag.peak_score, 0.12);
  EXPECT_EQ(f.frame_px.size(), f.map_points.size());
  EXPECT_GE(f.frame_px.size(), 3u);
  EXPECT_NEAR(f.diag.fine_gsd_m, naip(2016).native_gsd_m(), 0.5);
}

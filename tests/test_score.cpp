// Scoring: every metric against hand-computed cases, file round trips, and the report files.
#include <gtest/gtest.h>

#include <unistd.h>
#include <cstdlib>
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "maps/geo_raster.hpp"
#include "score/score.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using namespace orthonav;
using dataset::TruthRecord;
using score::Estimate;

namespace {

const geo::LatLon kOrigin{46.80, 10.24};

const fs::path kTempRoot = test_support::temp_root("test_score");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));
fs::path temp_dir() { return test_support::temp_dir(kTempRoot); }

// Truth flying north from kOrigin, one record per second, `spacing_m` apart.
std::vector<TruthRecord> straight_north(int count, double spacing_m) {
  std::vector<TruthRecord> truth;
  for (int i = 0; i < count; ++i) {
    const geo::LatLon p = geo::destination(kOrigin, 0.0, i * spacing_m);
    truth.push_back({static_cast<double>(i), {p.lat_deg, p.lon_deg, 1000.0}, {}, {}, {}});
  }
  return truth;
}

// An estimate `error_m` east of the truth record.
Estimate east_of(const TruthRecord& t, double error_m, double accuracy_m, const std::string& source,
                 double dt_s = 0.0) {
  const geo::LatLon p = geo::destination({t.position.lat_deg, t.position.lon_deg}, 90.0, error_m);
  return {t.t_s + dt_s, true, {p.lat_deg, p.lon_deg, t.position.alt_m}, accuracy_m, source};
}

}  // namespace

TEST(Score, AccuracyFiguresCoverageAndCalibration) {
  const auto truth = straight_north(6, 10.0);
  std::vector<Estimate> estimates = {east_of(truth[0], 5, 10, "sat"), east_of(truth[1], 15, 10, "sat"),
                                     east_of(truth[2], 30, 10, "sat"), east_of(truth[3], 60, 10, "sat")};
  // truth[4]: no estimate at all; truth[5]: the estimator said "invalid".
  Estimate invalid = east_of(truth[5], 1, 10, "dr");
  invalid.valid = false;
  estimates.push_back(invalid);

  const score::Score s = score::compute_score(estimates, truth, {});
  EXPECT_EQ(s.frames, 6);
  EXPECT_DOUBLE_EQ(s.coverage, 4.0 / 6.0);
  EXPECT_DOUBLE_EQ(s.within_10m, 1.0 / 6.0);  // misses count against every threshold
  EXPECT_DOUBLE_EQ(s.within_20m, 2.0 / 6.0);
  EXPECT_DOUBLE_EQ(s.within_50m, 3.0 / 6.0);
  EXPECT_NEAR(s.median_m, 22.5, 1e-6);  // over the 4 estimated frames
  EXPECT_NEAR(s.rmse_m, std::sqrt((25.0 + 225.0 + 900.0 + 3600.0) / 4.0), 1e-6);
  EXPECT_NEAR(s.max_m, 60.0, 1e-6);
  EXPECT_DOUBLE_EQ(s.calib_1x, 1.0 / 4.0);  // 5 <= 10
  EXPECT_DOUBLE_EQ(s.calib_2x, 2.0 / 4.0);  // 5, 15 <= 20
  EXPECT_NEAR(s.distance_km, 0.05, 1e-9);
  EXPECT_FALSE(s.drift_m_per_km);
  ASSERT_EQ(s.per_frame.size(), 6u);
  EXPECT_FALSE(s.per_frame[4].has_estimate);
  EXPECT_FALSE(s.per_frame[5].has_estimate);
  EXPECT_EQ(s.per_frame[2].source, "sat");
  EXPECT_NEAR(s.per_frame[2].error_m, 30.0, 1e-6);
}

TEST(Score, MedianOfAnOddCountAndEmptyInputs) {
  const auto truth = straight_north(3, 10.0);
  const score::Score s = score::compute_score(
      {east_of(truth[0], 8, 5, "sat"), east_of(truth[1], 2, 5, "sat"), east_of(truth[2], 4, 5, "sat")}, truth, {});
  EXPECT_NEAR(s.median_m, 4.0, 1e-6);
  EXPECT_DOUBLE_EQ(s.within_10m, 1.0);

  const score::Score none = score::compute_score({}, truth, {});
  EXPECT_EQ(none.frames, 3);
  EXPECT_EQ(none.coverage, 0.0);
  EXPECT_EQ(none.median_m, 0.0);
  EXPECT_EQ(score::compute_score({}, {}, {}).frames, 0);
}

TEST(Score, MatchesEstimatesByTime) {
  const auto truth = straight_north(4, 10.0);
  const std::vector<Estimate> estimates = {
      east_of(truth[0], 1, 5, "sat", 0.0005),  // same frame (CSV rounding)
      east_of(truth[1], 2, 5, "sat", 0.4),     // nearest, within 0.5 s
      east_of(truth[2], 3, 5, "sat", -0.3),    // two candidates: the nearer wins
      east_of(truth[2], 9, 5, "sat", 0.2),     //   <- this one
      east_of(truth[3], 4, 5, "sat", 0.6),     // too far: no estimate
  };
  // Shuffled input order must not matter.
  const std::vector<Estimate> shuffled = {estimates[3], estimates[0], estimates[4], estimates[2], estimates[1]};
  const score::Score s = score::compute_score(shuffled, truth, {});
  ASSERT_EQ(s.per_frame.size(), 4u);
  EXPECT_TRUE(s.per_frame[0].has_estimate);
  EXPECT_NEAR(s.per_frame[0].error_m, 1.0, 1e-3);
  EXPECT_TRUE(s.per_frame[1].has_estimate);
  EXPECT_NEAR(s.per_frame[1].error_m, 2.0, 1e-3);
  EXPECT_NEAR(s.per_frame[2].error_m, 9.0, 1e-3);
  EXPECT_FALSE(s.per_frame[3].has_estimate);
  EXPECT_DOUBLE_EQ(s.coverage, 0.75);
}

TEST(Score, DriftPerKmOverDeadReckonedRuns) {
  // 1 km north at 10 m spacing: 5 satellite fixes, then dead reckoning whose error grows 2 -> 12 m.
  const auto truth = straight_north(106, 10.0);
  std::vector<Estimate> estimates;
  for (int i = 0; i < 5; ++i) estimates.push_back(east_of(truth[i], 3.0, 5, "sat"));
  for (int i = 5; i < 106; ++i) estimates.push_back(east_of(truth[i], 2.0 + (i - 5) * 0.1, 20, "dr"));
  const score::Score s = score::compute_score(estimates, truth, {});
  ASSERT_TRUE(s.drift_m_per_km);
  EXPECT_NEAR(*s.drift_m_per_km, 10.0, 1e-4);  // 10 m over the run's 1000 m
  EXPECT_NEAR(s.distance_km, 1.05, 1e-9);
}

TEST(Score, DriftSumsRunsAndIgnoresShortOnes) {
  const auto truth = straight_north(100, 10.0);
  std::vector<Estimate> estimates;
  auto run = [&](int first, int last, const std::string& source, double start_m, double end_m) {
    for (int i = first; i <= last; ++i)
      estimates.push_back(east_of(truth[i], start_m + (end_m - start_m) * (i - first) / (last - first), 5, source));
  };
  run(0, 50, "vo", 1.0, 6.0);     // 500 m, +5 m
  run(51, 52, "sat", 2.0, 2.0);   // anchored: ends the run
  run(53, 83, "imu", 3.0, 12.0);  // 300 m, +9 m
  run(84, 84, "hint", 1.0, 1.0);
  run(85, 90, "dr", 0.0, 50.0);  // 50 m: too short to count
  run(91, 99, "sat", 1.0, 1.0);
  const score::Score s = score::compute_score(estimates, truth, {});
  ASSERT_TRUE(s.drift_m_per_km);
  EXPECT_NEAR(*s.drift_m_per_km, (5.0 + 9.0) / 0.8, 1e-4);
}

TEST(Score, RealtimeFactor) {
  const auto truth = straight_north(2, 10.0);
  EXPECT_DOUBLE_EQ(score::compute_score({}, truth, {100.0, 20.0, {}}).realtime_factor, 5.0);
  EXPECT_DOUBLE_EQ(score::compute_score({}, truth, {100.0, 0.0, {}}).realtime_factor, 0.0);
}

TEST(ScoreFiles, EstimatesRoundTrip) {
  const fs::path dir = temp_dir();
  const auto truth = straight_north(3, 10.0);
  std::vector<Estimate> estimates = {east_of(truth[0], 1, 5.5, "sat"), east_of(truth[1], 2, 7.25, "dr")};
  Estimate invalid;
  invalid.t_s = 2.0;
  invalid.position.lat_deg = std::nan("");
  invalid.source = "init";
  estimates.push_back(invalid);
  score::write_estimates_csv(dir / "estimates.csv", estimates);
  const auto back = score::read_estimates_csv(dir / "estimates.csv");
  ASSERT_EQ(back.size(), 3u);
  for (size_t i = 0; i < 2; ++i) {  // exact, so that re-scoring the file reproduces the run's score
    EXPECT_EQ(back[i].t_s, estimates[i].t_s);
    EXPECT_TRUE(back[i].valid);
    EXPECT_EQ(back[i].position.lat_deg, estimates[i].position.lat_deg);
    EXPECT_EQ(back[i].position.lon_deg, estimates[i].position.lon_deg);
    EXPECT_EQ(back[i].position.alt_m, estimates[i].position.alt_m);
    EXPECT_EQ(back[i].horiz_accuracy_m, estimates[i].horiz_accuracy_m);
    EXPECT_EQ(back[i].source, estimates[i].source);
  }
  EXPECT_FALSE(back[2].valid);
  EXPECT_EQ(back[2].source, "init");
  // Re-scoring the file gives the very same figures as scoring the run in memory.
  EXPECT_EQ(score::compute_score(back, truth, {}).rmse_m, score::compute_score(estimates, truth, {}).rmse_m);
}

TEST(ScoreFiles, MalformedEstimatesNameLineAndColumn) {
  const fs::path file = temp_dir() / "estimates.csv";
  auto expect_error = [&](const std::string& text, int line, int column, const std::string& part) {
    std::ofstream(file, std::ios::binary) << text;
    try {
      score::read_estimates_csv(file);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const dataset::DatasetError& e) {
      EXPECT_EQ(e.line(), line) << e.what();
      EXPECT_EQ(e.column(), column) << e.what();
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
  };
  const std::string header = "t_s,valid,lat_deg,lon_deg,alt_m,horiz_accuracy_m,source\n";
  expect_error(header + "0,2,46,10,0,5,sat\n", 2, 3, "valid must be 0 or 1");
  expect_error(header + "0,1,46,,0,5,sat\n", 2, 8, "lon_deg is empty");
  expect_error(header + "0,1,46,10x,0,5,sat\n", 2, 8, "not a number");
  expect_error(header + "0,1,46,10,0,-5,sat\n", 2, 13, "must not be negative");
  expect_error("t_s,valid,lat_deg,lon_deg\n", 1, 0, "horiz_accuracy_m");
}

TEST(ScoreFiles, TimingsRoundTripAndErrors) {
  const fs::path dir = temp_dir();
  const score::RunTimings timings{180.5, 12.25, {{"match", 1234.5, 540, 80.25}, {"vo", 99.0, 539, 1.5}}};
  score::write_timings_json(dir / "timings.json", timings);
  const score::RunTimings back = score::read_timings_json(dir / "timings.json");
  EXPECT_EQ(back.flight_duration_s, 180.5);
  EXPECT_EQ(back.wall_s, 12.25);
  ASSERT_EQ(back.stages.size(), 2u);
  EXPECT_EQ(back.stages[0].stage, "match");
  EXPECT_EQ(back.stages[0].total_ms, 1234.5);
  EXPECT_EQ(back.stages[0].calls, 540);
  EXPECT_EQ(back.stages[1].max_ms, 1.5);

  std::ofstream(dir / "bad.json") << "{\n  \"wall_s\": 3,\n  \"flight_duration_s\": oops\n}\n";
  try {
    score::read_timings_json(dir / "bad.json");
    ADD_FAILURE();
  } catch (const dataset::DatasetError& e) {
    EXPECT_EQ(e.line(), 3) << e.what();
    EXPECT_EQ(e.column(), 24) << e.what();
  }
  std::ofstream(dir / "missing.json") << "{\"wall_s\": 3}";
  EXPECT_THROW(score::read_timings_json(dir / "missing.json"), dataset::DatasetError);
}

TEST(Report, WritesScoreJsonCsvAndPlots) {
  const auto truth = straight_north(60, 12.0);
  std::vector<Estimate> estimates;
  for (int i = 0; i < 60; ++i) {
    if (i >= 20 && i < 24) continue;  // a gap
    estimates.push_back(east_of(truth[i], i < 30 ? 3.0 + i : 70.0 - i, 8.0 + 0.3 * i, i < 30 ? "sat" : "dr"));
  }
  const score::Score s =
      score::compute_score(estimates, truth, {59.0, 2.0, {{"match", 400.0, 56, 20.0}, {"dr", 5.0, 56, 0.5}}});
  const fs::path dir = temp_dir() / "report";
  score::write_report(dir, s, nullptr, "Synthetic straight line\nattribution: none");

  std::ifstream in(dir / "score.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  for (const char* key :
       {"frames", "coverage", "within_10m", "within_20m", "within_50m", "median_m", "rmse_m", "max_m", "calib_1x",
        "calib_2x", "realtime_factor", "drift_m_per_km", "distance_km", "timings", "title"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["frames"], 60);
  EXPECT_DOUBLE_EQ(j["realtime_factor"].get<double>(), 29.5);
  EXPECT_NEAR(j["timings"]["match"]["mean_ms"].get<double>(), 400.0 / 56, 1e-3);

  std::ifstream csv(dir / "per_frame.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header, "t_s,has_estimate,error_m,horiz_accuracy_m,source,truth_lat,truth_lon,est_lat,est_lon");
  int rows = 0;
  for (std::string line; std::getline(csv, line);) ++rows;
  EXPECT_EQ(rows, 60);

  for (const char* png : {"track.png", "error.png"}) {
    const cv::Mat image = cv::imread((dir / png).string());
    EXPECT_GT(image.cols, 500) << png;
    EXPECT_GT(image.rows, 300) << png;
  }
  EXPECT_NE(score::summary_text(s).find("frames 60"), std::string::npos);
}

TEST(Report, DriftIsNullWithoutDeadReckoning) {
  const auto truth = straight_north(5, 10.0);
  const score::Score s = score::compute_score({east_of(truth[0], 1, 5, "sat")}, truth, {});
  const fs::path dir = temp_dir();
  score::write_report(dir, s, nullptr, "");
  std::ifstream in(dir / "score.json");
  EXPECT_TRUE(nlohmann::json::parse(in)["drift_m_per_km"].is_null());
}

TEST(Report, HandlesNoFramesAndNoEstimates) {
  const fs::path dir = temp_dir();
  score::write_report(dir / "empty", score::compute_score({}, {}, {}), nullptr, "");
  score::write_report(dir / "none", score::compute_score({}, straight_north(1, 10.0), {}), nullptr, "one frame");
  for (const char* run : {"empty", "none"})
    for (const char* png : {"track.png", "error.png"})
      EXPECT_FALSE(cv::imread((dir / run / png).string()).empty()) << run << "/" << png;
}

TEST(Report, DrawsOverAMap) {
  const fs::path tile =
      fs::path(ORTHONAV_SHARED_DIR) / "data/swissimage_ftan/half_0p41m/swissimage_ftan_0p41m_r02048_c02048.tif";
  if (!fs::exists(tile)) GTEST_SKIP() << "shared data not present: " << tile;
  const maps::GeoRaster map = maps::GeoRaster::open(tile.string());
  const geo::LatLon centre = map.bounds().center();
  std::vector<TruthRecord> truth;
  std::vector<Estimate> estimates;
  for (int i = 0; i < 90; ++i) {  // a 250 m circle
    const geo::LatLon p = geo::destination(centre, i * 4.0, 250.0);
    truth.push_back({i * 1.0, {p.lat_deg, p.lon_deg, 2000.0}, {}, {}, {}});
    estimates.push_back(east_of(truth.back(), 2.0 + i * 0.7, 15.0, i % 30 < 20 ? "sat" : "dr"));
  }
  const fs::path dir = temp_dir();
  score::write_report(dir, score::compute_score(estimates, truth, {}), &map,
                      "Ftan circle\nImagery: swisstopo SWISSIMAGE");
  const cv::Mat track = cv::imread((dir / "track.png").string());
  ASSERT_FALSE(track.empty());
  cv::Scalar mean = cv::mean(track);
  EXPECT_GT(mean[0] + mean[1] + mean[2], 100.0);  // imagery, not the plain dark background
}

// Vision on the simulator's replay datasets (sensor noise, blur, JPEG, autopilot telemetry errors,
// seasonal change): VO against truth over the bundled Ftan orthophoto, and keyframe matching on a
// NAIP flight whose camera sees 2020 while the map is 2012.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>

#include "dataset/dataset.hpp"
#include "maps/geo_raster.hpp"
#include "sim/simulator.hpp"
#include "vision/cpu_matcher.hpp"
#include "vision/visual_odometry.hpp"

namespace fs = std::filesystem;
using namespace orthonav;
using namespace orthonav::vision;

namespace {

fs::path temp_dir(const std::string& tag) {
  const fs::path d = fs::temp_directory_path() / ("orthonav_vision_sim_" + tag + "_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

geo::EulerRad attitude_of(const dataset::FrameRecord& f) {
  return {geo::deg2rad(f.roll_deg.value_or(0)), geo::deg2rad(f.pitch_deg.value_or(0)), geo::deg2rad(f.yaw_deg.value_or(0))};
}

}  // namespace

TEST(VisionOnSimulator, VisualOdometryAgainstTruth) {
  sim::SimConfig cfg;
  cfg.map_path = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  cfg.duration_s = 20.0;
  cfg.altitude_agl_m = 350.0;
  cfg.speed_mps = 25.0;
  cfg.seed = 3;
  cfg.season_strength = 0.0;  // VO compares frames with frames; skipping the seasonal map saves time
  cfg.out_dir = temp_dir("vo");
  sim::simulate(cfg);
  const dataset::Dataset ds = dataset::load_dataset(cfg.out_dir);
  const auto truth = dataset::load_truth(cfg.out_dir);
  ASSERT_EQ(truth.size(), ds.frames.size());
  VisualOdometry vo(ds.flight.camera);
  int pairs = 0, valid = 0, within3 = 0;
  double err2 = 0, max_err = 0, dist = 0;
  Eigen::Vector2d drift = Eigen::Vector2d::Zero();
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    const auto& f = ds.frames[i];
    const VoResult r = vo.process({f.t_s, ds.load_image(f), attitude_of(f), f.alt_m.value_or(0) - ds.flight.ground_elevation_m});
    if (i == 0) continue;
    ++pairs;
    const geo::LocalFrame lf(truth[i - 1].position);
    const Eigen::Vector3d ned = lf.to_ned(truth[i].position);
    const Eigen::Vector2d d(ned.x(), ned.y());
    dist += d.norm();
    if (!r.valid) {
      drift -= d;
      continue;
    }
    ++valid;
    const Eigen::Vector2d e = r.displacement_ne_m - d;
    err2 += e.squaredNorm();
    max_err = std::max(max_err, e.norm());
    drift += e;
    within3 += double(e.transpose() * r.cov_ne_m2.inverse() * e) <= 9.0;
  }
  const double rms = std::sqrt(err2 / std::max(1, valid));
  std::printf("[vision] VO on simulator flight (Ftan, 350 m, 25 m/s): %d/%d valid, rms %.2f m/frame, max %.2f m, "
              "drift %.1f m over %.0f m (%.2f %%), %d/%d within 3 sigma\n",
              valid, pairs, rms, max_err, drift.norm(), dist, 100 * drift.norm() / dist, within3, valid);
  // The simulated autopilot reports roll/pitch with 0.3 deg white noise (x 350 m, two frames: 2.5 m
  // per axis) and heading with a 2 deg bias (3.5 % cross-track drift): that is what VO inherits.
  EXPECT_GE(valid, pairs - 2);
  EXPECT_LT(rms, 5.0);
  EXPECT_LT(drift.norm(), 0.06 * dist);
  EXPECT_GE(within3, int(0.85 * valid));
  fs::remove_all(cfg.out_dir);
}

TEST(VisionOnSimulator, CrossDateKeyframesOnNaipFlight) {
  const std::string naip = std::string(ORTHONAV_SHARED_DIR) + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_";
  sim::SimConfig cfg;
  cfg.map_path = naip + "20120731.tif";
  cfg.render_from_path = naip + "20200831.tif";
  cfg.duration_s = 30.0;
  cfg.altitude_agl_m = 800.0;
  cfg.speed_mps = 30.0;
  cfg.season_strength = 0.5;  // on top of the real 8-year change
  cfg.seed = 11;
  cfg.out_dir = temp_dir("naip");
  sim::simulate(cfg);
  const dataset::Dataset ds = dataset::load_dataset(cfg.out_dir);
  const auto truth = dataset::load_truth(cfg.out_dir);
  const maps::GeoRaster map = maps::GeoRaster::open(ds.map_path().string());
  CpuSatelliteMatcher m;
  std::mt19937 rng(1);
  std::normal_distribution<double> n01(0, 1);
  int tried = 0, hits = 0, false_fixes = 0;
  double sum_err = 0;
  for (std::size_t i = 0; i < ds.frames.size(); i += 4) {
    const auto& f = ds.frames[i];
    MatchRequest r;
    r.t_frame_s = f.t_s;
    r.image = ds.load_image(f);
    r.camera = ds.flight.camera;
    r.attitude = attitude_of(f);
    r.height_agl_m = f.alt_m.value_or(0) - ds.flight.ground_elevation_m;
    const geo::LatLon t{truth[i].position.lat_deg, truth[i].position.lon_deg};
    r.predicted = geo::destination(geo::destination(t, 90.0, 40.0 * n01(rng)), 0.0, 40.0 * n01(rng));
    r.predicted_cov_ne_m2 = Eigen::Matrix2d::Identity() * 1600.0;
    const SatelliteFix fix = m.match(r, map);
    ++tried;
    EXPECT_EQ(fix.t_frame_s, f.t_s);
    if (!fix.ok) continue;
    const double e = geo::horizontal_error_m(fix.position, t);
    (e <= 20.0 ? hits : false_fixes)++;
    sum_err += e;
  }
  std::printf("[vision] simulator NAIP flight, camera 2020 vs map 2012, 800 m: %d/%d keyframes fixed within 20 m, "
              "%d false, mean error %.1f m\n",
              hits, tried, false_fixes, hits + false_fixes ? sum_err / (hits + false_fixes) : 0.0);
  EXPECT_EQ(false_fixes, 0);
  EXPECT_GE(hits, int(0.4 * tried));  // measured 14/24
  fs::remove_all(cfg.out_dir);
}

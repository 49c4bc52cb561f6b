// simulate() end to end on a small real map (NAIP farmland, 5 m): identical seeds give identical
// dataset files, other seeds other files; the automatic route keeps every frame over imagery;
// cloud spans give blank frames; route files are parsed strictly with file:line:column errors.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "dataset/dataset.hpp"
#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "sim/camera.hpp"
#include "sim/random.hpp"
#include "sim/route.hpp"
#include "sim/simulator.hpp"
#include "sim/unknown_sensors.hpp"

namespace orthonav::sim {
namespace {

namespace fs = std::filesystem;

const std::string kNaip = std::string(ORTHONAV_SHARED_DIR) + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_20120731.tif";

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("orthonav_test_sim_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

SimConfig small_config(const fs::path& out, uint64_t seed) {
  SimConfig c;
  c.map_path = kNaip;
  c.out_dir = out;
  c.seed = seed;
  c.duration_s = 10.0;
  c.altitude_agl_m = 150.0;
  c.image_width_px = 160;
  c.image_height_px = 120;
  c.season_strength = 1.0;
  return c;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Every regular file of a dataset folder (relative path -> bytes).
std::map<std::string, std::string> files_of(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = slurp(e.path());
  }
  return out;
}

class SimDeterminism : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    a_ = temp_dir("a");
    b_ = temp_dir("b");
    c_ = temp_dir("c");
    summary_a_ = simulate(small_config(a_, 5));
    simulate(small_config(b_, 5));
    simulate(small_config(c_, 6));
  }
  static void TearDownTestSuite() {
    for (const fs::path& d : {a_, b_, c_}) fs::remove_all(d);
  }
  static fs::path a_, b_, c_;
  static SimSummary summary_a_;
};
fs::path SimDeterminism::a_, SimDeterminism::b_, SimDeterminism::c_;
SimSummary SimDeterminism::summary_a_;

TEST_F(SimDeterminism, SameSeedGivesIdenticalFiles) {
  const auto fa = files_of(a_), fb = files_of(b_);
  ASSERT_EQ(fa.size(), fb.size());
  EXPECT_EQ(fa.size(), 4u + 30u);  // flight.yaml, frames.csv, imu.csv, truth.csv + 30 frames
  for (const auto& [name, bytes] : fa) {
    ASSERT_TRUE(fb.count(name)) << name;
    EXPECT_TRUE(bytes == fb.at(name)) << name << " differs between two runs with the same seed";
  }
}

TEST_F(SimDeterminism, OtherSeedGivesOtherFiles) {
  const auto fa = files_of(a_), fc = files_of(c_);
  for (const char* name : {"imu.csv", "truth.csv", "frames.csv", "flight.yaml", "frames/000005.jpg"}) {
    ASSERT_TRUE(fa.count(name) && fc.count(name)) << name;
    EXPECT_NE(fa.at(name), fc.at(name)) << name;
  }
}

TEST_F(SimDeterminism, DatasetLoadsBackAndIsConsistent) {
  const dataset::Dataset ds = dataset::load_dataset(a_);
  EXPECT_EQ(summary_a_.frames, 30);
  EXPECT_EQ(summary_a_.imu_samples, 2001);
  ASSERT_EQ(ds.frames.size(), 30u);
  ASSERT_EQ(ds.imu.size(), 2001u);
  EXPECT_DOUBLE_EQ(ds.imu.front().t_s, 0.0);
  EXPECT_NEAR(ds.imu.back().t_s, 10.0, 1e-9);
  EXPECT_EQ(ds.flight.map, kNaip);
  EXPECT_EQ(ds.flight.camera.width_px, 160);
  const std::vector<dataset::TruthRecord> truth = dataset::load_truth(a_);
  ASSERT_EQ(truth.size(), ds.frames.size());
  for (size_t i = 0; i < truth.size(); ++i) {
    EXPECT_DOUBLE_EQ(truth[i].t_s, ds.frames[i].t_s);
    EXPECT_NEAR(*ds.frames[i].alt_m, truth[i].position.alt_m, 3.0);  // baro
    EXPECT_NEAR(truth[i].position.alt_m, 150.0, 10.0);
  }
  // The initial fix is GPS-like: a few metres off the truth at the start.
  const double fix_err = geo::distance_m({ds.flight.initial_fix.lat_deg, ds.flight.initial_fix.lon_deg},
                                         {truth[0].position.lat_deg, truth[0].position.lon_deg});
  EXPECT_LT(fix_err, 25.0);
  EXPECT_GT(ds.flight.initial_v_ned_mps.head<2>().norm(), 15.0);
  const cv::Mat img = ds.load_image(ds.frames[3]);
  EXPECT_EQ(img.cols, 160);
  EXPECT_EQ(img.rows, 120);
}

TEST_F(SimDeterminism, RouteKeepsEveryFootprintOverImagery) {
  EXPECT_EQ(summary_a_.frames_missing_imagery, 0);
  EXPECT_TRUE(summary_a_.automatic_route);
  // Independently, from the written truth: every probed ground point of every frame has imagery.
  const maps::GeoRaster map = maps::GeoRaster::open(kNaip);
  const dataset::Dataset ds = dataset::load_dataset(a_);
  for (const dataset::TruthRecord& t : dataset::load_truth(a_)) {
    const geo::LocalFrame frame({t.position.lat_deg, t.position.lon_deg, ds.flight.ground_elevation_m});
    const Eigen::Quaterniond q = geo::quat_from_euler(
        {geo::deg2rad(*t.roll_deg), geo::deg2rad(*t.pitch_deg), geo::deg2rad(*t.yaw_deg)});
    const CameraPose pose = camera_pose(ds.flight.camera, Eigen::Vector3d(0, 0, -(t.position.alt_m - ds.flight.ground_elevation_m)), q);
    for (const Eigen::Vector2d& px : footprint_probe_pixels(ds.flight.camera, 4)) {
      const auto g = ground_point(ds.flight.camera, pose, px, 0.0);
      ASSERT_TRUE(g.has_value());
      const geo::LatLonAlt lla = frame.from_ned(*g);
      EXPECT_TRUE(map.has_imagery_at({lla.lat_deg, lla.lon_deg})) << "frame at t=" << t.t_s;
    }
  }
}

TEST(SimOutput, BlankSpansGiveCloudFrames) {
  const fs::path out = temp_dir("blank");
  SimConfig c = small_config(out, 9);
  c.blank_spans_s = {{3.0, 5.0}};
  const SimSummary s = simulate(c);
  EXPECT_EQ(s.blank_frames, 6);  // frames at 3.17 .. 4.83 s
  const dataset::Dataset ds = dataset::load_dataset(out);
  ASSERT_EQ(ds.frames.size(), 30u);
  for (const dataset::FrameRecord& f : ds.frames) {
    cv::Mat grey, fine, coarse;
    cv::cvtColor(ds.load_image(f), grey, cv::COLOR_BGR2GRAY);
    grey.convertTo(grey, CV_32F);
    // Band-pass (above pixel noise, below vignetting): what a feature tracker could hold on to.
    cv::GaussianBlur(grey, fine, cv::Size(0, 0), 1.5);
    cv::GaussianBlur(grey, coarse, cv::Size(0, 0), 6.0);
    cv::Scalar mean, sd, texture_mean, texture;
    cv::meanStdDev(grey, mean, sd);
    cv::meanStdDev(fine - coarse, texture_mean, texture);
    const bool blank = f.t_s >= 3.0 && f.t_s < 5.0;
    if (blank) {
      EXPECT_GT(mean[0], 170.0) << f.image;
      EXPECT_LT(texture[0], 2.0) << f.image;
    } else {
      EXPECT_LT(mean[0], 170.0) << f.image;
      EXPECT_GT(texture[0], 2.5) << f.image;
    }
  }
  fs::remove_all(out);
}

TEST(SimRoute, ParsesRouteFiles) {
  const auto r = parse_route_text(
      "# survey\nlat_deg,lon_deg,alt_agl_m\n47.1, 9.5, 300\n\n47.11,9.51,   # default altitude\n47.12,9.49,250 # last\n",
      "route.csv");
  ASSERT_EQ(r.size(), 3u);
  EXPECT_DOUBLE_EQ(r[0].position.lat_deg, 47.1);
  EXPECT_DOUBLE_EQ(*r[0].alt_agl_m, 300.0);
  EXPECT_FALSE(r[1].alt_agl_m.has_value());
  EXPECT_DOUBLE_EQ(*r[2].alt_agl_m, 250.0);
  EXPECT_EQ(parse_route_text("lat_deg,lon_deg\r\n1,2\r\n3,4\r\n", "r").size(), 2u);
}

TEST(SimRoute, BadRouteFileNamesFileLineAndColumn) {
  auto message = [](const std::string& text) {
    try {
      parse_route_text(text, "route.csv");
    } catch (const SimError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message("lat_deg,lon_deg\n47.1,9.5\n47.2,9.x5\n").rfind("route.csv:3:6: '9.x5' is not a number", 0), 0u)
      << message("lat_deg,lon_deg\n47.1,9.5\n47.2,9.x5\n");
  EXPECT_EQ(message("lat,lon\n1,2\n").rfind("route.csv:1:1:", 0), 0u);
  EXPECT_EQ(message("lat_deg,lon_deg\n95,2\n1,2\n").rfind("route.csv:2:1: latitude", 0), 0u);
  EXPECT_EQ(message("lat_deg,lon_deg\n1,2,3\n1,2\n").rfind("route.csv:2:5:", 0), 0u);
  EXPECT_EQ(message("lat_deg,lon_deg,alt_agl_m\n1,2,5\n1,2\n").rfind("route.csv:2:5: altitude", 0), 0u);
  EXPECT_NE(message("lat_deg,lon_deg\n1,2\n").find("at least two waypoints"), std::string::npos);

  // Through simulate(), a bad file is a SimError naming the file and line.
  const fs::path dir = temp_dir("route");
  fs::create_directories(dir);
  std::ofstream(dir / "bad.csv") << "lat_deg,lon_deg\n47.0,-99.3\nnorth,-99.2\n";
  SimConfig c = small_config(dir / "out", 1);
  c.route_file = (dir / "bad.csv").string();
  try {
    simulate(c);
    ADD_FAILURE() << "no error for a bad route file";
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.csv:3:1:"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(SimOutput, RejectsBadConfiguration) {
  SimConfig c = small_config(temp_dir("cfg"), 1);
  c.map_path = "/nonexistent/map.tif";
  EXPECT_THROW(simulate(c), SimError);
  c = small_config(temp_dir("cfg"), 1);
  c.duration_s = -1.0;
  EXPECT_THROW(simulate(c), SimError);
  c = small_config(temp_dir("cfg"), 1);
  c.altitude_agl_m = 2500.0;  // footprint larger than the 4.7 km map
  try {
    simulate(c);
    ADD_FAILURE() << "no error for a footprint larger than the map";
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("map too small"), std::string::npos) << e.what();
  }
}

TEST(SimOutput, TerrainAndMisregistrationChangeOnlyWhatTheCameraSees) {
  // GIVEN a short Ftan flight flat, then over the SRTM terrain with a relief and a misregistered map
  const std::string ftan = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  const std::string dem = std::string(ORTHONAV_SHARED_DIR) + "/data/srtm_graubuenden/ftan_srtm3.tif";
  SimConfig c = small_config(temp_dir("flat"), 3);
  c.map_path = ftan;
  c.ground_elevation_m = 1650.0;
  c.altitude_agl_m = 800.0;  // 2450 m: above the tile's highest ground (2367 m)
  simulate(c);
  SimConfig w = c;
  w.out_dir = temp_dir("world");
  w.terrain_dem_path = dem;
  w.relief_rms_m = 20.0;
  w.misregistration_rms_m = 4.0;
  w.map_offset_m = 3.0;
  w.estimator_dem_path = dem;
  simulate(w);
  // THEN the flight, its IMU and its truth are the same; the frames differ; flight.yaml says what the
  // world was and gives the estimator the DEM
  EXPECT_EQ(slurp(c.out_dir / "truth.csv"), slurp(w.out_dir / "truth.csv"));
  EXPECT_EQ(slurp(c.out_dir / "imu.csv"), slurp(w.out_dir / "imu.csv"));
  EXPECT_NE(slurp(c.out_dir / "frames/000005.jpg"), slurp(w.out_dir / "frames/000005.jpg"));
  const dataset::Dataset ds = dataset::load_dataset(w.out_dir);
  EXPECT_EQ(ds.flight.dem, dem);
  EXPECT_NE(ds.flight.notes.find("terrain: " + dem + " + relief RMS 20.0 m"), std::string::npos) << ds.flight.notes;
  EXPECT_NE(ds.flight.notes.find("map misregistered against the world"), std::string::npos) << ds.flight.notes;
  // ...and a flight below the mountains stops with what to change
  SimConfig low = w;
  low.out_dir = temp_dir("low");
  low.ground_elevation_m = 1200.0;
  low.altitude_agl_m = 100.0;
  try {
    simulate(low);
    ADD_FAILURE() << "no error for a flight into the terrain";
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("raise --altitude-m"), std::string::npos) << e.what();
  }
  for (const fs::path& d : {c.out_dir, w.out_dir, low.out_dir}) fs::remove_all(d);
}

TEST(SimOutput, UnknownSensorsAreDrawnFromTheirRangesAndNotToldToTheEstimator) {
  // The documented ranges hold over many seeds and are used across (not stuck at one value)
  double lo_off = 1.0, hi_off = 0.0, lo_f = 2.0, hi_f = 0.0;
  for (uint64_t seed = 0; seed < 500; ++seed) {
    const UnknownSensors u = UnknownSensors::draw(seed);
    EXPECT_GE(u.imu_noise_scale, 0.7);
    EXPECT_LE(u.imu_noise_scale, 1.6);
    EXPECT_GE(u.ahrs_heading_scale, 0.5);
    EXPECT_LE(u.ahrs_heading_scale, 2.0);
    EXPECT_GE(u.baro_drift_scale, 0.5);
    EXPECT_LE(u.baro_drift_scale, 3.0);
    EXPECT_GE(u.exposure_s, 0.002);
    EXPECT_LE(u.exposure_s, 0.012);
    EXPECT_LE(u.exposure_jitter_sigma_s, 0.008);
    lo_off = std::min(lo_off, u.time_offset_s), hi_off = std::max(hi_off, u.time_offset_s);
    lo_f = std::min(lo_f, u.focal_scale), hi_f = std::max(hi_f, u.focal_scale);
  }
  EXPECT_LT(lo_off, 0.005);
  EXPECT_GT(hi_off, 0.075);
  EXPECT_LT(lo_f, 0.982);
  EXPECT_GT(hi_f, 1.018);
  // A flight with them keeps its trajectory (truth) and the nominal camera in flight.yaml; its IMU
  // and frames differ, and the notes record what was drawn
  SimConfig c = small_config(temp_dir("nominal"), 4);
  simulate(c);
  SimConfig u = c;
  u.out_dir = temp_dir("unknown");
  u.unknown_sensors = true;
  simulate(u);
  EXPECT_EQ(slurp(c.out_dir / "truth.csv"), slurp(u.out_dir / "truth.csv"));
  EXPECT_NE(slurp(c.out_dir / "imu.csv"), slurp(u.out_dir / "imu.csv"));
  EXPECT_NE(slurp(c.out_dir / "frames/000005.jpg"), slurp(u.out_dir / "frames/000005.jpg"));
  const dataset::Dataset a = dataset::load_dataset(c.out_dir), b = dataset::load_dataset(u.out_dir);
  EXPECT_EQ(a.flight.camera.fx_px, b.flight.camera.fx_px);
  EXPECT_EQ(a.flight.camera.distortion, b.flight.camera.distortion);
  EXPECT_NE(b.flight.notes.find("unknown sensors: " + UnknownSensors::draw(derive_seed(4, "unknown-sensors")).describe()),
            std::string::npos)
      << b.flight.notes;
  for (const fs::path& d : {c.out_dir, u.out_dir}) fs::remove_all(d);
}

TEST(SimOutput, AttitudeErrorsTurnTheCameraAndTheReportedTiltOnly) {
  // A camera mounted 1 deg nose-up on a level aircraft flying east at 500 m sees, at its principal
  // point, the ground 500 tan(1 deg) = 8.73 m ahead, east (hand-computed), not below it
  const geo::CameraModel cam = make_nadir_camera(960, 720, 60.0, {0.0, 0.0, 0.0, 0.0, 0.0});
  AttitudeErrors a;
  a.mount_error = {0.0, geo::deg2rad(1.0), 0.0};
  const Eigen::Quaterniond level_east = geo::quat_from_euler({0.0, 0.0, geo::deg2rad(90.0)});
  const auto g = ground_point(cam, camera_pose(cam, {0.0, 0.0, -500.0}, level_east * a.q_mount_error()),
                              {cam.cx_px, cam.cy_px}, 0.0);
  ASSERT_TRUE(g);
  EXPECT_NEAR(g->x(), 0.0, 1e-6);
  EXPECT_NEAR(g->y(), 500.0 * std::tan(geo::deg2rad(1.0)), 1e-6);
  // Drawn per flight from sigma, reproducibly
  const AttitudeErrors drawn = AttitudeErrors::draw(0.5, 42);
  EXPECT_EQ(drawn.describe(), AttitudeErrors::draw(0.5, 42).describe());
  EXPECT_NEAR(geo::rad2deg(drawn.sigma_rad), 0.5, 1e-12);
  EXPECT_LT(std::abs(geo::rad2deg(drawn.mount_error.pitch)), 2.5);  // 5 sigma

  // A flight with them keeps its truth, IMU and reported heading and altitude; its frames and reported
  // roll/pitch differ, and the notes say what was drawn
  SimConfig c = small_config(temp_dir("aligned"), 4);
  simulate(c);
  SimConfig u = c;
  u.out_dir = temp_dir("misaligned");
  u.attitude_error_deg = 1.0;
  simulate(u);
  EXPECT_EQ(slurp(c.out_dir / "truth.csv"), slurp(u.out_dir / "truth.csv"));
  EXPECT_EQ(slurp(c.out_dir / "imu.csv"), slurp(u.out_dir / "imu.csv"));
  EXPECT_NE(slurp(c.out_dir / "frames/000005.jpg"), slurp(u.out_dir / "frames/000005.jpg"));
  const dataset::Dataset x = dataset::load_dataset(c.out_dir), y = dataset::load_dataset(u.out_dir);
  ASSERT_EQ(x.frames.size(), y.frames.size());
  double max_tilt_diff_deg = 0.0;
  for (std::size_t i = 0; i < x.frames.size(); ++i) {
    EXPECT_EQ(x.frames[i].yaw_deg, y.frames[i].yaw_deg);
    EXPECT_EQ(x.frames[i].alt_m, y.frames[i].alt_m);
    ASSERT_TRUE(x.frames[i].roll_deg && y.frames[i].roll_deg && x.frames[i].pitch_deg && y.frames[i].pitch_deg);
    max_tilt_diff_deg = std::max({max_tilt_diff_deg, std::abs(*x.frames[i].roll_deg - *y.frames[i].roll_deg),
                                  std::abs(*x.frames[i].pitch_deg - *y.frames[i].pitch_deg)});
  }
  EXPECT_GT(max_tilt_diff_deg, 0.01);
  EXPECT_NE(y.flight.notes.find("attitude errors: " + AttitudeErrors::draw(1.0, derive_seed(4, "camera-mount")).describe()),
            std::string::npos)
      << y.flight.notes;
  for (const fs::path& d : {c.out_dir, u.out_dir}) fs::remove_all(d);
}

}  // namespace
}  // namespace orthonav::sim

// Dataset files: exact round trips, deterministic writers, and malformed input rejected at the
// right file:line:column; plus the geotagged-JPEG folder reader on real survey photos.
#include <gtest/gtest.h>

#include <unistd.h>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "dataset/csv.hpp"
#include "dataset/dataset.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using namespace orthonav;
using dataset::DatasetError;

namespace {

const fs::path kCaliterra = fs::path(ORTHONAV_SHARED_DIR) / "data/caliterra_rgb_sequence";

const fs::path kTempRoot = test_support::temp_root("test_dataset");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));
fs::path temp_dir() { return test_support::temp_dir(kTempRoot); }

void write_file(const fs::path& file, const std::string& text) { std::ofstream(file, std::ios::binary) << text; }

std::string read_file(const fs::path& file) {
  std::ostringstream s;
  s << std::ifstream(file, std::ios::binary).rdbuf();
  return s.str();
}

dataset::FlightInfo sample_flight() {
  dataset::FlightInfo f;
  f.name = "test \"flight\"\twith: odd chars";
  f.camera.width_px = 1280;
  f.camera.height_px = 960;
  f.camera.fx_px = 1100.25;
  f.camera.fy_px = 1100.5;
  f.camera.cx_px = 639.5;
  f.camera.cy_px = 479.5;
  f.camera.distortion = {-0.1, 0.01, 1e-4, -2e-4, 0.001};
  f.camera.q_cam_to_body = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  f.map = "maps/ortho.tif";
  f.initial_fix = {46.123456789, 10.987654321, 1234.5};
  f.initial_fix_sigma_m = 3.5;
  f.initial_v_ned_mps = {20.0, -3.25, 0.5};
  f.ground_elevation_m = 812.0;
  f.frame_rate_hz = 3.0;
  f.notes = "line one\nline two";
  return f;
}

std::vector<dataset::FrameRecord> sample_frames() {
  return {{0.0, "frames/000000.jpg", 812.5, 1.5, -2.25, 359.0},
          {1.0 / 3.0, "frames/000001.jpg", std::nullopt, std::nullopt, std::nullopt, std::nullopt},
          {2.0 / 3.0, "frames/000002.jpg", 813.0, 0.0, 0.0, 90.0}};
}

std::vector<dataset::ImuSample> sample_imu() {
  std::vector<dataset::ImuSample> imu;
  for (int i = 0; i < 5; ++i)
    imu.push_back({i * 0.005, {0.1 * i, -1e-7, 3.3333333333333335}, {0.01, -0.2 / 3.0, -9.80665 + i * 1e-9}});
  return imu;
}

std::vector<dataset::TruthRecord> sample_truth() {
  return {{0.0, {46.123456789, 10.987654321, 1234.5}, 1.0, 2.0, 3.0},
          {1.0 / 3.0, {-46.5, -179.999999999, -20.125}, 4.0, 5.0, 6.0}};
}

// Runs `load` and checks the DatasetError it must throw: file name, line, column and message part.
template <typename F>
void expect_error(F load, const std::string& file_name, int line, int column, const std::string& message_part) {
  try {
    load();
    ADD_FAILURE() << "expected a DatasetError for " << file_name;
  } catch (const DatasetError& e) {
    EXPECT_EQ(fs::path(e.file()).filename().string(), file_name) << e.what();
    EXPECT_EQ(e.line(), line) << e.what();
    EXPECT_EQ(e.column(), column) << e.what();
    EXPECT_NE(std::string(e.what()).find(message_part), std::string::npos) << e.what();
  }
}

// A minimal valid dataset whose one file is then replaced by `file_name` = `text`.
fs::path dataset_with(const std::string& file_name, const std::string& text) {
  const fs::path dir = temp_dir();
  dataset::write_flight_yaml(dir / "flight.yaml", sample_flight());
  dataset::write_frames_csv(dir / "frames.csv", sample_frames());
  write_file(dir / file_name, text);
  return dir;
}

}  // namespace

TEST(DatasetError, NamesFileLineAndColumn) {
  EXPECT_STREQ(DatasetError("a.csv", 3, 7, "bad").what(), "a.csv:3:7: bad");
  EXPECT_STREQ(DatasetError("a.csv", 3, 0, "bad").what(), "a.csv:3: bad");
  EXPECT_STREQ(DatasetError("a.csv", 0, 0, "bad").what(), "a.csv: bad");
}

TEST(CameraModel, NadirMountPutsImageTopAtTheNose) {
  const Eigen::Matrix3d r = geo::CameraModel::nadir_mount().toRotationMatrix();
  EXPECT_TRUE(r.col(0).isApprox(Eigen::Vector3d(0, 1, 0), 1e-12));   // image right = right wing
  EXPECT_TRUE(r.col(1).isApprox(Eigen::Vector3d(-1, 0, 0), 1e-12));  // image down = aft
  EXPECT_TRUE(r.col(2).isApprox(Eigen::Vector3d(0, 0, 1), 1e-12));   // optical axis = down
}

TEST(Dataset, RoundTripsEveryFile) {
  const fs::path dir = temp_dir();
  const auto flight = sample_flight();
  dataset::write_flight_yaml(dir / "flight.yaml", flight);
  dataset::write_frames_csv(dir / "frames.csv", sample_frames());
  dataset::write_imu_csv(dir / "imu.csv", sample_imu());
  dataset::write_truth_csv(dir / "truth.csv", sample_truth());

  const dataset::Dataset d = dataset::load_dataset(dir);
  EXPECT_EQ(d.flight.name, flight.name);
  EXPECT_EQ(d.flight.camera.width_px, 1280);
  EXPECT_EQ(d.flight.camera.height_px, 960);
  EXPECT_EQ(d.flight.camera.fx_px, flight.camera.fx_px);
  EXPECT_EQ(d.flight.camera.fy_px, flight.camera.fy_px);
  EXPECT_EQ(d.flight.camera.cx_px, flight.camera.cx_px);
  EXPECT_EQ(d.flight.camera.cy_px, flight.camera.cy_px);
  EXPECT_EQ(d.flight.camera.distortion, flight.camera.distortion);
  EXPECT_TRUE(d.flight.camera.q_cam_to_body.isApprox(flight.camera.q_cam_to_body, 1e-15));
  EXPECT_EQ(d.flight.map, flight.map);
  EXPECT_EQ(d.map_path(), dir / "maps/ortho.tif");
  EXPECT_EQ(d.flight.initial_fix.lat_deg, flight.initial_fix.lat_deg);
  EXPECT_EQ(d.flight.initial_fix.lon_deg, flight.initial_fix.lon_deg);
  EXPECT_EQ(d.flight.initial_fix.alt_m, flight.initial_fix.alt_m);
  EXPECT_EQ(d.flight.initial_fix_sigma_m, 3.5);
  EXPECT_EQ(d.flight.initial_v_ned_mps, flight.initial_v_ned_mps);
  EXPECT_EQ(d.flight.ground_elevation_m, 812.0);
  EXPECT_EQ(d.flight.frame_rate_hz, 3.0);
  EXPECT_EQ(d.flight.notes, flight.notes);

  const auto frames = sample_frames();
  ASSERT_EQ(d.frames.size(), frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_NEAR(d.frames[i].t_s, frames[i].t_s, 1e-9);
    EXPECT_EQ(d.frames[i].image, frames[i].image);
    EXPECT_EQ(d.frames[i].alt_m, frames[i].alt_m);
    EXPECT_EQ(d.frames[i].roll_deg, frames[i].roll_deg);
    EXPECT_EQ(d.frames[i].pitch_deg, frames[i].pitch_deg);
    EXPECT_EQ(d.frames[i].yaw_deg, frames[i].yaw_deg);
  }
  const auto imu = sample_imu();
  ASSERT_EQ(d.imu.size(), imu.size());
  for (size_t i = 0; i < imu.size(); ++i) {  // bit-exact: IMU values are written in full
    EXPECT_EQ(d.imu[i].t_s, imu[i].t_s);
    EXPECT_EQ(d.imu[i].gyro_radps, imu[i].gyro_radps);
    EXPECT_EQ(d.imu[i].accel_mps2, imu[i].accel_mps2);
  }
  const auto truth = dataset::load_truth(dir);
  const auto expected = sample_truth();
  ASSERT_EQ(truth.size(), expected.size());
  for (size_t i = 0; i < truth.size(); ++i) {
    EXPECT_NEAR(truth[i].t_s, expected[i].t_s, 1e-9);
    EXPECT_NEAR(truth[i].position.lat_deg, expected[i].position.lat_deg, 1e-9);
    EXPECT_NEAR(truth[i].position.lon_deg, expected[i].position.lon_deg, 1e-9);
    EXPECT_NEAR(truth[i].position.alt_m, expected[i].position.alt_m, 1e-6);
    EXPECT_EQ(truth[i].yaw_deg, expected[i].yaw_deg);
  }
}

TEST(Dataset, WritersAreDeterministicAndStableThroughARead) {
  const fs::path dir = temp_dir();
  dataset::write_flight_yaml(dir / "flight.yaml", sample_flight());
  dataset::write_frames_csv(dir / "frames.csv", sample_frames());
  dataset::write_imu_csv(dir / "imu.csv", sample_imu());
  dataset::write_truth_csv(dir / "truth.csv", sample_truth());
  const dataset::Dataset d = dataset::load_dataset(dir);
  fs::create_directories(dir / "again");
  dataset::write_flight_yaml(dir / "again/flight.yaml", d.flight);
  dataset::write_frames_csv(dir / "again/frames.csv", d.frames);
  dataset::write_imu_csv(dir / "again/imu.csv", d.imu);
  dataset::write_truth_csv(dir / "again/truth.csv", dataset::load_truth(dir));
  for (const char* name : {"flight.yaml", "frames.csv", "imu.csv", "truth.csv"})
    EXPECT_EQ(read_file(dir / name), read_file(dir / "again" / name)) << name;
}

TEST(Dataset, OptionalFilesAndColumns) {
  const fs::path dir = dataset_with("frames.csv", "# recorded by hand\n\nimage , t_s\nb.png,0.5\n\n# end\n");
  write_file(dir / "flight.yaml",
             "camera: {width_px: 640, height_px: 480, fx_px: 500, fy_px: 500, cx_px: 319.5, cy_px: 239.5}\n"
             "initial_fix: {lat_deg: 46.5, lon_deg: 10.25, alt_m: 1500}\n");
  const dataset::Dataset d = dataset::load_dataset(dir);
  ASSERT_EQ(d.frames.size(), 1u);
  EXPECT_EQ(d.frames[0].image, "b.png");
  EXPECT_EQ(d.frames[0].t_s, 0.5);
  EXPECT_FALSE(d.frames[0].alt_m);
  EXPECT_TRUE(d.imu.empty());
  EXPECT_EQ(d.flight.name, dir.filename().string());
  EXPECT_TRUE(d.flight.camera.q_cam_to_body.isApprox(geo::CameraModel::nadir_mount()));
  EXPECT_EQ(d.flight.initial_fix_sigma_m, 5.0);
  EXPECT_TRUE(d.map_path().empty());
  EXPECT_TRUE(dataset::load_truth(dir).empty());
}

TEST(Dataset, RejectsMalformedCsvAtTheField) {
  auto frames = [](const std::string& text) {
    const fs::path dir = dataset_with("frames.csv", text);
    return [dir] { dataset::load_dataset(dir); };
  };
  expect_error(frames("t_s,image\n0.0,a.png\nabc,b.png\n"), "frames.csv", 3, 1, "'abc' is not a number");
  expect_error(frames("t_s,image,alt_m\n0.0,a.png, 12.5m\n"), "frames.csv", 2, 12, "alt_m '12.5m' is not a number");
  expect_error(frames("t_s,alt_m\n0.0,1\n"), "frames.csv", 1, 0, "missing required column 'image'");
  expect_error(frames("t_s,image\n# comment\n1.0,a.png\n\n0.5,b.png\n"), "frames.csv", 5, 1, "does not increase");
  expect_error(frames("t_s,image\n0.0,a.png\n0.0,b.png\n"), "frames.csv", 3, 1, "does not increase");
  expect_error(frames("t_s,image\n0.0,a.png,5\n"), "frames.csv", 2, 0, "3 fields but the header has 2");
  expect_error(frames("t_s,image,roll_deg\n0.0,a.png,1\n"), "frames.csv", 1, 0, "given together");
  expect_error(frames("t_s,image,roll_deg,pitch_deg,yaw_deg\n0.0,a.png,1,,3\n"), "frames.csv", 2, 13, "all filled");
  expect_error(frames("t_s,image\n0.0,\n"), "frames.csv", 2, 5, "image is empty");
  expect_error(frames("# only a comment\n"), "frames.csv", 0, 0, "header row");
  expect_error(frames("t_s,image\n"), "frames.csv", 0, 0, "no frames");

  auto imu = [](const std::string& text) {
    const fs::path dir = dataset_with("imu.csv", text);
    return [dir] { dataset::load_dataset(dir); };
  };
  expect_error(imu("t_s,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,nan\n"), "imu.csv", 2, 13, "not a finite number");
  expect_error(imu("t_s,gx,gy,gz,ax,ay,az\n0,0,0,inf,0,0,0\n"), "imu.csv", 2, 7, "not a finite number");
  expect_error(imu("t_s,gx,gy,ax,ay,az\n0,0,0,0,0,0\n"), "imu.csv", 1, 0, "'gz'");
  expect_error(imu("t_s,gx,gy,gz,ax,ay,az\n0.01,0,0,0,0,0,0\n0.005,0,0,0,0,0,0\n"), "imu.csv", 3, 1,
               "does not increase");

  auto truth = [](const std::string& text) {
    const fs::path dir = dataset_with("truth.csv", text);
    return [dir] { dataset::load_truth(dir); };
  };
  expect_error(truth("t_s,lat_deg,lon_deg,alt_m\n0,91,10,500\n"), "truth.csv", 2, 3, "outside [-90, 90]");
  expect_error(truth("t_s,lat_deg,lon_deg,alt_m\n0,45,-180.5,500\n"), "truth.csv", 2, 6, "outside [-180, 180]");
  expect_error(truth("t_s,lat_deg,lon_deg\n0,45,10\n"), "truth.csv", 1, 0, "'alt_m'");
}

TEST(Dataset, RejectsMalformedYamlAtTheKey) {
  auto flight = [](const std::string& text) {
    const fs::path dir = dataset_with("flight.yaml", text);
    return [dir] { dataset::load_dataset(dir); };
  };
  const std::string fix = "initial_fix: {lat_deg: 46.5, lon_deg: 10.25, alt_m: 1500}\n";
  expect_error(flight("name: x\ncamera:\n  width_px: 640\n  height_px: 480\n  fx_px: abc\n  fy_px: 500\n"
                      "  cx_px: 1\n  cy_px: 1\n" +
                      fix),
               "flight.yaml", 5, 10, "camera.fx_px must be a positive number");
  expect_error(
      flight("camera:\n  width_px: 640\n  height_px: 480\n  fx_px: -5\n  fy_px: 500\n  cx_px: 1\n  cy_px: 1\n" + fix),
      "flight.yaml", 4, 10, "camera.fx_px must be a positive number");
  expect_error(flight("camera:\n  width_px: 640\n  height_px: 480\n  fy_px: 500\n  cx_px: 1\n  cy_px: 1\n" + fix),
               "flight.yaml", 2, 3, "missing required key 'camera.fx_px'");
  expect_error(flight("camera: {width_px: 640.5, height_px: 480, fx_px: 5, fy_px: 5, cx_px: 1, cy_px: 1}\n" + fix),
               "flight.yaml", 1, 20, "camera.width_px must be a positive integer");
  expect_error(flight("camera: {width_px: 640, height_px: 480, fx_px: 5, fy_px: 5, cx_px: 1, cy_px: 1}\n"),
               "flight.yaml", 1, 1, "missing required key 'initial_fix'");
  expect_error(flight("camera: {width_px: 640, height_px: 480, fx_px: 5, fy_px: 5, cx_px: 1, cy_px: 1}\n"
                      "initial_fix: {lat_deg: 91, lon_deg: 10.25, alt_m: 1500}\n"),
               "flight.yaml", 2, 24, "initial_fix.lat_deg must be within [-90, 90]");
  expect_error(flight("camera: {width_px: 640, height_px: 480, fx_px: 5, fy_px: 5, cx_px: 1, cy_px: 1,"
                      " distortion: [1, 2]}\n" +
                      fix),
               "flight.yaml", 1, 93, "list of 5 numbers");
  expect_error(flight("camera: {width_px: 640, height_px: 480, fx_px: 5, fy_px: 5, cx_px: 1, cy_px: 1}\n" + fix +
                      "frame_rate: 3\n"),
               "flight.yaml", 3, 1, "unknown key 'frame_rate'");
  expect_error(flight("camera: [1, 2\n"), "flight.yaml", 2, 1, "not valid YAML");
  expect_error(flight(""), "flight.yaml", 0, 0, "must be a mapping");
}

TEST(Dataset, MissingFolderOrFilesAreNamed) {
  const fs::path dir = temp_dir();
  expect_error([&] { dataset::load_dataset(dir / "nope"); }, "nope", 0, 0, "folder not found");
  expect_error([&] { dataset::load_dataset(dir); }, "flight.yaml", 0, 0, "flight.yaml not found");
  dataset::write_flight_yaml(dir / "flight.yaml", sample_flight());
  expect_error([&] { dataset::load_dataset(dir); }, "frames.csv", 0, 0, "frames.csv not found");
  EXPECT_FALSE(dataset::is_geotagged_jpeg_folder(dir));
}

TEST(Dataset, LoadImageNamesAMissingOrCorruptImage) {
  const fs::path dir = dataset_with("frames.csv", "t_s,image\n0,good.png\n1,corrupt.jpg\n2,missing.png\n");
  cv::imwrite((dir / "good.png").string(), cv::Mat(4, 6, CV_8UC3, cv::Scalar(1, 2, 3)));
  write_file(dir / "corrupt.jpg", "\xFF\xD8 this is not really a JPEG");
  const dataset::Dataset d = dataset::load_dataset(dir);
  EXPECT_EQ(d.load_image(d.frames[0]).size(), cv::Size(6, 4));
  expect_error([&] { d.load_image(d.frames[1]); }, "corrupt.jpg", 0, 0, "cannot decode image");
  expect_error([&] { d.load_image(d.frames[2]); }, "missing.png", 0, 0, "not found");
}

TEST(GeotaggedFolder, ReadsCaliterraSurveyPhotos) {
  const fs::path images = kCaliterra / "images";
  if (!fs::exists(images)) GTEST_SKIP() << "shared data not present: " << images;
  ASSERT_TRUE(dataset::is_geotagged_jpeg_folder(images));
  const dataset::Dataset d = dataset::load_dataset(images);
  ASSERT_EQ(d.frames.size(), 75u);
  EXPECT_EQ(d.flight.name, "caliterra_rgb_sequence");
  EXPECT_TRUE(d.flight.map.empty());
  // Photos were downscaled 4000x3000 -> 2000x1500: intrinsics follow the decoded size.
  EXPECT_EQ(d.flight.camera.width_px, 2000);
  EXPECT_EQ(d.flight.camera.height_px, 1500);
  const double sensor_width_mm = 4000 / 16393.443 * 25.4;  // EXIF FocalPlaneXResolution, inch
  EXPECT_NEAR(d.flight.camera.fx_px, 4.5 / sensor_width_mm * 2000, 0.5);
  EXPECT_EQ(d.load_image(d.frames[0]).cols, d.flight.camera.width_px);

  dataset::csv::Reader exif(kCaliterra / "gps_from_exif.csv");
  const int name = exif.required_column("FileName"), lat = exif.required_column("GPSLatitude"),
            lon = exif.required_column("GPSLongitude"), alt = exif.required_column("GPSAltitude");
  ASSERT_TRUE(exif.next_row());
  EXPECT_EQ(d.frames[0].image, exif.text(name));
  EXPECT_NEAR(d.flight.initial_fix.lat_deg, exif.number(lat), 1e-6);
  EXPECT_NEAR(d.flight.initial_fix.lon_deg, exif.number(lon), 1e-6);
  EXPECT_NEAR(d.flight.initial_fix.alt_m, exif.number(alt), 1e-6);

  int two_second_steps = 0;
  for (size_t i = 1; i < d.frames.size(); ++i) {
    EXPECT_GT(d.frames[i].t_s, d.frames[i - 1].t_s);
    two_second_steps += std::abs(d.frames[i].t_s - d.frames[i - 1].t_s - 2.0) < 0.01;
  }
  EXPECT_EQ(d.frames[0].t_s, 0.0);
  EXPECT_GE(two_second_steps, 65);

  const auto truth = dataset::load_truth(images);
  ASSERT_EQ(truth.size(), d.frames.size());
  EXPECT_NEAR(truth[0].position.lat_deg, exif.number(lat), 1e-6);
  for (size_t i = 0; i < truth.size(); ++i) EXPECT_EQ(truth[i].t_s, d.frames[i].t_s);
}

TEST(GeotaggedFolder, SkipsPhotosWithoutGpsAndSaysSo) {
  const fs::path images = kCaliterra / "images";
  if (!fs::exists(images)) GTEST_SKIP() << "shared data not present: " << images;
  const fs::path dir = temp_dir();
  fs::copy_file(images / "IMG_9354.jpg", dir / "IMG_9354.jpg");
  fs::copy_file(images / "IMG_9355.jpg", dir / "IMG_9355.jpg");
  cv::imwrite((dir / "no_gps.jpg").string(), cv::Mat(1500, 2000, CV_8UC3, cv::Scalar::all(128)));
  const dataset::Dataset d = dataset::load_dataset(dir);
  EXPECT_EQ(d.frames.size(), 2u);
  EXPECT_NE(d.flight.notes.find("1 photo(s) skipped: no EXIF GPS"), std::string::npos) << d.flight.notes;
  EXPECT_NEAR(d.frames[1].t_s, 2.0, 1e-9);
}

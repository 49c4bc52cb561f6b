// Camera input for the live service: the YAML config (OpenCV's calibration layout), the bounded
// queue, the capture thread's drops and re-opening, and the real sources: a replay dataset played
// at its recorded times, a GStreamer pipeline (videotestsrc), a V4L2 device that is not there, and
// frames rendered from a simulator's pose.
#include <gtest/gtest.h>

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

#include "camera/capture.hpp"
#include "camera/frame_source.hpp"
#include "fc/clock.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace orthonav;
using namespace orthonav::camera;

namespace {

double mono() { return fc::to_t_s(std::chrono::steady_clock::now()); }

fs::path temp_dir(const std::string& tag) {
  const fs::path d = fs::temp_directory_path() / ("orthonav_camera_" + tag + "_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

// Frames scripted by the test: each read returns the next one (or ends the stream).
class ScriptedSource final : public FrameSource {
 public:
  explicit ScriptedSource(std::vector<CapturedFrame> frames) : frames_(std::move(frames)) {}
  std::string describe() const override { return "scripted"; }
  std::string open() override {
    ++opens;
    return fail_opens-- > 0 ? "not there yet" : "";
  }
  void close() override {}
  ReadResult read(CapturedFrame& out, int) override {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    if (next_ >= frames_.size()) return {ReadStatus::kEnd, "end of script"};
    out = frames_[next_++];
    return {};
  }
  std::atomic<int> opens{0};
  std::atomic<int> fail_opens{0};

 private:
  std::vector<CapturedFrame> frames_;
  std::size_t next_ = 0;
};

cv::Mat textured(int w, int h, int seed) {
  cv::Mat m(h, w, CV_8UC3);
  cv::randu(m, cv::Scalar::all(20 + seed % 10), cv::Scalar::all(230));
  return m;
}

}  // namespace

TEST(CameraConfig, ReadsOpenCvCalibrationFilesAndRefusesBadOnes) {
  const fs::path d = temp_dir("config");
  {
    // Written the way OpenCV's calibration sample writes it (FileStorage, opencv-matrix).
    cv::FileStorage fs((d / "cam.yaml").string(), cv::FileStorage::WRITE);
    fs << "image_width" << 1280 << "image_height" << 720;
    fs << "camera_matrix" << (cv::Mat_<double>(3, 3) << 1000, 0, 640.5, 0, 1001, 360.2, 0, 0, 1);
    fs << "distortion_coefficients" << (cv::Mat_<double>(1, 5) << -0.1, 0.02, 0.001, -0.002, 0.0);
    fs << "camera_to_body_rpy_deg" << std::vector<double>{0.0, 1.5, 0.0};
    fs << "latency_s" << 0.045 << "rate_hz" << 3.0;
  }
  const CameraConfig c = load_camera_config((d / "cam.yaml").string());
  EXPECT_EQ(c.model.width_px, 1280);
  EXPECT_EQ(c.model.height_px, 720);
  EXPECT_DOUBLE_EQ(c.model.fx_px, 1000);
  EXPECT_DOUBLE_EQ(c.model.fy_px, 1001);
  EXPECT_DOUBLE_EQ(c.model.cx_px, 640.5);
  EXPECT_DOUBLE_EQ(c.model.cy_px, 360.2);
  EXPECT_DOUBLE_EQ(c.model.distortion[0], -0.1);
  EXPECT_DOUBLE_EQ(c.model.distortion[3], -0.002);
  EXPECT_DOUBLE_EQ(c.latency_s, 0.045);
  // 1.5 deg of pitch misalignment on top of the nadir mount.
  const double angle = c.model.q_cam_to_body.angularDistance(geo::CameraModel::nadir_mount());
  EXPECT_NEAR(angle * 180.0 / 3.141592653589793, 1.5, 1e-9);

  std::ofstream(d / "bad.yaml") << "%YAML:1.0\nimage_width: 1280\nimage_height: 720\ncamera_matrix: [1, 2, 3]\n";
  try {
    load_camera_config((d / "bad.yaml").string());
    FAIL() << "a 3-element camera_matrix was accepted";
  } catch (const CameraConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("camera_matrix must be 3x3"), std::string::npos) << e.what();
  }
  EXPECT_THROW(load_camera_config((d / "missing.yaml").string()), CameraConfigError);
  std::ofstream(d / "garbage.yaml") << "{{{{ not yaml";
  EXPECT_THROW(load_camera_config((d / "garbage.yaml").string()), CameraConfigError);
  fs::remove_all(d);
}

TEST(CameraSources, UnknownFormsAreRefusedWithTheAcceptedOnes) {
  SourceOptions o;
  o.clock = mono;
  try {
    make_frame_source("usb:0", o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("v4l2:/dev/videoN"), std::string::npos);
  }
  EXPECT_THROW(make_frame_source("gst:videotestsrc ! fakesink", o), std::invalid_argument);  // no appsink
  EXPECT_THROW(make_frame_source("v4l2:video0", o), std::invalid_argument);
  EXPECT_THROW(make_frame_source("render:x.tif,season=abc", o), std::invalid_argument);
}

TEST(FrameQueue, HoldsTwoAndDropsTheOldest) {
  FrameQueue q(2);
  for (int i = 0; i < 5; ++i) q.push({static_cast<double>(i), cv::Mat(), static_cast<std::uint64_t>(i)});
  EXPECT_EQ(q.size(), 2u);
  EXPECT_EQ(q.dropped(), 3u);
  EXPECT_EQ(q.pop(0.1)->seq, 3u);
  EXPECT_EQ(q.pop(0.1)->seq, 4u);
  EXPECT_FALSE(q.pop(0.01));
}

TEST(CaptureThread, DropsWrongSizeBlackOutOfOrderAndTooFastFramesAndReopensAfterTheEnd) {
  CameraConfig cfg;
  cfg.model.width_px = 320;
  cfg.model.height_px = 240;
  cfg.rate_hz = 3.0;
  std::vector<CapturedFrame> script;
  script.push_back({10.0, textured(320, 240, 1), 1});                        // kept
  script.push_back({10.1, textured(320, 240, 2), 2});                        // too soon after (3 Hz): decimated
  script.push_back({10.4, textured(640, 480, 3), 3});                        // wrong size
  script.push_back({10.5, cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(0)), 4});  // black
  script.push_back({9.0, textured(320, 240, 5), 5});                         // out of time order
  script.push_back({10.7, textured(320, 240, 6), 6});                        // kept
  script.push_back({11.1, cv::Mat(240, 320, CV_32FC3, cv::Scalar::all(0.5)), 7});  // not 8-bit
  auto src = std::make_unique<ScriptedSource>(script);
  ScriptedSource* raw = src.get();
  raw->fail_opens = 1;  // the device is not there at first
  FrameQueue q(8);
  CaptureThread cap(std::move(src), cfg, mono, q);
  cap.start();
  std::vector<std::uint64_t> got;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (std::chrono::steady_clock::now() < until && (got.size() < 2 || raw->opens < 3)) {
    if (auto f = q.pop(0.05)) got.push_back(f->seq);
  }
  cap.stop();
  ASSERT_EQ(got, (std::vector<std::uint64_t>{1, 6}));
  const CaptureStats s = cap.stats();
  EXPECT_EQ(s.frames, 2u);
  EXPECT_EQ(s.decimated, 1u);
  EXPECT_EQ(s.dropped_size, 2u);
  EXPECT_EQ(s.dropped_dark, 1u);
  EXPECT_EQ(s.dropped_order, 1u);
  EXPECT_GE(s.open_failures, 1u);
  EXPECT_GE(s.ends, 1u);   // the script ended...
  EXPECT_GE(raw->opens, 3);  // ...and the source was opened again (after one failure and one end)
}

TEST(CameraSources, DatasetPlaysAtRecordedTimesThenEnds) {
  const fs::path d = temp_dir("dataset");
  sim::SimConfig sc;
  sc.map_path = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  sc.route_file = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";
  sc.duration_s = 3.0;
  sc.image_width_px = 320;
  sc.image_height_px = 240;
  sc.season_strength = 0.0;
  sc.out_dir = d;
  const auto summary = sim::simulate(sc);
  ASSERT_EQ(summary.frames, 9);
  SourceOptions o;
  o.clock = mono;
  auto src = make_frame_source("dataset:" + d.string(), o);
  ASSERT_EQ(src->open(), "");
  const double t_open = mono();
  std::vector<double> t;
  for (int guard = 0; guard < 200; ++guard) {
    CapturedFrame f;
    const auto r = src->read(f, 100);
    if (r.status == ReadStatus::kTimeout) continue;
    if (r.status == ReadStatus::kEnd) break;
    ASSERT_EQ(r.status, ReadStatus::kFrame) << r.error;
    EXPECT_EQ(f.image.cols, 320);
    EXPECT_LE(f.t_s, mono() + 1e-6);  // never delivered before its exposure
    t.push_back(f.t_s);
  }
  ASSERT_EQ(t.size(), 9u);
  for (std::size_t i = 1; i < t.size(); ++i) EXPECT_NEAR(t[i] - t[i - 1], 1.0 / 3.0, 1e-6);  // recorded spacing
  EXPECT_NEAR(t.front(), t_open, 0.05);
  EXPECT_GE(mono() - t_open, 8.0 / 3.0 - 0.05);  // played in real time, not as fast as it decodes
  fs::remove_all(d);
}

TEST(CameraSources, GstreamerTestSourceRateStampsAndEndOfStream) {
  SourceOptions o;
  o.clock = mono;
  o.config.latency_s = 0.02;
  auto src = make_frame_source(
      "gst:videotestsrc num-buffers=15 pattern=ball ! video/x-raw,width=320,height=240,framerate=10/1 ! videoconvert ! "
      "video/x-raw,format=BGR ! appsink",
      o);
  const std::string err = src->open();
  if (!err.empty()) GTEST_SKIP() << "GStreamer back-end or plugins missing: " << err;
  std::vector<double> t;
  ReadResult r;
  for (int guard = 0; guard < 100; ++guard) {
    CapturedFrame f;
    r = src->read(f, 500);
    if (r.status != ReadStatus::kFrame) break;
    EXPECT_EQ(f.image.size(), cv::Size(320, 240));
    EXPECT_LE(f.t_s, mono() - 0.02 + 1e-3);  // arrival minus the configured latency
    t.push_back(f.t_s);
  }
  EXPECT_EQ(r.status, ReadStatus::kEnd);
  ASSERT_EQ(t.size(), 15u);
  const double rate = static_cast<double>(t.size() - 1) / (t.back() - t.front());
  EXPECT_NEAR(rate, 10.0, 1.5);
  for (std::size_t i = 1; i < t.size(); ++i) EXPECT_GT(t[i], t[i - 1]);
}

TEST(CameraSources, MissingV4l2DeviceIsRetriedNotFatal) {
  CameraConfig cfg;
  SourceOptions o;
  o.clock = mono;
  FrameQueue q;
  CaptureThread cap(make_frame_source("v4l2:/dev/video_orthonav_missing:640x480@30", o), cfg, mono, q);
  cap.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  cap.stop();
  const CaptureStats s = cap.stats();
  EXPECT_FALSE(s.open);
  EXPECT_GE(s.open_failures, 2u);  // tried again with back-off
  EXPECT_EQ(s.frames, 0u);
}

TEST(CameraSources, RenderedFromTheSimulatorPoseOnlyWhileThePoseIsFresh) {
  SourceOptions o;
  o.clock = mono;
  o.config.rate_hz = 10.0;
  o.ground_elevation_m = 1650.0;
  std::atomic<double> pose_t{mono()}, roll_rate_radps{0.0};
  o.pose = [&]() -> std::optional<SimPose> {
    SimPose p;
    p.t_s = pose_t.load();
    p.has_body_rate = true;
    p.body_rate_radps = {roll_rate_radps.load(), 0.0, 0.0};
    p.lat_deg = 46.7963;
    p.lon_deg = 10.2497;
    p.alt_msl_m = 2050.0;
    p.has_alt = true;
    p.yaw_rad = 0.3;
    return p;
  };
  auto src = make_frame_source(std::string("render:") + ORTHONAV_SOURCE_DIR + "/data/swissimage_ftan/ftan_0p41m.tif", o);
  ASSERT_EQ(src->open(), "");
  CapturedFrame f;
  ReadResult r;
  for (int i = 0; i < 20; ++i) {
    pose_t.store(mono());  // a simulator streaming its pose
    if ((r = src->read(f, 200)).status != ReadStatus::kTimeout) break;
  }
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  EXPECT_EQ(f.image.size(), cv::Size(960, 720));
  cv::Scalar mean, sd;
  cv::meanStdDev(f.image, mean, sd);
  EXPECT_GT(sd[0], 10.0);  // ground texture, not a blank frame
  EXPECT_NEAR(f.t_s, mono(), 0.5);
  pose_t.store(mono() - 5.0);  // the simulator went quiet: no pose, no frame
  for (int i = 0; i < 3; ++i) EXPECT_EQ(src->read(f, 200).status, ReadStatus::kTimeout);

  // The world unlike the map: the same pose seen in a world where the map is misregistered by a 30 m
  // offset shows the ground shifted by 30 m (62 px at 400 m above ground); geometric change alters it.
  auto frame_of = [&](const std::string& options) {
    auto s = make_frame_source(std::string("render:") + ORTHONAV_SOURCE_DIR + "/data/swissimage_ftan/ftan_0p41m.tif" + options, o);
    EXPECT_EQ(s->open(), "");
    CapturedFrame out;
    for (int i = 0; i < 20; ++i) {
      pose_t.store(mono());
      if (s->read(out, 200).status == ReadStatus::kFrame) break;
    }
    cv::Mat grey;
    cv::cvtColor(out.image, grey, cv::COLOR_BGR2GRAY);
    grey.convertTo(grey, CV_32F);
    return grey;
  };
  const cv::Mat plain = frame_of(""), offset = frame_of(",offset=30,seed=3"), changed = frame_of(",change=3,seed=3");
  ASSERT_FALSE(plain.empty() || offset.empty() || changed.empty());
  const cv::Point2d shift = cv::phaseCorrelate(plain, offset);
  const double gsd_m = 400.0 / o.config.model.fx_px;
  std::printf("[camera] render offset=30: image shift %.1f px = %.1f m; change=3: mean |diff| %.1f grey levels\n",
              std::hypot(shift.x, shift.y), std::hypot(shift.x, shift.y) * gsd_m, cv::mean(cv::abs(changed - plain))[0]);
  EXPECT_NEAR(std::hypot(shift.x, shift.y) * gsd_m, 30.0, 2.0);
  EXPECT_GT(cv::mean(cv::abs(changed - plain))[0], cv::mean(cv::abs(frame_of("") - plain))[0] + 1.0);
  EXPECT_THROW(make_frame_source("render:x.tif,change=5", o), std::invalid_argument);
  EXPECT_THROW(make_frame_source("render:x.tif,misreg=-1", o), std::invalid_argument);
  // The camera mounted 2 deg off the IMU looks 400 tan 2 deg = 14.0 m away from where it did: the
  // centre of the mounted frame is found that far off in the plain one (nose up: ahead; rolled: aside).
  auto seen_shift_m = [&](const std::string& mount) {
    const cv::Mat mounted = frame_of(mount);
    const cv::Rect centre(plain.cols / 2 - 200, plain.rows / 2 - 150, 400, 300);
    cv::Mat score;
    cv::matchTemplate(plain, mounted(centre), score, cv::TM_CCOEFF_NORMED);
    cv::Point best;
    cv::minMaxLoc(score, nullptr, nullptr, nullptr, &best);
    return std::hypot(best.x - centre.x, best.y - centre.y) * gsd_m;
  };
  const double pitched = seen_shift_m(",mount=0/2/0"), rolled = seen_shift_m(",mount=2/0/0");
  std::printf("[camera] render mount=0/2/0: the centre seen %.1f m away; mount=2/0/0: %.1f m\n", pitched, rolled);
  EXPECT_NEAR(pitched, 13.97, 1.5);
  EXPECT_NEAR(rolled, 13.97, 1.5);
  EXPECT_THROW(make_frame_source("render:x.tif,mount=6/0/0", o), std::invalid_argument);
  EXPECT_THROW(make_frame_source("render:x.tif,mount=1/2", o), std::invalid_argument);
  EXPECT_THROW(make_frame_source("render:x.tif,mount=1/2/3/4", o), std::invalid_argument);
  EXPECT_THROW(make_frame_source("render:x.tif,mount=1/a/3", o), std::invalid_argument);
  // A camera exposed 40 ms after its timestamp, rolling at 0.5 rad/s: the pose is carried to the
  // exposure, 0.02 rad further, and the centre is seen 400 tan 0.02 = 8.0 m aside; stamped at its
  // exposure (no offset) the same rate moves it by the pose's age only (well under a metre here).
  roll_rate_radps.store(0.5);
  const double delayed = seen_shift_m(",time_offset=40"), on_time = seen_shift_m("");
  roll_rate_radps.store(0.0);
  std::printf("[camera] render time_offset=40 at 0.5 rad/s roll: the centre seen %.1f m away (no offset: %.1f m)\n",
              delayed, on_time);
  EXPECT_NEAR(delayed, 8.0, 1.0);
  EXPECT_LT(on_time, 1.0);
  EXPECT_THROW(make_frame_source("render:x.tif,time_offset=250", o), std::invalid_argument);
  EXPECT_THROW(make_frame_source("render:x.tif,time_offset=4x", o), std::invalid_argument);
}

// A camera that stays open but delivers nothing (a stalled driver) is closed and opened again.
TEST(CaptureThread, SilentCameraIsReopened) {
  class Silent final : public FrameSource {
   public:
    std::string describe() const override { return "silent"; }
    std::string open() override {
      ++opens;
      return {};
    }
    void close() override {}
    ReadResult read(CapturedFrame&, int timeout_ms) override {
      std::this_thread::sleep_for(std::chrono::milliseconds(timeout_ms));
      return {ReadStatus::kTimeout, {}};
    }
    std::atomic<int> opens{0};
  };
  auto src = std::make_unique<Silent>();
  Silent* raw = src.get();
  FrameQueue q;
  CaptureThread cap(std::move(src), CameraConfig{}, mono, q);
  cap.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(6000));
  cap.stop();
  EXPECT_GE(cap.stats().stalls, 1u);
  EXPECT_GE(raw->opens.load(), 2);
  EXPECT_EQ(cap.stats().frames, 0u);
}

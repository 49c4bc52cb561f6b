// Where camera frames come from, behind one interface: a V4L2 device or a GStreamer pipeline
// (OpenCV videoio), a replay dataset played at its recorded times, or a nadir view rendered from a
// simulator's true pose. Every frame carries its exposure time on our monotonic clock.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "camera/camera_config.hpp"

namespace orthonav::camera {

struct CapturedFrame {
  double t_s = 0.0;   // exposure time (mid-exposure) on our monotonic clock
  cv::Mat image;      // BGR or grey, as the camera delivers it
  std::uint64_t seq = 0;
};

enum class ReadStatus { kFrame, kTimeout, kEnd, kError };
struct ReadResult {
  ReadStatus status = ReadStatus::kFrame;
  std::string error;
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual std::string describe() const = 0;
  // "" on success, else what to fix. Safe to call again after close().
  virtual std::string open() = 0;
  virtual void close() = 0;
  // The next frame, waiting up to timeout_ms (a V4L2/GStreamer read may wait for the driver).
  virtual ReadResult read(CapturedFrame& out, int timeout_ms) = 0;
  // CPU seconds the source itself spent making frames (a rendered camera; 0 for real cameras), so
  // benchmarks can tell the simulator's camera from the pipeline. Thread-safe.
  virtual double cpu_s() const { return 0.0; }
};

// A simulator's true pose (SITL SIM_STATE / SIMSTATE) as the render source needs it.
struct SimPose {
  double t_s = 0.0;  // arrival on our clock
  double lat_deg = 0.0, lon_deg = 0.0, alt_msl_m = 0.0;
  bool has_alt = false;
  double roll_rad = 0.0, pitch_rad = 0.0, yaw_rad = 0.0;
  bool has_velocity = false;
  std::array<double, 3> v_ned_mps{};
  bool has_body_rate = false;
  std::array<double, 3> body_rate_radps{};  // body axes
  bool in_cloud = false;  // the simulator says the camera sees cloud
};

struct SourceOptions {
  CameraConfig config = default_camera_config();
  std::function<double()> clock;                  // our monotonic clock, t_s (required)
  std::function<std::optional<SimPose>()> pose;   // render: the latest true pose (required there)
  double ground_elevation_m = 0.0;                // render: the flat world's height (MSL)
};

// SRC forms:
//   v4l2:/dev/videoN[:WxH[@FPS]]     a V4L2 camera (OpenCV's V4L2 back-end)
//   gst:PIPELINE                     a GStreamer pipeline ending in appsink (Jetson: nvarguscamerasrc ...)
//   dataset:DIR                      a replay dataset's frames at their recorded times, then end of stream
//   render:IMAGERY[,season=S][,change=C][,misreg=M][,offset=O][,mount=R/P/Y][,time_offset=MS][,seed=N]  nadir
//     frames rendered from the pose the simulator reports (mount: the camera off the IMU by roll/pitch/yaw,
//     deg; time_offset: each frame exposed MS ms after its timestamp, a camera delay nobody configured)
// Throws std::invalid_argument naming the accepted forms when SRC is none of them.
std::unique_ptr<FrameSource> make_frame_source(const std::string& spec, const SourceOptions& options);

}  // namespace orthonav::camera

// V4L2 and GStreamer through OpenCV's videoio (Debian's build has both back-ends).
#include <cmath>
#include <regex>
#include <stdexcept>

#include <opencv2/videoio.hpp>

#include "camera/sources.hpp"

namespace orthonav::camera {

namespace {

class VideoSource final : public FrameSource {
 public:
  VideoSource(std::string what, std::string target, int api, int w, int h, double fps, const SourceOptions& o)
      : what_(std::move(what)), target_(std::move(target)), api_(api), w_(w), h_(h), fps_(fps), o_(o) {}
  std::string describe() const override { return what_; }
  std::string open() override {
    close();
    try {
      if (!cap_.open(target_, api_)) return "cannot open " + what_ + " (device missing, busy, or pipeline invalid)";
      if (w_ > 0) {
        cap_.set(cv::CAP_PROP_FRAME_WIDTH, w_);
        cap_.set(cv::CAP_PROP_FRAME_HEIGHT, h_);
      }
      if (fps_ > 0) cap_.set(cv::CAP_PROP_FPS, fps_);
    } catch (const cv::Exception& e) {
      return "cannot open " + what_ + ": " + e.what();
    }
    return {};
  }
  void close() override {
    if (cap_.isOpened()) cap_.release();
  }
  ReadResult read(CapturedFrame& out, int /*timeout_ms: the driver's read waits for the next frame*/) override {
    if (!cap_.isOpened()) return {ReadStatus::kError, "not open"};
    cv::Mat img;
    try {
      if (!cap_.read(img) || img.empty()) return {ReadStatus::kEnd, what_ + " delivered no frame"};
    } catch (const cv::Exception& e) {
      return {ReadStatus::kError, e.what()};
    }
    const double arrival = o_.clock();
    // V4L2 stamps buffers on CLOCK_MONOTONIC, our clock: use it when it is plausible (within a
    // second before arrival); otherwise (GStreamer stream time, no stamp) arrival minus latency.
    double t = arrival - o_.config.latency_s;
    if (api_ == cv::CAP_V4L2) {
      const double stamp_s = cap_.get(cv::CAP_PROP_POS_MSEC) * 1e-3;
      if (std::isfinite(stamp_s) && stamp_s <= arrival && stamp_s > arrival - 1.0) t = stamp_s;
    }
    out.t_s = t + o_.config.time_offset_s;
    out.image = img;
    out.seq = ++seq_;
    return {};
  }

 private:
  std::string what_, target_;
  int api_;
  int w_, h_;
  double fps_;
  SourceOptions o_;
  cv::VideoCapture cap_;
  std::uint64_t seq_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> make_v4l2_source(const std::string& arg, const SourceOptions& o) {
  static const std::regex form(R"(^(/dev/[^:]+)(?::(\d+)x(\d+)(?:@(\d+(?:\.\d+)?))?)?$)");
  std::smatch m;
  if (!std::regex_match(arg, m, form))
    throw std::invalid_argument("camera 'v4l2:" + arg + "': expected v4l2:/dev/videoN[:WxH[@FPS]]");
  const int w = m[2].matched ? std::stoi(m[2]) : 0, h = m[3].matched ? std::stoi(m[3]) : 0;
  const double fps = m[4].matched ? std::stod(m[4]) : 0.0;
  return std::make_unique<VideoSource>("v4l2 " + arg, m[1].str(), cv::CAP_V4L2, w, h, fps, o);
}

std::unique_ptr<FrameSource> make_gst_source(const std::string& pipeline, const SourceOptions& o) {
  if (pipeline.find("appsink") == std::string::npos)
    throw std::invalid_argument("camera 'gst:" + pipeline + "': the GStreamer pipeline must end in appsink");
  return std::make_unique<VideoSource>("gstreamer " + pipeline, pipeline, cv::CAP_GSTREAMER, 0, 0, 0.0, o);
}

}  // namespace orthonav::camera

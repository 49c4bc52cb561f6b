// The capture thread: opens a frame source (re-opening it with back-off when it fails or ends),
// drops what the pipeline cannot use (wrong size, black, out of time order, faster than the
// configured rate) with a count, and hands frames on through a queue of two that drops the oldest:
// a slow pipeline loses frames, it never builds a backlog.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include <nlohmann/json_fwd.hpp>

#include "camera/frame_source.hpp"

namespace orthonav::camera {

class FrameQueue {
 public:
  explicit FrameQueue(std::size_t capacity = 2) : capacity_(capacity) {}
  // Never blocks; returns false when the oldest frame was dropped to make room.
  bool push(CapturedFrame f);
  // The oldest frame, waiting up to timeout_s for one.
  std::optional<CapturedFrame> pop(double timeout_s);
  std::optional<CapturedFrame> try_pop();
  std::size_t size() const;
  std::uint64_t dropped() const { return dropped_.load(); }

 private:
  const std::size_t capacity_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<CapturedFrame> q_;
  std::atomic<std::uint64_t> dropped_{0};
};

struct CaptureStats {
  std::uint64_t frames = 0;          // handed to the queue
  std::uint64_t decimated = 0;       // faster than rate_hz: skipped
  std::uint64_t dropped_size = 0;    // not the configured image size
  std::uint64_t dropped_dark = 0;    // black / no signal
  std::uint64_t dropped_order = 0;   // exposure not after the previous frame's
  std::uint64_t dropped_queue = 0;   // pushed out of the queue by newer frames
  std::uint64_t opens = 0, open_failures = 0, ends = 0, errors = 0;
  std::uint64_t stalls = 0;          // open but no frame for 5 s: re-opened
  bool open = false;
  double last_frame_t_s = -1.0;      // exposure time of the last frame handed on (-1: none)
  double source_cpu_s = 0.0;         // CPU the source spent making frames (a rendered camera)
};

class CaptureThread {
 public:
  CaptureThread(std::unique_ptr<FrameSource> source, CameraConfig config, std::function<double()> clock,
                FrameQueue& queue);
  ~CaptureThread();
  void start();
  void stop();
  CaptureStats stats() const;
  std::string describe() const { return description_; }

 private:
  void run();
  bool usable(const CapturedFrame& f);

  std::unique_ptr<FrameSource> source_;
  CameraConfig config_;
  std::function<double()> clock_;
  FrameQueue& queue_;
  std::string description_;
  std::atomic<bool> running_{false};
  std::thread thread_;
  std::atomic<std::uint64_t> frames_{0}, decimated_{0}, dropped_size_{0}, dropped_dark_{0}, dropped_order_{0},
      opens_{0}, open_failures_{0}, ends_{0}, errors_{0}, stalls_{0};
  static constexpr double kStallReopenS = 5.0;
  double last_frame_or_open_t_s_ = -1.0;  // capture thread only
  std::atomic<bool> open_{false};
  std::atomic<double> last_t_s_{-1.0};
  double last_kept_t_s_ = -1e300;
};

nlohmann::json to_json(const CaptureStats& s);

}  // namespace orthonav::camera

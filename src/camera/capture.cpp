#include "camera/capture.hpp"

#include <chrono>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <spdlog/spdlog.h>

namespace orthonav::camera {

bool FrameQueue::push(CapturedFrame f) {
  bool kept_all = true;
  {
    std::lock_guard lock(mu_);
    if (q_.size() >= capacity_) {
      q_.pop_front();
      dropped_.fetch_add(1);
      kept_all = false;
    }
    q_.push_back(std::move(f));
  }
  cv_.notify_one();
  return kept_all;
}

std::optional<CapturedFrame> FrameQueue::pop(double timeout_s) {
  std::unique_lock lock(mu_);
  if (!cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [this] { return !q_.empty(); })) return std::nullopt;
  CapturedFrame f = std::move(q_.front());
  q_.pop_front();
  return f;
}

std::optional<CapturedFrame> FrameQueue::try_pop() {
  std::lock_guard lock(mu_);
  if (q_.empty()) return std::nullopt;
  CapturedFrame f = std::move(q_.front());
  q_.pop_front();
  return f;
}

std::size_t FrameQueue::size() const {
  std::lock_guard lock(mu_);
  return q_.size();
}

CaptureThread::CaptureThread(std::unique_ptr<FrameSource> source, CameraConfig config, std::function<double()> clock,
                             FrameQueue& queue)
    : source_(std::move(source)), config_(std::move(config)), clock_(std::move(clock)), queue_(queue),
      description_(source_->describe()) {}

CaptureThread::~CaptureThread() { stop(); }

void CaptureThread::start() {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this] { run(); });
}

void CaptureThread::stop() {
  running_.store(false);
  if (thread_.joinable()) thread_.join();
}

bool CaptureThread::usable(const CapturedFrame& f) {
  if (f.image.empty() || f.image.cols != config_.model.width_px || f.image.rows != config_.model.height_px ||
      f.image.depth() != CV_8U || (f.image.channels() != 1 && f.image.channels() != 3)) {
    if (dropped_size_.fetch_add(1) == 0)
      spdlog::warn("camera: {}: frame of {}x{} (type {}) dropped: the camera config says {}x{} 8-bit", description_,
                   f.image.cols, f.image.rows, f.image.type(), config_.model.width_px, config_.model.height_px);
    return false;
  }
  if (!(f.t_s > last_kept_t_s_)) {
    dropped_order_.fetch_add(1);
    return false;
  }
  // Rate: keep frames at most rate_hz apart (10 % slack for jitter).
  if (f.t_s - last_kept_t_s_ < 0.9 / config_.rate_hz) {
    decimated_.fetch_add(1);
    return false;
  }
  // Black or no signal: nothing to track, and VO would call it lost anyway.
  cv::Scalar mean, stddev;
  cv::meanStdDev(f.image, mean, stddev);
  if (mean[0] < 3.0 && stddev[0] < 2.0) {
    dropped_dark_.fetch_add(1);
    return false;
  }
  return true;
}

void CaptureThread::run() {
  auto backoff = std::chrono::milliseconds(250);
  const auto backoff_max = std::chrono::milliseconds(4000);
  auto sleep_while_running = [this](std::chrono::milliseconds d) {
    const auto until = std::chrono::steady_clock::now() + d;
    while (running_.load() && std::chrono::steady_clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
  };
  while (running_.load()) {
    if (!open_.load()) {
      const std::string err = source_->open();
      if (!err.empty()) {
        if (open_failures_.fetch_add(1) == 0 || backoff == backoff_max)
          spdlog::warn("camera: {}: {} (retrying)", description_, err);
        sleep_while_running(backoff);
        backoff = std::min(backoff * 2, backoff_max);
        continue;
      }
      opens_.fetch_add(1);
      open_.store(true);
      last_frame_or_open_t_s_ = clock_();
      spdlog::info("camera: {} open", description_);
    }
    CapturedFrame f;
    const ReadResult r = source_->read(f, 100);
    if (r.status == ReadStatus::kTimeout) {
      // Open but silent (a stalled driver, an unplugged USB camera that did not report it): re-open.
      const double now = clock_();
      if (last_frame_or_open_t_s_ < 0) last_frame_or_open_t_s_ = now;
      if (now - last_frame_or_open_t_s_ > kStallReopenS) {
        stalls_.fetch_add(1);
        spdlog::warn("camera: {}: no frame for {:.0f} s; re-opening", description_, kStallReopenS);
        source_->close();
        open_.store(false);
        last_frame_or_open_t_s_ = -1.0;
      }
      continue;
    }
    last_frame_or_open_t_s_ = clock_();
    if (r.status != ReadStatus::kFrame) {
      (r.status == ReadStatus::kEnd ? ends_ : errors_).fetch_add(1);
      spdlog::warn("camera: {}: {}; re-opening", description_, r.error);
      source_->close();
      open_.store(false);
      sleep_while_running(backoff);
      backoff = std::min(backoff * 2, backoff_max);
      continue;
    }
    backoff = std::chrono::milliseconds(250);
    if (!usable(f)) continue;
    last_kept_t_s_ = f.t_s;
    last_t_s_.store(f.t_s);
    frames_.fetch_add(1);
    queue_.push(std::move(f));
  }
  source_->close();
  open_.store(false);
}

CaptureStats CaptureThread::stats() const {
  CaptureStats s;
  s.frames = frames_.load();
  s.decimated = decimated_.load();
  s.dropped_size = dropped_size_.load();
  s.dropped_dark = dropped_dark_.load();
  s.dropped_order = dropped_order_.load();
  s.dropped_queue = queue_.dropped();
  s.opens = opens_.load();
  s.open_failures = open_failures_.load();
  s.ends = ends_.load();
  s.errors = errors_.load();
  s.stalls = stalls_.load();
  s.open = open_.load();
  s.last_frame_t_s = last_t_s_.load();
  s.source_cpu_s = source_->cpu_s();
  return s;
}

nlohmann::json to_json(const CaptureStats& s) {
  return {{"frames", s.frames},           {"decimated", s.decimated},         {"dropped_size", s.dropped_size},
          {"dropped_dark", s.dropped_dark}, {"dropped_order", s.dropped_order}, {"dropped_queue", s.dropped_queue},
          {"opens", s.opens},             {"open_failures", s.open_failures}, {"ends", s.ends},
          {"errors", s.errors},           {"stalls", s.stalls},               {"open", s.open},                   {"source_cpu_s", s.source_cpu_s}};
}

}  // namespace orthonav::camera

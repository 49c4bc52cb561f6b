#include "vision/match_worker.hpp"

#include <algorithm>
#include <chrono>

namespace orthonav::vision {

MatchWorker::MatchWorker(SatelliteMatcher& matcher, const maps::MapSource& map, std::size_t capacity)
    : matcher_(matcher), map_(map), capacity_(std::max<std::size_t>(1, capacity)), thread_([this] { run(); }) {}

MatchWorker::~MatchWorker() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
    queue_.clear();
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

bool MatchWorker::submit(MatchJob job) {
  // Own the pixels: the caller's frame buffer is reused for the next capture.
  job.request.image = job.request.image.clone();
  bool kept_all = true;
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++submitted_;
    if (queue_.size() >= capacity_) {
      // The oldest request is the least useful one: its fix would arrive latest relative to its frame.
      // Reported back as a failed match, so whoever waits for its result (re-localization) moves on.
      MatchOutcome gone;
      gone.id = queue_.front().job.id;
      gone.dropped = true;
      gone.fix.t_frame_s = queue_.front().job.request.t_frame_s;
      gone.fix.reason = NoFixReason::kBackendError;
      gone.fix.detail = "dropped: the matcher was busy with newer keyframes";
      done_.push_back(std::move(gone));
      queue_.pop_front();
      ++dropped_;
      kept_all = false;
    }
    queue_.push_back({std::move(job), std::chrono::steady_clock::now()});
  }
  cv_.notify_one();
  return kept_all;
}

std::vector<MatchOutcome> MatchWorker::poll() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<MatchOutcome> out;
  out.swap(done_);
  return out;
}

bool MatchWorker::wait_idle(double timeout_s) {
  std::unique_lock<std::mutex> lock(mu_);
  return idle_cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [this] { return queue_.empty() && !running_; });
}

std::size_t MatchWorker::queued() const {
  std::lock_guard<std::mutex> lock(mu_);
  return queue_.size();
}
bool MatchWorker::busy() const {
  std::lock_guard<std::mutex> lock(mu_);
  return running_ || !queue_.empty();
}
std::uint64_t MatchWorker::submitted() const {
  std::lock_guard<std::mutex> lock(mu_);
  return submitted_;
}
std::uint64_t MatchWorker::dropped() const {
  std::lock_guard<std::mutex> lock(mu_);
  return dropped_;
}
std::uint64_t MatchWorker::completed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return completed_;
}

void MatchWorker::run() {
  for (;;) {
    Pending p;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stop_ || !queue_.empty(); });
      if (stop_) return;
      p = std::move(queue_.front());
      queue_.pop_front();
      running_ = true;
    }
    MatchOutcome out;
    out.id = p.job.id;
    out.queue_wait_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - p.queued_at).count();
    out.fix = matcher_.match(p.job.request, map_);  // backends never throw
    out.fix.t_frame_s = p.job.request.t_frame_s;
    {
      std::lock_guard<std::mutex> lock(mu_);
      running_ = false;
      ++completed_;
      done_.push_back(std::move(out));
      if (queue_.empty()) idle_cv_.notify_all();
    }
  }
}

}  // namespace orthonav::vision

// Runs satellite matches on a thread of its own so that matching never delays VO, the filter or
// GPS_INPUT: submit() never blocks (a bounded queue drops the oldest request), results come back
// through poll() stamped with their frame time, to be fused as delayed measurements.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "maps/map_source.hpp"
#include "vision/satellite_matcher.hpp"

namespace orthonav::vision {

struct MatchJob {
  std::uint64_t id = 0;  // caller's tag (e.g. keyframe id + candidate region), returned with the result
  MatchRequest request;
};

struct MatchOutcome {
  std::uint64_t id = 0;
  SatelliteFix fix;  // fix.t_frame_s = the request's frame time
  double queue_wait_ms = 0.0;
  bool dropped = false;  // never matched: pushed out of the queue by a newer job (fix.ok is false)
};

class MatchWorker {
 public:
  // The matcher and map must outlive the worker; the worker is the matcher's only user.
  MatchWorker(SatelliteMatcher& matcher, const maps::MapSource& map, std::size_t capacity = 3);
  ~MatchWorker();  // finishes the match in progress, drops the queue, joins
  MatchWorker(const MatchWorker&) = delete;
  MatchWorker& operator=(const MatchWorker&) = delete;

  // Never blocks. The image is copied. Returns false when an older queued job was dropped for it.
  bool submit(MatchJob job);
  // Completed results since the last call, oldest first. Never blocks on a running match.
  std::vector<MatchOutcome> poll();
  // For tests and shutdown: wait until the queue is empty and nothing runs (or the timeout passes).
  bool wait_idle(double timeout_s);

  std::size_t queued() const;
  bool busy() const;
  std::uint64_t submitted() const;
  std::uint64_t dropped() const;
  std::uint64_t completed() const;

 private:
  void run();
  SatelliteMatcher& matcher_;
  const maps::MapSource& map_;
  const std::size_t capacity_;
  mutable std::mutex mu_;
  std::condition_variable cv_, idle_cv_;
  struct Pending {
    MatchJob job;
    std::chrono::steady_clock::time_point queued_at;
  };
  std::deque<Pending> queue_;
  std::vector<MatchOutcome> done_;
  bool running_ = false, stop_ = false;
  std::uint64_t submitted_ = 0, dropped_ = 0, completed_ = 0;
  std::thread thread_;
};

}  // namespace orthonav::vision

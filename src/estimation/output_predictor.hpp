// Thread-safe output predictor: the filter publishes a small snapshot after each step, any thread
// (the 10 Hz GPS_INPUT loop) asks for the state extrapolated to its send time. A seqlock over
// atomic words: the filter (single writer) never waits; a reader copies ~600 bytes and retries
// only if a publish overlapped its copy, so it never waits for a filter step or a replay.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>

#include "estimation/eskf_output.hpp"

namespace orthonav::estimation::eskf {

class OutputPredictor {
 public:
  explicit OutputPredictor(OutputConfig config = {}) : config_(config) {}

  // Filter thread only (single writer).
  void publish(const PublishedState& state);

  // Any thread: the estimate at t_s (normally the send time, >= the last filter step).
  GpsOutputSnapshot predict(double t_s) const;
  PublishedState latest() const;
  const OutputConfig& config() const { return config_; }

  static constexpr size_t kWords = 74;  // PublishedState packed as doubles

 private:
  using Packed = std::array<double, kWords>;
  static Packed pack(const PublishedState& s);
  static PublishedState unpack(const Packed& p);

  const OutputConfig config_;
  std::atomic<uint64_t> seq_{0};
  std::array<std::atomic<uint64_t>, kWords> words_{};
};

}  // namespace orthonav::estimation::eskf

// Reads .tlog recordings (Mission Planner / MAVProxy telemetry logs): each record is an 8-byte
// big-endian Unix time in microseconds followed by one MAVLink frame. Streaming and pure; a corrupt
// record is skipped byte by byte until a timestamp + valid frame lines up again.
#pragma once

#include <array>
#include <cstdint>
#include <span>

#include "mavlink/parser.hpp"

namespace orthonav::mavlink {

inline constexpr std::size_t kTlogStampLen = 8;

struct TlogCounters {
  uint64_t bytes_in = 0;
  uint64_t records = 0;
  uint64_t garbage_bytes = 0;  // skipped while resynchronising
  uint64_t bad_crc = 0;
  uint64_t unknown_msgid = 0;
  uint64_t bad_length = 0;
  uint64_t bad_incompat = 0;
};

class TlogReader {
 public:
  // Calls sink(uint64_t t_us, const Frame&) for every good record.
  template <class Sink>
  void push(std::span<const uint8_t> in, Sink&& sink) {
    counters_.bytes_in += in.size();
    while (!in.empty()) {
      in = in.subspan(win_.fill(in));
      uint64_t t_us = 0;
      while (const Frame* f = next(t_us)) sink(t_us, *f);
    }
  }
  // End of input: records that waited behind a false start are searched for, the rest is garbage.
  template <class Sink>
  void finish(Sink&& sink) {
    for (;;) {
      uint64_t t_us = 0;
      while (const Frame* f = next(t_us)) sink(t_us, *f);
      if (win_.size() <= kTlogStampLen) break;
      drop(1, true);
    }
    counters_.garbage_bytes += win_.clear();
  }
  const TlogCounters& counters() const { return counters_; }

 private:
  const Frame* next(uint64_t& t_us);
  void drop(std::size_t n, bool garbage) {
    const std::size_t d = win_.drop(n);
    if (garbage) counters_.garbage_bytes += d;
  }

  ByteWindow<2 * (kTlogStampLen + kMaxFrameLen)> win_;
  Frame frame_;
  TlogCounters counters_;
};

// The 8-byte record header for a frame recorded at `unix_us`.
std::array<uint8_t, kTlogStampLen> tlog_stamp(uint64_t unix_us);

}  // namespace orthonav::mavlink

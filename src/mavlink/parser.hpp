// Streaming MAVLink 1/2 parser: bytes in any chunking, frames out. After garbage or a bad frame it
// resynchronises on the next magic byte (dropping one byte, never a whole claimed frame, so a real
// frame hidden behind a false start is still found). Fixed buffers: no allocation, no unbounded
// growth, every index checked; every byte that is not part of an accepted frame is counted.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "mavlink/byte_window.hpp"
#include "mavlink/frame.hpp"

namespace orthonav::mavlink {

enum class ParseResult {
  kNeedMore,      // a frame may start here but is not complete yet
  kFrame,         // `out` holds a valid frame of `frame_len` bytes
  kNotMagic,      // buf[0] is not a start byte
  kBadCrc,        // CRC mismatch (corruption, or a false start inside garbage)
  kUnknownMsgid,  // id not in the dialect: CRC_EXTRA unknown, the frame cannot be checked
  kBadLength,     // CRC good but payload longer than the message allows
  kBadIncompat,   // MAVLink 2 incompat flags we do not understand: must be dropped (spec)
};

struct ParseStep {
  ParseResult result = ParseResult::kNeedMore;
  std::size_t frame_len = 0;  // bytes the frame occupies (kFrame, kBadLength)
};

// Tries to read one frame from the start of `buf`. Pure; reads only inside `buf`.
ParseStep parse_frame(std::span<const uint8_t> buf, Frame& out);

struct ParserCounters {
  uint64_t bytes_in = 0;
  uint64_t frames = 0;
  uint64_t frames_v1 = 0;
  uint64_t frames_signed = 0;
  uint64_t bad_crc = 0;
  uint64_t unknown_msgid = 0;
  uint64_t bad_length = 0;
  uint64_t bad_incompat = 0;
  uint64_t garbage_bytes = 0;  // bytes skipped while looking for a frame
};

class Parser {
 public:
  // Feeds bytes; calls sink(const Frame&) for each complete, CRC-checked frame, in order.
  template <class Sink>
  void push(std::span<const uint8_t> in, Sink&& sink) {
    counters_.bytes_in += in.size();
    while (!in.empty()) {
      in = in.subspan(win_.fill(in));
      while (const Frame* f = next()) sink(*f);
    }
  }

  // End of input, or the link went quiet: a start byte that still waits for more bytes is taken
  // as garbage and the bytes after it are searched again, so frames queued behind a false start
  // (garbage that claimed a long frame) come out now instead of when more traffic arrives.
  template <class Sink>
  void flush(Sink&& sink) {
    for (;;) {
      while (const Frame* f = next()) sink(*f);
      if (win_.empty()) return;
      drop(1, true);
    }
  }

  // Forgets a partial frame (e.g. after the link reconnects, so old bytes cannot join new ones).
  void reset();

  const ParserCounters& counters() const { return counters_; }
  std::size_t buffered() const { return win_.size(); }

 private:
  const Frame* next();
  void drop(std::size_t n, bool garbage) {
    const std::size_t d = win_.drop(n);
    if (garbage) counters_.garbage_bytes += d;
  }

  // Two maximum frames: after next() has drained, less than one frame remains, so fill() always
  // has room for at least kMaxFrameLen new bytes.
  ByteWindow<2 * kMaxFrameLen> win_;
  Frame frame_;
  ParserCounters counters_;
};

}  // namespace orthonav::mavlink

#include "mavlink/tlog_reader.hpp"

#include <algorithm>
#include <cstring>

namespace orthonav::mavlink {

std::array<uint8_t, kTlogStampLen> tlog_stamp(uint64_t unix_us) {
  std::array<uint8_t, kTlogStampLen> s;
  for (std::size_t i = 0; i < kTlogStampLen; ++i) s[i] = static_cast<uint8_t>(unix_us >> (8 * (7 - i)));
  return s;
}

std::size_t TlogReader::fill(std::span<const uint8_t> in) {
  if (start_ > 0) {
    std::memmove(buf_.data(), buf_.data() + start_, end_ - start_);
    end_ -= start_;
    start_ = 0;
  }
  const std::size_t n = std::min(in.size(), buf_.size() - end_);
  std::memcpy(buf_.data() + end_, in.data(), n);
  end_ += n;
  return n;
}

void TlogReader::drop(std::size_t n, bool garbage) {
  n = std::min(n, end_ - start_);
  if (garbage) counters_.garbage_bytes += n;
  start_ += n;
}

const Frame* TlogReader::next(uint64_t& t_us) {
  while (end_ - start_ > kTlogStampLen) {
    const uint8_t* rec = buf_.data() + start_;
    const std::size_t avail = end_ - start_;
    const ParseStep step = parse_frame(std::span<const uint8_t>(rec + kTlogStampLen, avail - kTlogStampLen), frame_);
    switch (step.result) {
      case ParseResult::kNeedMore:
        return nullptr;
      case ParseResult::kFrame:
        t_us = 0;
        for (std::size_t i = 0; i < kTlogStampLen; ++i) t_us = (t_us << 8) | rec[i];
        drop(kTlogStampLen + step.frame_len, false);
        ++counters_.records;
        return &frame_;
      case ParseResult::kBadCrc: ++counters_.bad_crc; break;
      case ParseResult::kUnknownMsgid: ++counters_.unknown_msgid; break;
      case ParseResult::kBadLength: ++counters_.bad_length; break;
      case ParseResult::kBadIncompat: ++counters_.bad_incompat; break;
      case ParseResult::kNotMagic: break;
    }
    drop(1, true);
  }
  return nullptr;
}

}  // namespace orthonav::mavlink

#include "mavlink/tlog_reader.hpp"

#include <algorithm>
#include <cstring>

namespace orthonav::mavlink {

std::array<uint8_t, kTlogStampLen> tlog_stamp(uint64_t unix_us) {
  std::array<uint8_t, kTlogStampLen> s;
  for (std::size_t i = 0; i < kTlogStampLen; ++i) s[i] = static_cast<uint8_t>(unix_us >> (8 * (7 - i)));
  return s;
}

const Frame* TlogReader::next(uint64_t& t_us) {
  while (win_.size() > kTlogStampLen) {
    const auto rec = win_.view();
    const ParseStep step = parse_frame(rec.subspan(kTlogStampLen), frame_);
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

#include "mavlink/parser.hpp"

#include <algorithm>
#include <cstring>

#include "mavlink/crc.hpp"
#include "mavlink/wire.hpp"

namespace orthonav::mavlink {

ParseStep parse_frame(std::span<const uint8_t> buf, Frame& out) {
  if (buf.empty()) return {ParseResult::kNeedMore, 0};
  const uint8_t magic = buf[0];
  if (magic != kMagicV1 && magic != kMagicV2) return {ParseResult::kNotMagic, 0};
  const bool v2 = magic == kMagicV2;
  const std::size_t header_len = v2 ? kHeaderLenV2 : kHeaderLenV1;
  if (buf.size() < header_len) return {ParseResult::kNeedMore, 0};

  const uint8_t len = buf[1];
  uint8_t incompat = 0, compat = 0, seq, sysid, compid;
  uint32_t msgid;
  if (v2) {
    incompat = buf[2];
    compat = buf[3];
    seq = buf[4];
    sysid = buf[5];
    compid = buf[6];
    msgid = static_cast<uint32_t>(buf[7]) | (static_cast<uint32_t>(buf[8]) << 8) | (static_cast<uint32_t>(buf[9]) << 16);
    if (incompat & ~kIncompatSigned) return {ParseResult::kBadIncompat, 0};
  } else {
    seq = buf[2];
    sysid = buf[3];
    compid = buf[4];
    msgid = buf[5];
  }
  // Decide on the id before waiting for the body: garbage that claims a long unknown frame costs nothing.
  const MessageInfo* info = find_message(msgid);
  if (!info) return {ParseResult::kUnknownMsgid, 0};

  const bool is_signed = v2 && (incompat & kIncompatSigned);
  const std::size_t frame_len = header_len + len + kCrcLen + (is_signed ? kSignatureLen : 0);
  if (buf.size() < frame_len) return {ParseResult::kNeedMore, 0};

  const uint16_t crc_calc = frame_crc(buf.subspan(1, header_len - 1 + len), info->crc_extra);
  const uint16_t crc_wire = wire::get<uint16_t>(buf.data() + header_len + len);
  if (crc_calc != crc_wire) return {ParseResult::kBadCrc, 0};
  if (len > info->max_len) return {ParseResult::kBadLength, frame_len};

  out.version = v2 ? 2 : 1;
  out.incompat_flags = incompat;
  out.compat_flags = compat;
  out.seq = seq;
  out.sysid = sysid;
  out.compid = compid;
  out.msgid = msgid;
  out.payload_len = len;
  out.info = info;
  out.payload.fill(0);  // zero-extension of truncated payloads
  std::memcpy(out.payload.data(), buf.data() + header_len, len);
  out.is_signed = is_signed;
  if (is_signed) {
    const uint8_t* s = buf.data() + header_len + len + kCrcLen;
    out.link_id = s[0];
    out.sig_timestamp = 0;
    for (int i = 0; i < 6; ++i) out.sig_timestamp |= static_cast<uint64_t>(s[1 + i]) << (8 * i);
    std::memcpy(out.signature.data(), s + 7, 6);
  } else {
    out.link_id = 0;
    out.sig_timestamp = 0;
    out.signature.fill(0);
  }
  std::memcpy(out.raw.data(), buf.data(), frame_len);
  out.raw_len = static_cast<uint16_t>(frame_len);
  return {ParseResult::kFrame, frame_len};
}

void Parser::reset() { counters_.garbage_bytes += win_.clear(); }

const Frame* Parser::next() {
  while (!win_.empty()) {
    // Skip to the next start byte.
    const auto v = win_.view();
    const auto m = std::find_if(v.begin(), v.end(), [](uint8_t c) { return c == kMagicV1 || c == kMagicV2; });
    if (m != v.begin()) drop(static_cast<std::size_t>(m - v.begin()), true);
    if (win_.empty()) return nullptr;

    const ParseStep step = parse_frame(win_.view(), frame_);
    switch (step.result) {
      case ParseResult::kNeedMore:
        return nullptr;
      case ParseResult::kFrame:
        drop(step.frame_len, false);
        ++counters_.frames;
        if (frame_.version == 1) ++counters_.frames_v1;
        if (frame_.is_signed) ++counters_.frames_signed;
        return &frame_;
      case ParseResult::kBadLength:
        ++counters_.bad_length;
        drop(step.frame_len, true);  // CRC proved the boundaries: skip the whole frame
        break;
      case ParseResult::kBadCrc:
        ++counters_.bad_crc;
        drop(1, true);
        break;
      case ParseResult::kUnknownMsgid:
        ++counters_.unknown_msgid;
        drop(1, true);
        break;
      case ParseResult::kBadIncompat:
        ++counters_.bad_incompat;
        drop(1, true);
        break;
      case ParseResult::kNotMagic:
        drop(1, true);
        break;
    }
  }
  return nullptr;
}

}  // namespace orthonav::mavlink

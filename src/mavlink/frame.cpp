#include "mavlink/frame.hpp"

#include <algorithm>
#include <cstring>

#include "mavlink/crc.hpp"
#include "mavlink/wire.hpp"

namespace orthonav::mavlink {

std::size_t truncated_length(std::span<const uint8_t> payload) {
  std::size_t n = payload.size();
  while (n > 1 && payload[n - 1] == 0) --n;
  return std::max<std::size_t>(n, 1);
}

EncodedFrame encode_v2(const FrameHeader& h, uint32_t msgid, uint8_t crc_extra, std::span<const uint8_t> payload,
                       const SignParams* signing) {
  EncodedFrame f;
  payload = payload.first(std::min(payload.size(), kMaxPayloadLen));
  const std::size_t len = payload.empty() ? 1 : truncated_length(payload);
  uint8_t* d = f.data.data();
  d[0] = kMagicV2;
  d[1] = static_cast<uint8_t>(len);
  d[2] = (signing && signing->key) ? kIncompatSigned : 0;
  d[3] = 0;
  d[4] = h.seq;
  d[5] = h.sysid;
  d[6] = h.compid;
  d[7] = static_cast<uint8_t>(msgid & 0xFF);
  d[8] = static_cast<uint8_t>((msgid >> 8) & 0xFF);
  d[9] = static_cast<uint8_t>((msgid >> 16) & 0xFF);
  if (payload.empty()) {
    d[kHeaderLenV2] = 0;  // an empty payload still carries one (zero) byte
  } else {
    std::memcpy(d + kHeaderLenV2, payload.data(), len);
  }
  const uint16_t crc = frame_crc(std::span<const uint8_t>(d + 1, kHeaderLenV2 - 1 + len), crc_extra);
  wire::put(d + kHeaderLenV2 + len, crc);
  f.size = kHeaderLenV2 + len + kCrcLen;
  if (signing && signing->key) {
    uint8_t* s = d + f.size;
    s[0] = signing->link_id;
    for (int i = 0; i < 6; ++i) s[1 + i] = static_cast<uint8_t>((signing->timestamp >> (8 * i)) & 0xFF);
    const auto sig = compute_signature(*signing->key, std::span<const uint8_t>(d, f.size + 7));
    std::memcpy(s + 7, sig.data(), sig.size());
    f.size += kSignatureLen;
  }
  return f;
}

std::optional<EncodedFrame> encode_v1(const FrameHeader& h, uint32_t msgid, uint8_t crc_extra,
                                      std::span<const uint8_t> payload) {
  if (msgid > 255) return std::nullopt;
  EncodedFrame f;
  payload = payload.first(std::min(payload.size(), kMaxPayloadLen));
  uint8_t* d = f.data.data();
  d[0] = kMagicV1;
  d[1] = static_cast<uint8_t>(payload.size());
  d[2] = h.seq;
  d[3] = h.sysid;
  d[4] = h.compid;
  d[5] = static_cast<uint8_t>(msgid);
  if (!payload.empty()) std::memcpy(d + kHeaderLenV1, payload.data(), payload.size());
  const uint16_t crc = frame_crc(std::span<const uint8_t>(d + 1, kHeaderLenV1 - 1 + payload.size()), crc_extra);
  wire::put(d + kHeaderLenV1 + payload.size(), crc);
  f.size = kHeaderLenV1 + payload.size() + kCrcLen;
  return f;
}

}  // namespace orthonav::mavlink

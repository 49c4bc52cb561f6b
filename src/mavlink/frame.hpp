// MAVLink frames: what the parser hands out and what the encoders produce. Pure data and pure
// functions: MAVLink 2 (magic 0xFD, 24-bit id, trailing-zero truncation, optional signature) and
// MAVLink 1 (magic 0xFE, 8-bit id, base payload only).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>

#include "mavlink/message_table.hpp"
#include "mavlink/signing.hpp"

namespace orthonav::mavlink {

inline constexpr uint8_t kMagicV1 = 0xFE;
inline constexpr uint8_t kMagicV2 = 0xFD;
inline constexpr std::size_t kHeaderLenV1 = 6;   // magic len seq sysid compid msgid
inline constexpr std::size_t kHeaderLenV2 = 10;  // magic len incompat compat seq sysid compid msgid[3]
inline constexpr std::size_t kCrcLen = 2;
inline constexpr std::size_t kSignatureLen = 13;  // link_id + 48-bit timestamp + 6-byte signature
inline constexpr std::size_t kMaxPayloadLen = 255;
inline constexpr std::size_t kMaxFrameLen = kHeaderLenV2 + kMaxPayloadLen + kCrcLen + kSignatureLen;  // 280
inline constexpr uint8_t kIncompatSigned = 0x01;

// Who sends and in which order: the per-frame header fields an encoder needs.
struct FrameHeader {
  uint8_t seq = 0;
  uint8_t sysid = 0;
  uint8_t compid = 0;
};

// A frame as received: header fields, the payload zero-extended to 255 bytes (so any message can be
// unpacked from it without bounds checks), the signature block, and the raw bytes for recording.
struct Frame {
  uint8_t version = 2;  // 1 or 2
  uint8_t incompat_flags = 0;
  uint8_t compat_flags = 0;
  uint8_t seq = 0;
  uint8_t sysid = 0;
  uint8_t compid = 0;
  uint32_t msgid = 0;
  uint8_t payload_len = 0;  // as on the wire (possibly truncated)
  std::array<uint8_t, kMaxPayloadLen> payload{};
  const MessageInfo* info = nullptr;  // never null for a frame the parser accepted

  bool is_signed = false;
  uint8_t link_id = 0;
  uint64_t sig_timestamp = 0;  // 10 us units since 2015-01-01 UTC
  std::array<uint8_t, 6> signature{};

  std::array<uint8_t, kMaxFrameLen> raw{};
  uint16_t raw_len = 0;

  std::span<const uint8_t> bytes() const { return {raw.data(), raw_len}; }

  // The typed message if this frame carries one (Msg is a generated struct from messages.hpp).
  template <class Msg>
  std::optional<Msg> as() const {
    if (msgid != Msg::kId) return std::nullopt;
    return Msg::unpack(std::span<const uint8_t, Msg::kMaxLen>(payload.data(), Msg::kMaxLen));
  }
};

// An encoded frame in a fixed buffer: no allocation on the send path.
struct EncodedFrame {
  std::array<uint8_t, kMaxFrameLen> data{};
  std::size_t size = 0;
  std::span<const uint8_t> bytes() const { return {data.data(), size}; }
};

// Number of payload bytes a MAVLink 2 sender puts on the wire: trailing zeros dropped, at least 1.
std::size_t truncated_length(std::span<const uint8_t> payload);

// MAVLink 2 frame from a full-length payload (truncated here). With `signing`, the frame is signed
// with that key, link id and timestamp (the caller keeps timestamps strictly increasing).
EncodedFrame encode_v2(const FrameHeader& h, uint32_t msgid, uint8_t crc_extra, std::span<const uint8_t> payload,
                       const SignParams* signing = nullptr);

// MAVLink 1 frame: ids below 256 only, `payload` is the base (non-extension) part, not truncated.
// Returns nullopt for ids that MAVLink 1 cannot carry.
std::optional<EncodedFrame> encode_v1(const FrameHeader& h, uint32_t msgid, uint8_t crc_extra,
                                      std::span<const uint8_t> payload);

template <class Msg>
EncodedFrame encode(const Msg& m, const FrameHeader& h, const SignParams* signing = nullptr) {
  std::array<uint8_t, Msg::kMaxLen> p{};
  m.pack(p);
  return encode_v2(h, Msg::kId, Msg::kCrcExtra, p, signing);
}

template <class Msg>
std::optional<EncodedFrame> encode_mavlink1(const Msg& m, const FrameHeader& h) {
  std::array<uint8_t, Msg::kMaxLen> p{};
  m.pack(p);
  return encode_v1(h, Msg::kId, Msg::kCrcExtra, std::span<const uint8_t>(p.data(), Msg::kMinLen));
}

}  // namespace orthonav::mavlink

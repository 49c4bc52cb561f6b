// CRC-16/MCRF4XX (the "X.25" checksum MAVLink uses): init 0xFFFF, reflected poly 0x1021, no final
// XOR. Computed over the frame after the magic byte, then over the message's CRC_EXTRA byte.
#pragma once

#include <cstdint>
#include <span>

namespace orthonav::mavlink {

inline constexpr uint16_t kCrcInit = 0xFFFF;

constexpr uint16_t crc_accumulate(uint8_t byte, uint16_t crc) {
  uint8_t tmp = static_cast<uint8_t>(byte ^ static_cast<uint8_t>(crc & 0xFF));
  tmp = static_cast<uint8_t>(tmp ^ static_cast<uint8_t>(tmp << 4));
  return static_cast<uint16_t>((crc >> 8) ^ (static_cast<uint16_t>(tmp) << 8) ^ (static_cast<uint16_t>(tmp) << 3) ^
                               (tmp >> 4));
}

constexpr uint16_t crc_accumulate(std::span<const uint8_t> bytes, uint16_t crc = kCrcInit) {
  for (const uint8_t b : bytes) crc = crc_accumulate(b, crc);
  return crc;
}

// The CRC a frame carries: header (without magic) + payload, then CRC_EXTRA.
constexpr uint16_t frame_crc(std::span<const uint8_t> header_and_payload, uint8_t crc_extra) {
  return crc_accumulate(crc_extra, crc_accumulate(header_and_payload));
}

}  // namespace orthonav::mavlink

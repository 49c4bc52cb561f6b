// The MAVLink message dictionary, generated from the official XML at build time: for every message
// of the ardupilotmega dialect its id, CRC_EXTRA, payload lengths and fields in wire order. The
// parser needs it to check CRCs and lengths; `mavlink dump` uses it to decode any message to JSON.
#pragma once

#include <cstdint>
#include <span>
#include <string_view>

namespace orthonav::mavlink {

enum class FieldType : uint8_t { kChar, kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat, kInt64, kUint64, kDouble };

constexpr std::size_t field_type_size(FieldType t) {
  switch (t) {
    case FieldType::kChar: case FieldType::kInt8: case FieldType::kUint8: return 1;
    case FieldType::kInt16: case FieldType::kUint16: return 2;
    case FieldType::kInt32: case FieldType::kUint32: case FieldType::kFloat: return 4;
    case FieldType::kInt64: case FieldType::kUint64: case FieldType::kDouble: return 8;
  }
  return 1;
}

struct FieldInfo {
  const char* name;
  FieldType type;
  uint8_t array_len;  // 0: scalar
  uint8_t offset;     // byte offset in the (max-length) payload
  bool extension;     // MAVLink 2 extension field: not in CRC_EXTRA, absent from MAVLink 1 payloads
  const char* units;  // as in the XML ("" when none)
};

struct MessageInfo {
  uint32_t id;
  const char* name;
  uint8_t crc_extra;
  uint8_t min_len;  // base payload (no extensions): what MAVLink 1 carries
  uint8_t max_len;  // with extensions
  std::span<const FieldInfo> fields;  // XML order
};

// nullptr when the id/name is not in the dialect.
const MessageInfo* find_message(uint32_t id);
const MessageInfo* find_message(std::string_view name);
std::span<const MessageInfo> all_messages();

}  // namespace orthonav::mavlink

// Generic (table-driven) MAVLink payload <-> JSON, for `orthonav mavlink dump` and for checking the
// codec against reference vectors. Field names as in the XML; integers as integers, floats as
// floats (float32 widened exactly), char arrays as strings up to the first NUL, arrays as lists.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include <nlohmann/json.hpp>

#include "mavlink/frame.hpp"
#include "mavlink/message_table.hpp"

namespace orthonav::mavlink {

// `payload` must hold at least info.max_len bytes (zero-extended), as Frame::payload does.
nlohmann::ordered_json decode_fields(const MessageInfo& info, std::span<const uint8_t> payload);

// {"t_us", "sysid", "compid", "seq", "msgid", "name", "signed", "fields"}; t_us omitted when unknown.
nlohmann::ordered_json frame_to_json(const Frame& f, std::optional<uint64_t> t_us = std::nullopt);

// The full (max_len) payload for `fields`; fields not given are zero. Throws std::invalid_argument
// naming the field for unknown names, wrong JSON types or out-of-range values.
std::vector<uint8_t> encode_fields(const MessageInfo& info, const nlohmann::json& fields);

// Dumps JSON without ever throwing on odd bytes (char arrays are mapped byte -> code point).
std::string dump_line(const nlohmann::ordered_json& j);

}  // namespace orthonav::mavlink

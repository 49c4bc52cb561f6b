#include "mavlink/json_codec.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "mavlink/wire.hpp"

namespace orthonav::mavlink {

namespace {

// Bytes as Latin-1 code points in UTF-8: lossless and always valid JSON text.
std::string latin1_to_utf8(const uint8_t* p, std::size_t n) {
  std::string s;
  s.reserve(n);
  for (std::size_t i = 0; i < n && p[i] != 0; ++i) {
    const uint8_t c = p[i];
    if (c < 0x80) {
      s.push_back(static_cast<char>(c));
    } else {
      s.push_back(static_cast<char>(0xC0 | (c >> 6)));
      s.push_back(static_cast<char>(0x80 | (c & 0x3F)));
    }
  }
  return s;
}

nlohmann::ordered_json scalar_json(FieldType t, const uint8_t* p) {
  switch (t) {
    case FieldType::kChar: return static_cast<int>(wire::get<char>(p));
    case FieldType::kInt8: return wire::get<int8_t>(p);
    case FieldType::kUint8: return wire::get<uint8_t>(p);
    case FieldType::kInt16: return wire::get<int16_t>(p);
    case FieldType::kUint16: return wire::get<uint16_t>(p);
    case FieldType::kInt32: return wire::get<int32_t>(p);
    case FieldType::kUint32: return wire::get<uint32_t>(p);
    case FieldType::kInt64: return wire::get<int64_t>(p);
    case FieldType::kUint64: return wire::get<uint64_t>(p);
    case FieldType::kFloat: return static_cast<double>(wire::get<float>(p));
    case FieldType::kDouble: return wire::get<double>(p);
  }
  return nullptr;
}

template <class T>
T checked_int(const nlohmann::json& v, const char* name) {
  if (!v.is_number_integer() && !v.is_number_unsigned()) {
    // Allow integral-valued floats (e.g. 14.0) but nothing else.
    if (v.is_number_float() && std::floor(v.get<double>()) == v.get<double>()) {
      const double d = v.get<double>();
      if (d < static_cast<double>(std::numeric_limits<T>::min()) || d > static_cast<double>(std::numeric_limits<T>::max()))
        throw std::invalid_argument(std::string("field '") + name + "': value out of range");
      return static_cast<T>(d);
    }
    throw std::invalid_argument(std::string("field '") + name + "': expected an integer, got " + v.dump());
  }
  if (v.is_number_unsigned()) {
    const auto u = v.get<uint64_t>();
    if (u > static_cast<uint64_t>(std::numeric_limits<T>::max()))
      throw std::invalid_argument(std::string("field '") + name + "': value " + v.dump() + " out of range");
    return static_cast<T>(u);
  }
  const auto s = v.get<int64_t>();
  if (s < static_cast<int64_t>(std::numeric_limits<T>::min()) ||
      (s > 0 && static_cast<uint64_t>(s) > static_cast<uint64_t>(std::numeric_limits<T>::max())))
    throw std::invalid_argument(std::string("field '") + name + "': value " + v.dump() + " out of range");
  return static_cast<T>(s);
}

void put_scalar(FieldType t, uint8_t* p, const nlohmann::json& v, const char* name) {
  switch (t) {
    case FieldType::kChar: wire::put(p, static_cast<char>(checked_int<int8_t>(v, name))); break;
    case FieldType::kInt8: wire::put(p, checked_int<int8_t>(v, name)); break;
    case FieldType::kUint8: wire::put(p, checked_int<uint8_t>(v, name)); break;
    case FieldType::kInt16: wire::put(p, checked_int<int16_t>(v, name)); break;
    case FieldType::kUint16: wire::put(p, checked_int<uint16_t>(v, name)); break;
    case FieldType::kInt32: wire::put(p, checked_int<int32_t>(v, name)); break;
    case FieldType::kUint32: wire::put(p, checked_int<uint32_t>(v, name)); break;
    case FieldType::kInt64: wire::put(p, checked_int<int64_t>(v, name)); break;
    case FieldType::kUint64: wire::put(p, checked_int<uint64_t>(v, name)); break;
    case FieldType::kFloat:
      if (!v.is_number()) throw std::invalid_argument(std::string("field '") + name + "': expected a number");
      wire::put(p, static_cast<float>(v.get<double>()));
      break;
    case FieldType::kDouble:
      if (!v.is_number()) throw std::invalid_argument(std::string("field '") + name + "': expected a number");
      wire::put(p, v.get<double>());
      break;
  }
}

}  // namespace

nlohmann::ordered_json decode_fields(const MessageInfo& info, std::span<const uint8_t> payload) {
  nlohmann::ordered_json out = nlohmann::ordered_json::object();
  if (payload.size() < info.max_len) return out;  // caller broke the contract: decode nothing rather than overread
  for (const FieldInfo& f : info.fields) {
    const uint8_t* p = payload.data() + f.offset;
    if (f.array_len == 0) {
      out[f.name] = scalar_json(f.type, p);
    } else if (f.type == FieldType::kChar) {
      out[f.name] = latin1_to_utf8(p, f.array_len);
    } else {
      auto arr = nlohmann::ordered_json::array();
      const std::size_t step = field_type_size(f.type);
      for (std::size_t i = 0; i < f.array_len; ++i) arr.push_back(scalar_json(f.type, p + i * step));
      out[f.name] = std::move(arr);
    }
  }
  return out;
}

nlohmann::ordered_json frame_to_json(const Frame& f, std::optional<uint64_t> t_us) {
  nlohmann::ordered_json j;
  if (t_us) j["t_us"] = *t_us;
  j["sysid"] = f.sysid;
  j["compid"] = f.compid;
  j["seq"] = f.seq;
  j["msgid"] = f.msgid;
  j["name"] = f.info ? f.info->name : "UNKNOWN";
  j["signed"] = f.is_signed;
  if (f.version == 1) j["mavlink_version"] = 1;
  j["fields"] = f.info ? decode_fields(*f.info, f.payload) : nlohmann::ordered_json::object();
  return j;
}

std::vector<uint8_t> encode_fields(const MessageInfo& info, const nlohmann::json& fields) {
  if (!fields.is_object()) throw std::invalid_argument(std::string(info.name) + ": fields must be a JSON object");
  std::vector<uint8_t> p(info.max_len, 0);
  for (const auto& [key, v] : fields.items()) {
    const FieldInfo* f = nullptr;
    for (const FieldInfo& c : info.fields)
      if (key == c.name) f = &c;
    if (!f) throw std::invalid_argument(std::string(info.name) + " has no field '" + key + "'");
    uint8_t* dst = p.data() + f->offset;
    if (f->array_len == 0) {
      put_scalar(f->type, dst, v, f->name);
    } else if (f->type == FieldType::kChar) {
      if (!v.is_string()) throw std::invalid_argument(std::string("field '") + f->name + "': expected a string");
      const auto s = v.get<std::string>();
      if (s.size() > f->array_len)
        throw std::invalid_argument(std::string("field '") + f->name + "': string longer than " +
                                    std::to_string(f->array_len) + " characters");
      std::copy(s.begin(), s.end(), dst);
    } else {
      if (!v.is_array() || v.size() > f->array_len)
        throw std::invalid_argument(std::string("field '") + f->name + "': expected a list of at most " +
                                    std::to_string(f->array_len) + " values");
      const std::size_t step = field_type_size(f->type);
      for (std::size_t i = 0; i < v.size(); ++i) put_scalar(f->type, dst + i * step, v[i], f->name);
    }
  }
  return p;
}

std::string dump_line(const nlohmann::ordered_json& j) {
  return j.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
}

}  // namespace orthonav::mavlink

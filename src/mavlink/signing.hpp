// MAVLink 2 message signing: SHA-256 over secret key + frame, truncated to 48 bits, with a 48-bit
// timestamp (10 us since 2015-01-01 UTC) and a link id. Pure: the caller supplies timestamps; the
// verifier keeps the last timestamp per stream to reject replays.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <tuple>

namespace orthonav::mavlink {

struct SigningKey {
  std::array<uint8_t, 32> bytes{};
  // 64 hex digits. Throws std::invalid_argument saying what is wrong.
  static SigningKey from_hex(std::string_view hex);
  // SHA-256 of a passphrase, as Mission Planner and pymavlink derive keys.
  static SigningKey from_passphrase(std::string_view passphrase);
};

struct SignParams {
  const SigningKey* key = nullptr;
  uint8_t link_id = 0;
  uint64_t timestamp = 0;  // 10 us units since 2015-01-01 UTC, 48 bits used
};

// 10 us units since 2015-01-01T00:00:00Z for a Unix time in microseconds (0 before 2015).
uint64_t signing_timestamp_from_unix_us(uint64_t unix_us);

// First 6 bytes of SHA-256(key || frame_without_signature_bytes), where the input runs from the
// magic byte through link id and timestamp.
std::array<uint8_t, 6> compute_signature(const SigningKey& key, std::span<const uint8_t> signed_part);

struct Frame;

enum class SignatureCheck { kOk, kUnsigned, kBadSignature, kReplay, kStale };

// Checks signed frames against one key. Replay protection per (sysid, compid, link id) stream: a
// timestamp must be newer than the last accepted one; a first-seen stream must be within
// `max_age` of the local time when the caller gives it.
class SignatureVerifier {
 public:
  explicit SignatureVerifier(SigningKey key, uint64_t max_age_ticks = 6'000'000 /* 60 s */)
      : key_(key), max_age_ticks_(max_age_ticks) {}

  SignatureCheck check(const Frame& f, std::optional<uint64_t> local_timestamp = std::nullopt);

 private:
  SigningKey key_;
  uint64_t max_age_ticks_;
  // Entries are only made for frames whose signature verified, so garbage cannot grow it.
  std::map<std::tuple<uint8_t, uint8_t, uint8_t>, uint64_t> last_;
};

}  // namespace orthonav::mavlink

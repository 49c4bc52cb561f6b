#include "mavlink/signing.hpp"

#include <openssl/evp.h>
#include <openssl/sha.h>

#include <cctype>
#include <cstring>
#include <stdexcept>

#include "mavlink/frame.hpp"

namespace orthonav::mavlink {

namespace {
int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// 2015-01-01T00:00:00Z as Unix seconds.
constexpr uint64_t kSigningEpochUnixS = 1420070400;
}  // namespace

SigningKey SigningKey::from_hex(std::string_view hex) {
  if (hex.size() != 64)
    throw std::invalid_argument("signing key must be 64 hex digits (32 bytes), got " + std::to_string(hex.size()) +
                                " characters");
  SigningKey k;
  for (std::size_t i = 0; i < 32; ++i) {
    const int hi = hex_value(hex[2 * i]), lo = hex_value(hex[2 * i + 1]);
    if (hi < 0 || lo < 0)
      throw std::invalid_argument("signing key has a non-hex character near position " + std::to_string(2 * i));
    k.bytes[i] = static_cast<uint8_t>(hi * 16 + lo);
  }
  return k;
}

SigningKey SigningKey::from_passphrase(std::string_view passphrase) {
  SigningKey k;
  SHA256(reinterpret_cast<const unsigned char*>(passphrase.data()), passphrase.size(), k.bytes.data());
  return k;
}

uint64_t signing_timestamp_from_unix_us(uint64_t unix_us) {
  const uint64_t epoch_us = kSigningEpochUnixS * 1'000'000ULL;
  if (unix_us <= epoch_us) return 0;
  return ((unix_us - epoch_us) / 10) & 0xFFFF'FFFF'FFFFULL;
}

std::array<uint8_t, 6> compute_signature(const SigningKey& key, std::span<const uint8_t> signed_part) {
  // key (32) + at most a whole frame: a fixed stack buffer, no allocation.
  std::array<uint8_t, 32 + kMaxFrameLen> buf;
  const std::size_t n = std::min(signed_part.size(), kMaxFrameLen);
  std::memcpy(buf.data(), key.bytes.data(), 32);
  std::memcpy(buf.data() + 32, signed_part.data(), n);
  std::array<uint8_t, SHA256_DIGEST_LENGTH> digest;
  SHA256(buf.data(), 32 + n, digest.data());
  std::array<uint8_t, 6> out;
  std::memcpy(out.data(), digest.data(), 6);
  return out;
}

SignatureCheck SignatureVerifier::check(const Frame& f, std::optional<uint64_t> local_timestamp) {
  if (!f.is_signed || f.raw_len < kSignatureLen) return SignatureCheck::kUnsigned;
  const auto expect = compute_signature(key_, std::span<const uint8_t>(f.raw.data(), f.raw_len - 6));
  if (std::memcmp(expect.data(), f.signature.data(), 6) != 0) return SignatureCheck::kBadSignature;
  const auto stream = std::make_tuple(f.sysid, f.compid, f.link_id);
  const auto it = last_.find(stream);
  if (it != last_.end()) {
    if (f.sig_timestamp <= it->second) return SignatureCheck::kReplay;
    it->second = f.sig_timestamp;
    return SignatureCheck::kOk;
  }
  if (local_timestamp && f.sig_timestamp + max_age_ticks_ < *local_timestamp) return SignatureCheck::kStale;
  last_.emplace(stream, f.sig_timestamp);
  return SignatureCheck::kOk;
}

}  // namespace orthonav::mavlink

// libFuzzer target for everything that reads bytes from the link: the streaming parser (in input-
// chosen chunkings), signature verification, typed and generic decoding, JSON output, and the
// .tlog reader. Besides "no crash, no UB, no leak" (ASan/UBSan) it checks invariants and traps on
// violation: every accepted frame re-encodes to a frame that parses back to the same payload,
// and the parser never holds more than one frame of bytes after a push.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>

#include "mavlink/frame.hpp"
#include "mavlink/json_codec.hpp"
#include "mavlink/messages.hpp"
#include "mavlink/parser.hpp"
#include "mavlink/signing.hpp"
#include "mavlink/tlog_reader.hpp"

using namespace orthonav::mavlink;

namespace {

#define CHECK(cond) \
  do {              \
    if (!(cond)) __builtin_trap(); \
  } while (0)

const SigningKey& key() {
  static const SigningKey k = SigningKey::from_passphrase("fuzz");
  return k;
}

template <class M>
void typed(const Frame& f) {
  if (auto m = f.as<M>()) {
    const auto e = encode(*m, {f.seq, f.sysid, f.compid});
    CHECK(e.size <= kMaxFrameLen);
  }
}

void check_frame(const Frame& f, SignatureVerifier& v) {
  CHECK(f.info != nullptr);
  CHECK(f.msgid == f.info->id);
  CHECK(f.payload_len <= f.info->max_len);
  CHECK(f.raw_len <= kMaxFrameLen);
  // Zero-extension: nothing past the wire length.
  for (std::size_t i = f.payload_len; i < f.payload.size(); ++i) CHECK(f.payload[i] == 0);
  // Re-encode the zero-extended payload and parse it back: same message, same payload.
  const auto e = encode_v2({f.seq, f.sysid, f.compid}, f.msgid, f.info->crc_extra,
                           std::span<const uint8_t>(f.payload.data(), f.info->max_len));
  Parser p;
  int n = 0;
  p.push(e.bytes(), [&](const Frame& g) {
    ++n;
    CHECK(g.msgid == f.msgid);
    CHECK(std::memcmp(g.payload.data(), f.payload.data(), f.payload.size()) == 0);
  });
  CHECK(n == 1);
  (void)v.check(f, 0);
  const auto j = frame_to_json(f, 1);
  (void)dump_line(j);
  typed<Heartbeat>(f); typed<GpsInput>(f); typed<Statustext>(f); typed<CommandLong>(f); typed<CommandAck>(f);
  typed<HighresImu>(f); typed<RawImu>(f); typed<Attitude>(f); typed<GlobalPositionInt>(f); typed<GpsRawInt>(f);
  typed<NamedValueFloat>(f); typed<ParamValue>(f); typed<Timesync>(f);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  // The first byte picks the chunk size pattern so splits at every position get explored.
  const std::size_t step = 1 + data[0] % 64;
  const std::span<const uint8_t> in(data + 1, size - 1);
  SignatureVerifier verifier(key());
  Parser parser;
  uint64_t frames = 0;
  auto sink = [&](const Frame& f) {
    ++frames;
    check_frame(f, verifier);
  };
  for (std::size_t i = 0; i < in.size(); i += step) {
    parser.push(in.subspan(i, std::min(step, in.size() - i)), sink);
    CHECK(parser.buffered() < kMaxFrameLen);
  }
  parser.flush(sink);
  CHECK(parser.buffered() == 0);
  CHECK(parser.counters().frames == frames);
  CHECK(parser.counters().bytes_in == in.size());

  TlogReader tlog;
  auto tsink = [&](uint64_t, const Frame& f) { check_frame(f, verifier); };
  tlog.push(in, tsink);
  tlog.finish(tsink);
  return 0;
}

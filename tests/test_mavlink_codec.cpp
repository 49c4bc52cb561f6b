// MAVLink codec against the reference vectors (frames encoded by pymavlink, an independent
// implementation): byte-exact encoding, exact decoding, signing, CRC_EXTRA from the XML, and
// rejection of corrupted frames.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mavlink/crc.hpp"
#include "mavlink/frame.hpp"
#include "mavlink/json_codec.hpp"
#include "mavlink/message_table.hpp"
#include "mavlink/messages.hpp"
#include "mavlink/parser.hpp"
#include "mavlink/signing.hpp"
#include "mavlink/tlog_reader.hpp"

namespace fs = std::filesystem;
using namespace orthonav::mavlink;
using nlohmann::json;

namespace {

fs::path vectors_dir() { return fs::path(ORTHONAV_SHARED_DIR) / "mavlink"; }

json load(const std::string& name) {
  std::ifstream in(vectors_dir() / name);
  if (!in) return nullptr;
  return json::parse(in);
}

#define LOAD_OR_SKIP(var, name)                                                          \
  const json var = load(name);                                                           \
  if (var.is_null()) GTEST_SKIP() << "reference vectors not found under " << vectors_dir(); \
  static_assert(true)

std::vector<uint8_t> from_hex(const std::string& hex) {
  std::vector<uint8_t> out;
  for (std::size_t i = 0; i + 1 < hex.size(); i += 2) out.push_back(static_cast<uint8_t>(std::stoi(hex.substr(i, 2), nullptr, 16)));
  return out;
}

std::string to_hex(std::span<const uint8_t> b) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (uint8_t c : b) {
    s.push_back(d[c >> 4]);
    s.push_back(d[c & 15]);
  }
  return s;
}

std::vector<Frame> parse_all(std::span<const uint8_t> bytes, Parser* parser = nullptr) {
  Parser local;
  Parser& p = parser ? *parser : local;
  std::vector<Frame> out;
  p.push(bytes, [&](const Frame& f) { out.push_back(f); });
  return out;
}

// decoded_fields vs our generic decode: integers exact, floats exact as float32, strings exact.
void expect_fields_equal(const json& expected, const nlohmann::ordered_json& got, const std::string& ctx) {
  ASSERT_TRUE(expected.is_object()) << ctx;
  ASSERT_EQ(expected.size(), got.size()) << ctx << ": field count";
  for (const auto& [k, v] : expected.items()) {
    ASSERT_TRUE(got.contains(k)) << ctx << ": missing " << k;
    const auto& g = got[k];
    if (v.is_number_float()) {
      ASSERT_TRUE(g.is_number()) << ctx << "." << k;
      EXPECT_EQ(static_cast<float>(v.get<double>()), static_cast<float>(g.get<double>())) << ctx << "." << k;
    } else if (v.is_number_integer() || v.is_number_unsigned()) {
      ASSERT_TRUE(g.is_number_integer() || g.is_number_unsigned()) << ctx << "." << k << " = " << g.dump();
      if (v.is_number_unsigned() || v.get<int64_t>() >= 0) {
        EXPECT_EQ(v.get<uint64_t>(), g.get<uint64_t>()) << ctx << "." << k;
      } else {
        EXPECT_EQ(v.get<int64_t>(), g.get<int64_t>()) << ctx << "." << k;
      }
    } else if (v.is_string()) {
      EXPECT_EQ(v.get<std::string>(), g.get<std::string>()) << ctx << "." << k;
    } else {
      EXPECT_EQ(v.dump(), g.dump()) << ctx << "." << k;
    }
  }
}

}  // namespace

TEST(MavlinkCrc, Mcrf4xxCheckValue) {
  const std::string s = "123456789";
  // CRC-16/MCRF4XX check value from the CRC catalogue.
  EXPECT_EQ(crc_accumulate(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(s.data()), s.size())), 0x6F91);
}

TEST(MavlinkTable, CrcExtraAndLengthsMatchReference) {
  LOAD_OR_SKIP(info, "message_info.json");
  int checked = 0;
  for (const auto& [name, m] : info["messages"].items()) {
    const MessageInfo* mi = find_message(m["id"].get<uint32_t>());
    ASSERT_NE(mi, nullptr) << name;
    EXPECT_EQ(std::string(mi->name), name);
    EXPECT_EQ(mi->crc_extra, m["crc_extra"].get<int>()) << name;
    EXPECT_EQ(mi->min_len, m["base_payload_len"].get<int>()) << name;
    EXPECT_EQ(mi->max_len, m["max_payload_len"].get<int>()) << name;
    EXPECT_EQ(find_message(name), mi);
    ++checked;
  }
  EXPECT_EQ(checked, 18);
  // The typed structs carry the same numbers (both generated from the XML).
  EXPECT_EQ(GpsInput::kCrcExtra, 151);
  EXPECT_EQ(GpsInput::kMaxLen, 65);
  EXPECT_EQ(Statustext::kMaxLen, 54);
  EXPECT_EQ(CommandLong::kCrcExtra, 152);
  EXPECT_GT(all_messages().size(), 250u);  // the whole ardupilotmega dialect, for dump
  EXPECT_EQ(find_message(0xFFFFFFu), nullptr);
}

TEST(MavlinkTable, VendoredXmlMatchesSharedDefinitions) {
  const fs::path shared = vectors_dir() / "definitions";
  if (!fs::exists(shared)) GTEST_SKIP() << "no shared definitions at " << shared;
  for (const char* f : {"minimal.xml", "standard.xml", "common.xml", "ardupilotmega.xml"}) {
    std::ifstream a(fs::path(ORTHONAV_SOURCE_DIR) / "src/mavlink/definitions" / f, std::ios::binary);
    std::ifstream b(shared / f, std::ios::binary);
    const std::string sa((std::istreambuf_iterator<char>(a)), {}), sb((std::istreambuf_iterator<char>(b)), {});
    EXPECT_FALSE(sa.empty()) << f;
    EXPECT_EQ(sa, sb) << f << " differs from " << shared;
  }
}

TEST(MavlinkVectors, V2EncodeByteExactAndDecodeExact) {
  LOAD_OR_SKIP(vectors, "mavlink2_vectors.json");
  ASSERT_EQ(vectors.size(), 37u);
  int passed = 0;
  for (const auto& v : vectors) {
    const std::string ctx = v["message"].get<std::string>() + " seq " + std::to_string(v["seq"].get<int>());
    const MessageInfo* mi = find_message(v["msgid"].get<uint32_t>());
    ASSERT_NE(mi, nullptr) << ctx;
    const auto payload = encode_fields(*mi, v["fields"]);
    const FrameHeader h{v["seq"].get<uint8_t>(), v["sysid"].get<uint8_t>(), v["compid"].get<uint8_t>()};
    const EncodedFrame f = encode_v2(h, mi->id, mi->crc_extra, payload);
    EXPECT_EQ(to_hex(f.bytes()), v["hex"].get<std::string>()) << ctx;
    EXPECT_EQ(truncated_length(payload), v["payload_len"].get<std::size_t>()) << ctx;

    const auto bytes = from_hex(v["hex"].get<std::string>());
    const auto frames = parse_all(bytes);
    ASSERT_EQ(frames.size(), 1u) << ctx;
    const Frame& fr = frames[0];
    EXPECT_EQ(fr.version, 2);
    EXPECT_EQ(fr.msgid, mi->id);
    EXPECT_EQ(fr.seq, h.seq);
    EXPECT_EQ(fr.sysid, h.sysid);
    EXPECT_EQ(fr.compid, h.compid);
    EXPECT_EQ(fr.payload_len, v["payload_len"].get<int>());
    EXPECT_FALSE(fr.is_signed);
    EXPECT_EQ(to_hex(fr.bytes()), v["hex"].get<std::string>());
    expect_fields_equal(v["decoded_fields"], decode_fields(*mi, fr.payload), ctx);
    if (!::testing::Test::HasFailure()) ++passed;
  }
  EXPECT_EQ(passed, 37);
}

TEST(MavlinkVectors, V1EncodeByteExactAndDecodeExact) {
  LOAD_OR_SKIP(vectors, "mavlink1_vectors.json");
  ASSERT_EQ(vectors.size(), 6u);
  for (const auto& v : vectors) {
    const std::string ctx = "v1 " + v["message"].get<std::string>();
    const MessageInfo* mi = find_message(v["msgid"].get<uint32_t>());
    ASSERT_NE(mi, nullptr);
    const auto payload = encode_fields(*mi, v["fields"]);
    const FrameHeader h{v["seq"].get<uint8_t>(), v["sysid"].get<uint8_t>(), v["compid"].get<uint8_t>()};
    const auto f = encode_v1(h, mi->id, mi->crc_extra, std::span<const uint8_t>(payload.data(), mi->min_len));
    ASSERT_TRUE(f);
    EXPECT_EQ(to_hex(f->bytes()), v["hex"].get<std::string>()) << ctx;
    const auto frames = parse_all(from_hex(v["hex"].get<std::string>()));
    ASSERT_EQ(frames.size(), 1u) << ctx;
    EXPECT_EQ(frames[0].version, 1);
    // MAVLink 1 has no extensions: pymavlink's decoded_fields omit them, ours are zero.
    auto got = decode_fields(*mi, frames[0].payload);
    for (const auto& fi : mi->fields)
      if (fi.extension) {
        EXPECT_TRUE(got[fi.name] == 0 || got[fi.name] == "") << ctx << " extension " << fi.name;
        if (!v["decoded_fields"].contains(fi.name)) got.erase(fi.name);
      }
    expect_fields_equal(v["decoded_fields"], got, ctx);
  }
  EXPECT_FALSE(encode_v1({}, GpsInput::kId + 1000, 0, {}));  // 24-bit ids cannot go in MAVLink 1
}

TEST(MavlinkVectors, SignedFramesByteExactVerifiedAndTamperRejected) {
  LOAD_OR_SKIP(s, "mavlink2_signed_vectors.json");
  const SigningKey key = SigningKey::from_hex(s["secret_key_hex"].get<std::string>());
  EXPECT_EQ(key.bytes, SigningKey::from_passphrase("mavlink-test-key").bytes);
  const auto link_id = s["link_id"].get<uint8_t>();
  ASSERT_EQ(s["frames"].size(), 5u);
  SignatureVerifier verifier(key);
  for (const auto& v : s["frames"]) {
    const std::string ctx = "signed " + v["message"].get<std::string>();
    const MessageInfo* mi = find_message(v["msgid"].get<uint32_t>());
    const auto payload = encode_fields(*mi, v["fields"]);
    const FrameHeader h{v["seq"].get<uint8_t>(), v["sysid"].get<uint8_t>(), v["compid"].get<uint8_t>()};
    const SignParams sp{&key, link_id, v["signature_timestamp"].get<uint64_t>()};
    const EncodedFrame f = encode_v2(h, mi->id, mi->crc_extra, payload, &sp);
    EXPECT_EQ(to_hex(f.bytes()), v["hex"].get<std::string>()) << ctx;

    const auto bytes = from_hex(v["hex"].get<std::string>());
    const auto frames = parse_all(bytes);
    ASSERT_EQ(frames.size(), 1u) << ctx;
    EXPECT_TRUE(frames[0].is_signed);
    EXPECT_EQ(frames[0].link_id, link_id);
    EXPECT_EQ(frames[0].sig_timestamp, v["signature_timestamp"].get<uint64_t>());
    EXPECT_EQ(to_hex(frames[0].signature), v["signature_hex"].get<std::string>());
    EXPECT_EQ(verifier.check(frames[0]), SignatureCheck::kOk) << ctx;
    EXPECT_EQ(verifier.check(frames[0]), SignatureCheck::kReplay) << ctx << ": a replayed frame must be refused";
    expect_fields_equal(v["decoded_fields"], decode_fields(*mi, frames[0].payload), ctx);

    // Every single flipped bit is caught, by the CRC or by the signature.
    int rejected = 0, total = 0;
    for (std::size_t byte = 0; byte < bytes.size(); ++byte)
      for (int bit = 0; bit < 8; ++bit) {
        auto bad = bytes;
        bad[byte] = static_cast<uint8_t>(bad[byte] ^ (1u << bit));
        bad.insert(bad.end(), 300, 0);  // let a lengthened frame complete (and fail)
        SignatureVerifier fresh(key);
        bool accepted = false;
        for (const auto& fr : parse_all(bad)) accepted |= fresh.check(fr) == SignatureCheck::kOk;
        ++total;
        rejected += accepted ? 0 : 1;
      }
    EXPECT_EQ(rejected, total) << ctx;
  }
  SignatureVerifier wrong(SigningKey::from_passphrase("not the key"));
  const auto frames = parse_all(from_hex(s["frames"][0]["hex"].get<std::string>()));
  EXPECT_EQ(wrong.check(frames.at(0)), SignatureCheck::kBadSignature);
  // A first frame from a stream far older than local time is stale (replay of an old capture).
  SignatureVerifier strict(key);
  EXPECT_EQ(strict.check(frames.at(0), frames.at(0).sig_timestamp + 100'000'000ULL), SignatureCheck::kStale);
}

TEST(MavlinkVectors, EveryFlippedBitIsRejectedAndTheStreamRecovers) {
  LOAD_OR_SKIP(vectors, "mavlink2_vectors.json");
  const auto good = from_hex(vectors[1]["hex"].get<std::string>());  // autopilot heartbeat
  uint64_t cases = 0;
  for (const auto& v : vectors) {
    const auto bytes = from_hex(v["hex"].get<std::string>());
    for (std::size_t byte = 0; byte < bytes.size(); ++byte)
      for (int bit = 0; bit < 8; ++bit) {
        auto stream = bytes;
        stream[byte] = static_cast<uint8_t>(stream[byte] ^ (1u << bit));
        stream.insert(stream.end(), 300, 0x55);
        stream.insert(stream.end(), good.begin(), good.end());
        const auto frames = parse_all(stream);
        ASSERT_EQ(frames.size(), 1u) << v["message"] << " byte " << byte << " bit " << bit;
        EXPECT_EQ(to_hex(frames[0].bytes()), to_hex(good));
        ++cases;
      }
  }
  EXPECT_GT(cases, 10000u);
}

TEST(MavlinkTyped, RoundTripThroughTypedStructsIsByteExact) {
  LOAD_OR_SKIP(vectors, "mavlink2_vectors.json");
  int typed = 0;
  for (const auto& v : vectors) {
    const auto bytes = from_hex(v["hex"].get<std::string>());
    const Frame f = parse_all(bytes).at(0);
    const FrameHeader h{f.seq, f.sysid, f.compid};
    std::optional<EncodedFrame> again;
    auto rt = [&](auto tag) {
      using M = decltype(tag);
      if (auto m = f.as<M>()) again = encode(*m, h);
    };
    rt(Heartbeat{}); rt(GpsInput{}); rt(GlobalPositionInt{}); rt(GpsRawInt{}); rt(Attitude{}); rt(RawImu{});
    rt(ScaledImu2{}); rt(HighresImu{}); rt(NamedValueFloat{}); rt(Statustext{}); rt(CommandLong{});
    rt(CommandAck{}); rt(SystemTime{}); rt(Timesync{}); rt(ParamSet{}); rt(RequestDataStream{});
    rt(EkfStatusReport{}); rt(ParamValue{});
    ASSERT_TRUE(again) << v["message"] << " has no typed struct";
    EXPECT_EQ(to_hex(again->bytes()), v["hex"].get<std::string>()) << v["message"];
    ++typed;
  }
  EXPECT_EQ(typed, 37);
}

TEST(MavlinkTyped, FieldsDecodeToTheRightValuesAndUnits) {
  LOAD_OR_SKIP(vectors, "mavlink2_vectors.json");
  const auto gps = parse_all(from_hex(vectors[2]["hex"].get<std::string>())).at(0).as<GpsInput>();
  ASSERT_TRUE(gps);
  EXPECT_EQ(gps->time_usec, 1700000000123456ULL);
  EXPECT_EQ(gps->lat, -353632610);
  EXPECT_EQ(gps->lon, 1491652300);
  EXPECT_EQ(gps->alt, 584.25f);
  EXPECT_EQ(gps->time_week, 2300);
  EXPECT_EQ(gps->satellites_visible, 12);
  EXPECT_EQ(gps->yaw, 9000);  // extension field
  // Heavily truncated payload (57 of 65 bytes): trailing fields zero-extended.
  for (const auto& v : vectors) {
    if (v["message"] == "GPS_INPUT" && v["payload_len"] == 1) {
      const auto z = parse_all(from_hex(v["hex"].get<std::string>())).at(0).as<GpsInput>();
      ASSERT_TRUE(z);
      EXPECT_EQ(z->lat, 0);
      EXPECT_EQ(z->yaw, 0);
      EXPECT_EQ(z->satellites_visible, 0);
    }
    if (v["message"] == "STATUSTEXT" && v["payload_len"] == 54) {
      const auto st = parse_all(from_hex(v["hex"].get<std::string>())).at(0).as<Statustext>();
      ASSERT_TRUE(st);
      EXPECT_EQ(st->id, v["fields"]["id"].get<int>());
      EXPECT_EQ(st->chunk_seq, v["fields"]["chunk_seq"].get<int>());
      EXPECT_EQ(std::string(st->text.data(), 50), v["fields"]["text"].get<std::string>());
    }
    if (v["message"] == "COMMAND_LONG" && v["fields"]["command"] == enums::MAV_CMD_USER_1) {
      const auto c = parse_all(from_hex(v["hex"].get<std::string>())).at(0).as<CommandLong>();
      ASSERT_TRUE(c);
      EXPECT_EQ(c->param5, static_cast<float>(v["fields"]["param5"].get<double>()));
      EXPECT_EQ(c->param6, static_cast<float>(v["fields"]["param6"].get<double>()));
    }
  }
}

TEST(MavlinkParser, RecoversEveryFrameFromGarbageInAnyChunking) {
  LOAD_OR_SKIP(vectors, "mavlink2_vectors.json");
  std::mt19937 rng(1234);
  std::vector<uint8_t> stream;
  std::vector<std::string> expected;
  for (int round = 0; round < 5; ++round)
    for (const auto& v : vectors) {
      // Garbage rich in start bytes, to provoke false starts.
      const int n = std::uniform_int_distribution<int>(0, 40)(rng);
      for (int i = 0; i < n; ++i) {
        const int r = std::uniform_int_distribution<int>(0, 9)(rng);
        stream.push_back(r < 2 ? kMagicV2 : r < 3 ? kMagicV1 : static_cast<uint8_t>(rng()));
      }
      const auto b = from_hex(v["hex"].get<std::string>());
      stream.insert(stream.end(), b.begin(), b.end());
      expected.push_back(v["hex"].get<std::string>());
    }
  // Garbage can, very rarely, hide a real frame's start inside a bogus long "frame" that then fails
  // its CRC; the resync restarts one byte later, so nothing is lost. Check exact recovery for
  // three chunkings: all at once, byte by byte, random pieces.
  for (int mode = 0; mode < 3; ++mode) {
    Parser p;
    std::vector<std::string> got;
    auto sink = [&](const Frame& f) { got.push_back(to_hex(f.bytes())); };
    if (mode == 0) {
      p.push(stream, sink);
      p.flush(sink);
    } else {
      std::size_t i = 0;
      while (i < stream.size()) {
        const std::size_t n = mode == 1 ? 1 : std::min<std::size_t>(stream.size() - i, std::uniform_int_distribution<int>(1, 300)(rng));
        p.push(std::span<const uint8_t>(stream.data() + i, n), sink);
        i += n;
      }
      p.flush(sink);
    }
    // A garbage run can by chance form a valid frame only with probability ~2^-16 per false start;
    // with this seed it does not: exact equality.
    EXPECT_EQ(got, expected) << "mode " << mode;
    const auto& c = p.counters();
    EXPECT_EQ(c.frames, expected.size());
    EXPECT_EQ(c.bytes_in, stream.size());
    EXPECT_GT(c.garbage_bytes, 0u);
    EXPECT_GT(c.bad_crc + c.unknown_msgid + c.bad_incompat, 0u);
    EXPECT_EQ(p.buffered(), 0u);
  }
}

TEST(MavlinkParser, FlushReleasesFramesStuckBehindAFalseStart) {
  Heartbeat hb;
  hb.type = 1;
  const auto f = encode(hb, {1, 1, 1});
  // A v1 start byte whose "length" claims 253 bytes: without more input the real frame waits.
  std::vector<uint8_t> stream{kMagicV1};
  stream.insert(stream.end(), f.bytes().begin(), f.bytes().end());
  Parser p;
  int frames = 0;
  p.push(stream, [&](const Frame&) { ++frames; });
  EXPECT_EQ(frames, 0);
  p.flush([&](const Frame&) { ++frames; });
  EXPECT_EQ(frames, 1);
  EXPECT_EQ(p.buffered(), 0u);
}

TEST(MavlinkParser, CountsEachKindOfBadFrame) {
  Parser p;
  int frames = 0;
  auto sink = [&](const Frame&) { ++frames; };
  // Unknown message id 0xABCDEF.
  const std::vector<uint8_t> unknown{0xFD, 1, 0, 0, 0, 1, 1, 0xEF, 0xCD, 0xAB, 0x00, 0x12, 0x34};
  p.push(unknown, sink);
  EXPECT_EQ(p.counters().unknown_msgid, 1u);
  // An incompat flag we do not know (0x02) must be dropped.
  Heartbeat hb;
  hb.type = 1;
  hb.autopilot = 3;
  auto f = encode(hb, {0, 1, 1});
  auto bad_incompat = std::vector<uint8_t>(f.bytes().begin(), f.bytes().end());
  bad_incompat[2] = 0x02;
  p.push(bad_incompat, sink);
  EXPECT_EQ(p.counters().bad_incompat, 1u);
  // Payload longer than HEARTBEAT allows, with a valid CRC.
  std::vector<uint8_t> long_payload(20, 0x11);
  auto fl = encode_v2({0, 1, 1}, Heartbeat::kId, Heartbeat::kCrcExtra, long_payload);
  p.push(fl.bytes(), sink);
  EXPECT_EQ(p.counters().bad_length, 1u);
  // Corrupted CRC.
  auto corrupt = std::vector<uint8_t>(f.bytes().begin(), f.bytes().end());
  corrupt.back() ^= 0xFF;
  p.push(corrupt, sink);
  EXPECT_EQ(p.counters().bad_crc, 1u);
  EXPECT_EQ(frames, 0);
  // And a good one still gets through afterwards.
  p.push(f.bytes(), sink);
  EXPECT_EQ(frames, 1);
  EXPECT_EQ(p.counters().frames, 1u);
}

TEST(MavlinkParser, ResetDropsAPartialFrame) {
  Heartbeat hb;
  hb.type = 1;
  auto f = encode(hb, {3, 1, 1});
  Parser p;
  int frames = 0;
  p.push(f.bytes().first(10), [&](const Frame&) { ++frames; });
  EXPECT_EQ(p.buffered(), 10u);
  p.reset();
  EXPECT_EQ(p.buffered(), 0u);
  p.push(f.bytes(), [&](const Frame&) { ++frames; });
  EXPECT_EQ(frames, 1);
}

TEST(MavlinkJson, FrameToJsonHasTheDumpShape) {
  GpsInput g;
  g.lat = 467000000;
  g.lon = 102000000;
  g.alt = 1650.5f;
  g.fix_type = 3;
  g.satellites_visible = 8;
  const auto f = parse_all(encode(g, {7, 1, 191}).bytes()).at(0);
  const auto j = frame_to_json(f, 1700000000000000ULL);
  const std::string line = dump_line(j);
  EXPECT_EQ(line.rfind("{\"t_us\":1700000000000000,\"sysid\":1,\"compid\":191,\"seq\":7,\"msgid\":232,\"name\":\"GPS_INPUT\","
                       "\"signed\":false,\"fields\":{\"time_usec\":0,\"gps_id\":0,",
                       0),
            0u)
      << line;
  EXPECT_EQ(j["fields"]["alt"].get<double>(), 1650.5);
  EXPECT_TRUE(j["fields"]["lat"].is_number_integer());
  EXPECT_TRUE(j["fields"]["alt"].is_number_float());
  // Char arrays are strings; odd bytes never break the JSON.
  Statustext st;
  st.severity = 4;
  st.text[0] = 'o';
  st.text[1] = static_cast<char>(0xFF);
  const auto js = frame_to_json(parse_all(encode(st, {0, 1, 191}).bytes()).at(0));
  EXPECT_EQ(js["fields"]["text"].get<std::string>(), "o\xC3\xBF");
  EXPECT_NO_THROW(dump_line(js));
}

TEST(MavlinkJson, EncodeFieldsRejectsBadInputWithTheFieldName) {
  const MessageInfo* mi = find_message("GPS_INPUT");
  ASSERT_NE(mi, nullptr);
  try {
    encode_fields(*mi, json{{"latitude", 1}});
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("latitude"), std::string::npos);
  }
  EXPECT_THROW(encode_fields(*mi, json{{"fix_type", 300}}), std::invalid_argument);
  EXPECT_THROW(encode_fields(*mi, json{{"lat", "north"}}), std::invalid_argument);
  EXPECT_THROW(encode_fields(*find_message("STATUSTEXT"), json{{"text", std::string(51, 'x')}}), std::invalid_argument);
}

TEST(MavlinkSigning, KeyParsingErrorsAreActionable) {
  EXPECT_THROW(SigningKey::from_hex("abcd"), std::invalid_argument);
  EXPECT_THROW(SigningKey::from_hex(std::string(63, '0') + "g"), std::invalid_argument);
  EXPECT_EQ(signing_timestamp_from_unix_us(1420070400ULL * 1000000ULL + 20), 2u);
  EXPECT_EQ(signing_timestamp_from_unix_us(0), 0u);
}

TEST(MavlinkTlog, ReaderRoundTripAndResyncAfterCorruption) {
  std::vector<uint8_t> file;
  std::vector<uint64_t> stamps;
  std::vector<std::size_t> offsets;
  for (int i = 0; i < 20; ++i) {
    offsets.push_back(file.size());
    Attitude a;
    a.time_boot_ms = static_cast<uint32_t>(1000 + i * 20);
    a.roll = 0.01f * static_cast<float>(i);
    const auto f = encode(a, {static_cast<uint8_t>(i), 1, 1});
    const uint64_t t = 1700000000000000ULL + static_cast<uint64_t>(i) * 20000ULL;
    const auto s = tlog_stamp(t);
    file.insert(file.end(), s.begin(), s.end());
    file.insert(file.end(), f.bytes().begin(), f.bytes().end());
    stamps.push_back(t);
  }
  EXPECT_EQ(file[0], 0x00);  // big-endian stamp: most significant byte first
  EXPECT_EQ(file[7], static_cast<uint8_t>(stamps[0] & 0xFF));
  {
    TlogReader r;
    std::vector<uint64_t> got;
    r.push(file, [&](uint64_t t, const Frame& f) {
      got.push_back(t);
      EXPECT_EQ(f.msgid, Attitude::kId);
    });
    r.finish([&](uint64_t, const Frame&) { ADD_FAILURE() << "nothing left"; });
    EXPECT_EQ(got, stamps);
    EXPECT_EQ(r.counters().garbage_bytes, 0u);
  }
  // Corrupt record 5's frame (one payload byte): that record is lost, all others survive.
  auto bad = file;
  bad[offsets[5] + 8 + 12] ^= 0x40;
  TlogReader r;
  std::vector<uint64_t> got;
  for (std::size_t i = 0; i < bad.size(); i += 7)
    r.push(std::span<const uint8_t>(bad.data() + i, std::min<std::size_t>(7, bad.size() - i)),
           [&](uint64_t t, const Frame&) { got.push_back(t); });
  r.finish([&](uint64_t t, const Frame&) { got.push_back(t); });
  auto want = stamps;
  want.erase(want.begin() + 5);
  EXPECT_EQ(got, want);
  EXPECT_GE(r.counters().bad_crc, 1u);
}

// The flight-controller edge: GPS time, GPS_INPUT validation and content, the timer loop,
// commands, STATUSTEXT chunking and rate limiting, autopilot tracking, stream requests, clock
// offset, sensor ingest, the GPS_INPUT policy, and FcLink end to end against an in-process peer.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <map>
#include <mutex>
#include <random>
#include <thread>

#include "fc/autopilot_tracker.hpp"
#include "fc/boot_clock.hpp"
#include "fc/commands.hpp"
#include "fc/fc_link.hpp"
#include "fc/gps_input.hpp"
#include "fc/gps_time.hpp"
#include "fc/ingest.hpp"
#include "fc/latest_value.hpp"
#include "fc/statustext.hpp"
#include "fc/stream_requests.hpp"
#include "link/udp_transport.hpp"
#include "mavlink/parser.hpp"
#include "service/gps_mapping.hpp"

using namespace orthonav;
using namespace orthonav::fc;
using namespace orthonav::mavlink::enums;
using namespace std::chrono_literals;

namespace {

TimeSample fixed_time(int64_t unix_us, double mono_s = 1000.0) {
  TimeSample t;
  t.wall = std::chrono::system_clock::time_point(std::chrono::microseconds(unix_us));
  t.mono = std::chrono::steady_clock::time_point(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(mono_s)));
  return t;
}

GpsOutput good_output() {
  GpsOutput o;
  o.lat_deg = 46.7012345;
  o.lon_deg = 10.2054321;
  o.alt_msl_m = 2012.5;
  o.horiz_accuracy_m = 15.0;
  o.hdop = 3.0;
  o.fix_type = 3;
  o.satellites_visible = 12;
  o.vn_mps = 20.0;
  o.ve_mps = -5.0;
  o.speed_accuracy_mps = 0.8;
  return o;
}

mavlink::Frame frame_of(const mavlink::EncodedFrame& e) {
  mavlink::Parser p;
  std::optional<mavlink::Frame> out;
  p.push(e.bytes(), [&](const mavlink::Frame& f) { out = f; });
  EXPECT_TRUE(out);
  return out.value_or(mavlink::Frame{});
}

}  // namespace

TEST(FcGpsTime, WeekAndMillisecondsFromUnixTime) {
  // 2023-11-14T22:13:20Z = Unix 1700000000: GPS seconds 1700000000 - 315964800 + 18 = 1384035218
  // = week 2288 (2288 * 604800 = 1383782400) + 252818 s.
  const auto t = gps_time_from_unix_us(1700000000LL * 1000000);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->week, 2288);
  EXPECT_EQ(t->ms_of_week, 252818000u);
  // The GPS epoch itself (UTC is 18 s behind GPS time now, so Unix epoch-18 s maps to week 0, 0 ms).
  const auto e = gps_time_from_unix_us((kGpsEpochUnixS - 18) * 1000000);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->week, 0);
  EXPECT_EQ(e->ms_of_week, 0u);
  // A week boundary and millisecond resolution.
  const int64_t week_start_us = (kGpsEpochUnixS - 18 + 2300LL * 604800) * 1000000;
  EXPECT_EQ(gps_time_from_unix_us(week_start_us - 1000)->week, 2299);
  EXPECT_EQ(gps_time_from_unix_us(week_start_us - 1000)->ms_of_week, 604799999u);
  EXPECT_EQ(gps_time_from_unix_us(week_start_us + 250999)->ms_of_week, 250u);
  EXPECT_FALSE(gps_time_from_unix_us(0));  // clock never set
  EXPECT_EQ(gps_time_from_unix_us(1700000000LL * 1000000, 0)->ms_of_week, 252800000u);
}

TEST(FcGpsInput, RefusesEveryKindOfWildEstimate) {
  const GpsInputConfig cfg;
  EXPECT_EQ(validate(good_output(), cfg), GpsDrop::kNone);
  auto with = [](auto change) {
    GpsOutput o = good_output();
    change(o);
    return o;
  };
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.lat_deg = NAN; }), cfg), GpsDrop::kPosition);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.lat_deg = 90.5; }), cfg), GpsDrop::kPosition);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.lon_deg = -180.01; }), cfg), GpsDrop::kPosition);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.lon_deg = INFINITY; }), cfg), GpsDrop::kPosition);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.lat_deg = 0; o.lon_deg = 0; }), cfg), GpsDrop::kPosition);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.alt_msl_m = 2012500.0; }), cfg), GpsDrop::kAltitude);  // mm by mistake
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.alt_msl_m = NAN; }), cfg), GpsDrop::kAltitude);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.vn_mps = 2000.0; }), cfg), GpsDrop::kVelocity);  // cm/s by mistake
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.ve_mps.reset(); }), cfg), GpsDrop::kVelocity);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.vd_mps = NAN; }), cfg), GpsDrop::kVelocity);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.vn_mps = 120; o.ve_mps = 120; }), cfg), GpsDrop::kVelocity);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.horiz_accuracy_m = 0.0; }), cfg), GpsDrop::kAccuracy);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.horiz_accuracy_m = -3.0; }), cfg), GpsDrop::kAccuracy);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.horiz_accuracy_m = NAN; }), cfg), GpsDrop::kAccuracy);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.vert_accuracy_m = -1.0; }), cfg), GpsDrop::kAccuracy);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.speed_accuracy_mps = NAN; }), cfg), GpsDrop::kAccuracy);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.hdop = 0.0; }), cfg), GpsDrop::kDop);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.hdop = 150.0; }), cfg), GpsDrop::kDop);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.vdop = NAN; }), cfg), GpsDrop::kDop);
  EXPECT_EQ(validate(with([](GpsOutput& o) { o.fix_type = 9; }), cfg), GpsDrop::kFixType);
}

TEST(FcGpsInput, MessageCarriesTheEstimateInArduPilotUnits) {
  GpsInputConfig cfg;
  cfg.gps_id = 0;
  const auto now = fixed_time(1700000000LL * 1000000 + 123456);
  const auto m = build_gps_input(good_output(), cfg, now);
  EXPECT_EQ(m.time_usec, 1700000000123456ULL);
  EXPECT_EQ(m.time_week, 2288);
  EXPECT_EQ(m.time_week_ms, 252818123u);
  EXPECT_EQ(m.gps_id, 0);
  EXPECT_EQ(m.lat, 467012345);
  EXPECT_EQ(m.lon, 102054321);
  EXPECT_EQ(m.alt, 2012.5f);  // metres MSL, float
  EXPECT_EQ(m.hdop, 3.0f);
  EXPECT_EQ(m.vn, 20.0f);
  EXPECT_EQ(m.ve, -5.0f);
  EXPECT_EQ(m.horiz_accuracy, 15.0f);
  EXPECT_EQ(m.speed_accuracy, 0.8f);
  EXPECT_EQ(m.fix_type, 3);
  EXPECT_EQ(m.satellites_visible, 12);
  EXPECT_EQ(m.yaw, 0);  // not provided
  // Not provided: vdop, vd, vertical accuracy. Never ignored: hdop, horizontal accuracy, velocity.
  EXPECT_EQ(m.ignore_flags, GPS_INPUT_IGNORE_FLAG_VDOP | GPS_INPUT_IGNORE_FLAG_VEL_VERT |
                                GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY);
  GpsOutput bare = good_output();
  bare.vn_mps.reset();
  bare.ve_mps.reset();
  bare.vd_mps = 1.0;  // vd without horizontal velocity is not used by ArduPilot
  bare.speed_accuracy_mps.reset();
  const auto b = build_gps_input(bare, cfg, now);
  EXPECT_EQ(b.ignore_flags, GPS_INPUT_IGNORE_FLAG_VDOP | GPS_INPUT_IGNORE_FLAG_VEL_HORIZ | GPS_INPUT_IGNORE_FLAG_VEL_VERT |
                                GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY | GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY);
  EXPECT_EQ(b.ignore_flags & GPS_INPUT_IGNORE_FLAG_HDOP, 0u);
  EXPECT_EQ(b.ignore_flags & GPS_INPUT_IGNORE_FLAG_HORIZONTAL_ACCURACY, 0u);
  GpsOutput neg = good_output();
  neg.lat_deg = -35.36326104;
  neg.lon_deg = -179.99999996;
  const auto n = build_gps_input(neg, cfg, now);
  EXPECT_EQ(n.lat, -353632610);
  EXPECT_EQ(n.lon, -1800000000);
}

TEST(FcGpsInputLoop, SendsAtTheConfiguredRateAndSurvivesABadProvider) {
  EXPECT_THROW(GpsInputLoop({.rate_hz = 4.0}, [](auto&) { return std::nullopt; }, [](auto&) { return true; }),
               std::invalid_argument);
  EXPECT_THROW(GpsInputLoop({.rate_hz = 11.0}, [](auto&) { return std::nullopt; }, [](auto&) { return true; }),
               std::invalid_argument);
  std::atomic<int> mode{0};  // 0 good, 1 none, 2 throws, 3 wild
  std::atomic<int> sent{0};
  std::vector<mavlink::GpsInput> msgs;
  std::mutex m;
  GpsInputLoop loop(
      {.rate_hz = 10.0},
      [&](const TimeSample&) -> std::optional<GpsOutput> {
        switch (mode.load()) {
          case 1: return std::nullopt;
          case 2: throw std::runtime_error("estimator bug");
          case 3: { auto o = good_output(); o.lat_deg = NAN; return o; }
          default: return good_output();
        }
      },
      [&](const mavlink::GpsInput& g) {
        std::lock_guard l(m);
        msgs.push_back(g);
        ++sent;
        return true;
      });
  loop.start();
  std::this_thread::sleep_for(1050ms);
  const int first = sent.load();
  mode = 1;
  std::this_thread::sleep_for(350ms);
  mode = 2;
  std::this_thread::sleep_for(350ms);
  mode = 3;
  std::this_thread::sleep_for(350ms);
  const int during_bad = sent.load() - first;
  mode = 0;
  std::this_thread::sleep_for(550ms);
  loop.stop();
  const auto s = loop.stats();
  EXPECT_GE(first, 9);
  EXPECT_LE(first, 11);
  EXPECT_LE(during_bad, 1);  // at most the tick that raced the mode change
  EXPECT_GE(s.no_estimate, 2u);
  EXPECT_GE(s.provider_errors, 2u);
  EXPECT_GE(s.dropped_by_reason[static_cast<std::size_t>(GpsDrop::kPosition)], 2u);
  EXPECT_GE(sent.load() - first - during_bad, 4);  // resumed
  EXPECT_EQ(s.sent, static_cast<uint64_t>(sent.load()));
  EXPECT_NEAR(s.gap_p50_ms, 100.0, 15.0);
  EXPECT_LT(s.gap_max_ms, 200.0);
  EXPECT_EQ(s.gaps_over_200ms, 0u);
  std::lock_guard l(m);
  for (const auto& g : msgs) EXPECT_EQ(g.lat, 467012345);  // nothing wild ever went out
}

TEST(FcCommands, HintAcceptedDeniedUnsupportedOrIgnored) {
  mavlink::CommandLong c;
  c.command = MAV_CMD_USER_1;
  c.target_system = 1;
  c.target_component = 191;
  c.param5 = 46.5f;
  c.param6 = 10.25f;
  auto out = handle_command(c, 255, 190, 1, 191, 12.0);
  EXPECT_EQ(out.verdict, CommandVerdict::kAccepted);
  ASSERT_TRUE(out.hint);
  EXPECT_EQ(out.hint->lat_deg, 46.5);
  EXPECT_EQ(out.hint->lon_deg, 10.25);
  EXPECT_EQ(out.hint->t_s, 12.0);
  ASSERT_TRUE(out.ack);
  EXPECT_EQ(out.ack->command, MAV_CMD_USER_1);
  EXPECT_EQ(out.ack->result, MAV_RESULT_ACCEPTED);
  EXPECT_EQ(out.ack->target_system, 255);
  EXPECT_EQ(out.ack->target_component, 190);

  for (auto [lat, lon] : std::vector<std::pair<float, float>>{{NAN, 10.f}, {46.f, INFINITY}, {91.f, 10.f}, {46.f, -181.f}, {0.f, 0.f}}) {
    c.param5 = lat;
    c.param6 = lon;
    out = handle_command(c, 255, 190, 1, 191, 0);
    EXPECT_EQ(out.verdict, CommandVerdict::kDenied) << lat << "," << lon;
    EXPECT_FALSE(out.hint);
    ASSERT_TRUE(out.ack);
    EXPECT_EQ(out.ack->result, MAV_RESULT_DENIED);
  }
  c.param5 = 46.5f;
  c.param6 = 10.25f;
  c.target_component = 0;  // broadcast hint: ours
  EXPECT_EQ(handle_command(c, 255, 190, 1, 191, 0).verdict, CommandVerdict::kAccepted);
  c.target_system = 0;
  EXPECT_EQ(handle_command(c, 255, 190, 1, 191, 0).verdict, CommandVerdict::kAccepted);
  c.target_system = 2;  // another vehicle
  EXPECT_EQ(handle_command(c, 255, 190, 1, 191, 0).verdict, CommandVerdict::kNotForUs);
  c.target_system = 1;
  c.target_component = 1;  // the autopilot's
  const auto not_ours = handle_command(c, 255, 190, 1, 191, 0);
  EXPECT_EQ(not_ours.verdict, CommandVerdict::kNotForUs);
  EXPECT_FALSE(not_ours.ack);

  c.command = MAV_CMD_DO_SET_MODE;
  c.target_component = 191;
  out = handle_command(c, 255, 190, 1, 191, 0);
  EXPECT_EQ(out.verdict, CommandVerdict::kUnsupported);
  ASSERT_TRUE(out.ack);
  EXPECT_EQ(out.ack->result, MAV_RESULT_UNSUPPORTED);
  EXPECT_EQ(out.ack->command, MAV_CMD_DO_SET_MODE);
  c.target_component = 0;  // broadcast: someone else's business, no ACK from us
  out = handle_command(c, 255, 190, 1, 191, 0);
  EXPECT_EQ(out.verdict, CommandVerdict::kIgnored);
  EXPECT_FALSE(out.ack);
}

TEST(FcStatusText, ChunksLongTextsWithIdAndSequence) {
  const std::string text = std::string(50, 'a') + std::string(50, 'b') + "tail";
  const auto chunks = chunk_statustext(MAV_SEVERITY_WARNING, text, 7);
  ASSERT_EQ(chunks.size(), 3u);
  std::string joined;
  for (std::size_t i = 0; i < chunks.size(); ++i) {
    EXPECT_EQ(chunks[i].id, 7);
    EXPECT_EQ(chunks[i].chunk_seq, i);
    EXPECT_EQ(chunks[i].severity, MAV_SEVERITY_WARNING);
    joined += std::string(chunks[i].text.data(), strnlen(chunks[i].text.data(), 50));
  }
  EXPECT_EQ(joined, text);
  EXPECT_EQ(chunks[2].text[4], '\0');  // the receiver sees where it ends
  const auto exact = chunk_statustext(MAV_SEVERITY_INFO, std::string(100, 'x'), 9);
  ASSERT_EQ(exact.size(), 3u);
  EXPECT_EQ(exact[2].text[0], '\0');  // empty terminator chunk
  const auto one = chunk_statustext(MAV_SEVERITY_INFO, "short", 9);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].id, 0);  // single chunk: id 0
  EXPECT_EQ(one[0].chunk_seq, 0);
}

TEST(FcStatusText, RateLimitedDeduplicatedAndMostSevereFirst) {
  StatusTextOutbox box({.frames_per_s = 2.0, .burst_frames = 4.0, .duplicate_window_s = 10.0, .queue_max = 8});
  for (int i = 0; i < 12; ++i) box.post(MAV_SEVERITY_INFO, "info " + std::to_string(i), 0.0);
  EXPECT_TRUE(box.post(MAV_SEVERITY_CRITICAL, "critical", 0.0));
  EXPECT_FALSE(box.post(MAV_SEVERITY_CRITICAL, "critical", 1.0));  // duplicate within 10 s
  auto out = box.drain(0.0);
  ASSERT_EQ(out.size(), 4u);  // the burst
  EXPECT_EQ(std::string(out[0].text.data()), "critical");
  EXPECT_EQ(std::string(out[1].text.data()), "info 0");
  EXPECT_TRUE(box.drain(0.1).empty());
  EXPECT_EQ(box.drain(1.1).size(), 2u);  // 2 frames per second afterwards
  // Over 10 s at most burst + 2/s frames ever leave.
  std::size_t total = 0;
  for (double t = 1.2; t < 11.0; t += 0.05) total += box.drain(t).size();
  EXPECT_LE(total, 20u);
  const auto st = box.stats();
  EXPECT_EQ(st.suppressed_duplicates, 1u);
  EXPECT_EQ(st.dropped_queue_full, 5u);  // 13 posted into a queue of 8
  EXPECT_TRUE(box.post(MAV_SEVERITY_CRITICAL, "critical", 20.0));  // after the window it may repeat
  // Garbage characters are made printable; overlong texts are cut.
  StatusTextOutbox b2;
  b2.post(MAV_SEVERITY_ERROR, std::string("bad\x01\xff") + std::string(300, 'z'), 0.0);
  const auto frames = b2.drain(0.0);
  ASSERT_EQ(frames.size(), 5u);
  EXPECT_EQ(std::string(frames[0].text.data(), 5), "bad??");
  EXPECT_EQ(b2.stats().truncated, 1u);
}

TEST(FcAutopilotTracker, FindsLosesAndRegainsTheAutopilot) {
  AutopilotTracker t(3.0);
  mavlink::Heartbeat gcs;
  gcs.type = MAV_TYPE_GCS;
  gcs.autopilot = MAV_AUTOPILOT_INVALID;
  EXPECT_EQ(t.on_heartbeat(255, 190, gcs, 0.0), AutopilotEvent::kNone);
  mavlink::Heartbeat companion;
  companion.type = MAV_TYPE_ONBOARD_CONTROLLER;
  companion.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA;
  EXPECT_EQ(t.on_heartbeat(1, 191, companion, 0.0), AutopilotEvent::kNone);
  mavlink::Heartbeat ap;
  ap.type = MAV_TYPE_FIXED_WING;
  ap.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA;
  EXPECT_EQ(t.on_heartbeat(1, 1, ap, 1.0), AutopilotEvent::kFound);
  EXPECT_TRUE(t.alive());
  EXPECT_TRUE(t.is_from_autopilot(1, 1));
  EXPECT_EQ(t.on_heartbeat(2, 1, ap, 1.5), AutopilotEvent::kNone);  // another one while ours is alive
  EXPECT_EQ(t.poll(3.9), AutopilotEvent::kNone);
  EXPECT_EQ(t.poll(4.1), AutopilotEvent::kLost);
  EXPECT_EQ(t.poll(4.2), AutopilotEvent::kNone);  // reported once
  EXPECT_FALSE(t.alive());
  EXPECT_EQ(t.on_heartbeat(1, 1, ap, 9.0), AutopilotEvent::kRegained);
  EXPECT_EQ(t.losses(), 1u);
  AutopilotTracker only2(3.0, 2);
  EXPECT_EQ(only2.on_heartbeat(1, 1, ap, 0.0), AutopilotEvent::kNone);
  EXPECT_EQ(only2.on_heartbeat(2, 1, ap, 0.0), AutopilotEvent::kFound);
}

TEST(FcStreamRequests, IntervalsThenAlternativeThenDataStreamFallback) {
  StreamRequester r({{mavlink::HighresImu::kId, 100.0, MAV_DATA_STREAM_RAW_SENSORS, mavlink::RawImu::kId},
                     {mavlink::Attitude::kId, 50.0, MAV_DATA_STREAM_EXTRA1, 0}});
  EXPECT_TRUE(r.poll(0.0, 1, 1).empty());  // not started until the autopilot is found
  r.restart(0.0);
  auto out = r.poll(0.0, 1, 1);
  ASSERT_EQ(out.size(), 1u);  // one command in flight at a time
  auto c = std::get<mavlink::CommandLong>(out[0]);
  EXPECT_EQ(c.command, MAV_CMD_SET_MESSAGE_INTERVAL);
  EXPECT_EQ(c.param1, static_cast<float>(mavlink::HighresImu::kId));
  EXPECT_EQ(c.param2, 10000.0f);  // us
  EXPECT_EQ(c.target_system, 1);
  EXPECT_EQ(c.target_component, 1);
  EXPECT_TRUE(r.poll(0.2, 1, 1).empty());
  mavlink::CommandAck nack;
  nack.command = MAV_CMD_SET_MESSAGE_INTERVAL;
  nack.result = MAV_RESULT_UNSUPPORTED;
  r.on_ack(nack, 0.3);
  out = r.poll(0.3, 1, 1);  // the alternative message
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(std::get<mavlink::CommandLong>(out[0]).param1, static_cast<float>(mavlink::RawImu::kId));
  r.on_ack(nack, 0.4);
  // Refused again: REQUEST_DATA_STREAM for RAW_SENSORS; and ATTITUDE's interval request may go out.
  out = r.poll(0.4, 1, 1);
  int rds = 0, cmds = 0;
  for (auto& o : out) {
    if (auto* d = std::get_if<mavlink::RequestDataStream>(&o)) {
      ++rds;
      EXPECT_EQ(d->req_stream_id, MAV_DATA_STREAM_RAW_SENSORS);
      EXPECT_EQ(d->req_message_rate, 50);  // ArduPilot caps stream rates at 50 Hz
      EXPECT_EQ(d->start_stop, 1);
    } else {
      ++cmds;
      EXPECT_EQ(std::get<mavlink::CommandLong>(o).param1, static_cast<float>(mavlink::Attitude::kId));
    }
  }
  EXPECT_EQ(rds, 1);
  EXPECT_EQ(cmds, 1);
  mavlink::CommandAck ok;
  ok.command = MAV_CMD_SET_MESSAGE_INTERVAL;
  ok.result = MAV_RESULT_ACCEPTED;
  r.on_ack(ok, 0.5);
  for (double t = 0.6; t < 5.0; t += 0.1) {
    r.on_message(mavlink::Attitude::kId, t);
    r.on_message(mavlink::RawImu::kId, t);
    r.poll(t, 1, 1);
  }
  auto st = r.stats();
  EXPECT_EQ(st.accepted, 1u);
  EXPECT_EQ(st.refused, 2u);
  EXPECT_EQ(st.data_stream_requests, 3u);  // no ACK for it: sent three times
  // No ACK at all: three attempts, then the fallback.
  StreamRequester silent({{mavlink::Attitude::kId, 50.0, MAV_DATA_STREAM_EXTRA1, 0}});
  silent.restart(0.0);
  int interval_cmds = 0, fallback = 0;
  for (double t = 0.0; t < 6.0; t += 0.05)
    for (auto& o : silent.poll(t, 1, 1)) (std::holds_alternative<mavlink::CommandLong>(o) ? interval_cmds : fallback)++;
  EXPECT_EQ(interval_cmds, 3);
  EXPECT_EQ(fallback, 3);
  EXPECT_EQ(silent.stats().timeouts, 3u);
}

TEST(FcStreamRequests, AcceptedButQuietStreamIsAskedForAgain) {
  StreamRequester r({{mavlink::Attitude::kId, 50.0, MAV_DATA_STREAM_EXTRA1, 0}}, 1.0, 3, 5.0);
  r.restart(0.0);
  ASSERT_EQ(r.poll(0.0, 1, 1).size(), 1u);
  mavlink::CommandAck ok;
  ok.command = MAV_CMD_SET_MESSAGE_INTERVAL;
  ok.result = MAV_RESULT_ACCEPTED;
  r.on_ack(ok, 0.1);
  for (double t = 0.2; t < 3.0; t += 0.1) {
    r.on_message(mavlink::Attitude::kId, t);
    EXPECT_TRUE(r.poll(t, 1, 1).empty());
  }
  // Stops arriving at 3 s; after 5 s of silence the request goes out again (here: the fallback).
  std::size_t n = 0;
  for (double t = 3.0; t < 9.0; t += 0.1) n += r.poll(t, 1, 1).size();
  EXPECT_GE(n, 1u);
  EXPECT_EQ(r.stats().re_requests, 1u);
}

TEST(FcBootClock, OffsetIsTheDelayFreeMinimumAndResetsOnReboot) {
  BootClockOffset c;
  std::mt19937 rng(7);
  std::exponential_distribution<double> delay(1.0 / 0.015);  // 15 ms mean transport jitter
  const double true_offset = 5000.0;                          // our clock = boot + 5000 s
  for (int i = 0; i < 2000; ++i) {
    const double boot = 10.0 + i * 0.01;
    EXPECT_FALSE(c.add(boot, boot + true_offset + 0.001 + delay(rng)));
  }
  ASSERT_TRUE(c.offset_s());
  EXPECT_NEAR(*c.offset_s(), true_offset + 0.001, 0.002);
  EXPECT_NEAR(*c.to_local_t_s(20.0), 5020.001, 0.002);
  // A single huge delay does not move it.
  c.add(30.0, 30.0 + true_offset + 2.0);
  EXPECT_NEAR(*c.offset_s(), true_offset + 0.001, 0.002);
  // Reboot: boot time restarts near zero.
  EXPECT_TRUE(c.add(0.5, 30.0 + true_offset));
  EXPECT_EQ(c.resets(), 1u);
  EXPECT_NEAR(*c.offset_s(), 29.5 + true_offset, 1e-9);
}

TEST(FcIngest, ConvertsUnitsPrefersHighresAndDropsBrokenSamples) {
  std::vector<ImuSample> imu;
  std::vector<AttitudeSample> att;
  std::vector<AltitudeSample> alt;
  std::vector<AutopilotFix> fixes;
  IngestCallbacks cb;
  cb.on_imu = [&](const ImuSample& s) { imu.push_back(s); };
  cb.on_attitude = [&](const AttitudeSample& s) { att.push_back(s); };
  cb.on_altitude = [&](const AltitudeSample& s) { alt.push_back(s); };
  cb.on_fix = [&](const AutopilotFix& f) { fixes.push_back(f); };
  SensorIngest ing(cb);
  const auto at = fixed_time(1700000000LL * 1000000, 1000.0);
  mavlink::RawImu raw;
  raw.time_usec = 20'000'000;  // 20 s after boot
  raw.xacc = 1000;             // 1 g in mG
  raw.zacc = -1000;
  raw.xgyro = 500;  // mrad/s
  ing.on_frame(frame_of(mavlink::encode(raw, {0, 1, 1})), at);
  ASSERT_EQ(imu.size(), 1u);
  EXPECT_NEAR(imu[0].accel_mps2[0], 9.80665, 1e-9);
  EXPECT_NEAR(imu[0].accel_mps2[2], -9.80665, 1e-9);
  EXPECT_NEAR(imu[0].gyro_radps[0], 0.5, 1e-12);
  EXPECT_NEAR(imu[0].t_s, 1000.0, 1e-9);  // first sample: offset = arrival - boot

  mavlink::HighresImu hr;
  hr.time_usec = 20'010'000;
  hr.xacc = 1.5f;
  hr.zgyro = 0.25f;
  ing.on_frame(frame_of(mavlink::encode(hr, {1, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.02));
  ASSERT_EQ(imu.size(), 2u);
  EXPECT_EQ(imu[1].accel_mps2[0], 1.5);
  EXPECT_EQ(imu[1].gyro_radps[2], 0.25);
  EXPECT_NEAR(imu[1].t_s, 1000.01, 1e-9);  // on our clock via the boot offset, not the arrival time
  raw.time_usec = 20'020'000;
  ing.on_frame(frame_of(mavlink::encode(raw, {2, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.03));
  EXPECT_EQ(imu.size(), 2u);  // RAW_IMU is redundant while HIGHRES_IMU flows
  hr.xacc = NAN;
  hr.time_usec = 20'030'000;
  ing.on_frame(frame_of(mavlink::encode(hr, {3, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.04));
  EXPECT_EQ(imu.size(), 2u);

  mavlink::Attitude a;
  a.time_boot_ms = 20'040;
  a.roll = 0.1f;
  a.pitch = -0.2f;
  a.yaw = 3.0f;
  ing.on_frame(frame_of(mavlink::encode(a, {4, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.05));
  ASSERT_EQ(att.size(), 1u);
  EXPECT_NEAR(att[0].t_s, 1000.04, 1e-6);
  EXPECT_FLOAT_EQ(static_cast<float>(att[0].yaw_rad), 3.0f);
  a.pitch = 7.0f;
  ing.on_frame(frame_of(mavlink::encode(a, {5, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.06));
  EXPECT_EQ(att.size(), 1u);

  mavlink::GlobalPositionInt g;
  g.time_boot_ms = 20'050;
  g.lat = 467012345;
  g.lon = 102054321;
  g.alt = 2012500;  // mm MSL
  g.vx = 2000;      // cm/s north
  g.vy = -500;
  ing.on_frame(frame_of(mavlink::encode(g, {6, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.07));
  ASSERT_EQ(alt.size(), 1u);
  EXPECT_NEAR(alt[0].alt_msl_m, 2012.5, 1e-9);
  ASSERT_EQ(fixes.size(), 1u);
  EXPECT_NEAR(fixes[0].lat_deg, 46.7012345, 1e-9);
  EXPECT_NEAR(fixes[0].v_ned_mps[0], 20.0, 1e-9);
  EXPECT_NEAR(fixes[0].v_ned_mps[1], -5.0, 1e-9);
  g.lat = g.lon = 0;  // no position yet
  ing.on_frame(frame_of(mavlink::encode(g, {7, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.08));
  EXPECT_EQ(fixes.size(), 1u);
  mavlink::GpsRawInt r;
  r.fix_type = 2;
  r.lat = 467012345;
  r.lon = 102054321;
  ing.on_frame(frame_of(mavlink::encode(r, {8, 1, 1})), fixed_time(1700000000LL * 1000000, 1000.09));
  EXPECT_EQ(fixes.size(), 1u);  // 2D fix is not a start-up position
  const auto st = ing.stats();
  EXPECT_EQ(st.imu, 2u);
  EXPECT_EQ(st.imu_redundant, 1u);
  EXPECT_EQ(st.imu_dropped, 1u);
  EXPECT_EQ(st.attitude_dropped, 1u);
  EXPECT_EQ(st.fixes_rejected, 2u);
  EXPECT_EQ(st.imu_msgid, mavlink::HighresImu::kId);
}

TEST(FcLatestValue, ConsumerOnlyEverSeesCompletePublishedValues) {
  struct V {
    uint64_t a = 0, b = 0;
  };
  LatestValue<V> lv;
  EXPECT_FALSE(lv.read());
  std::atomic<bool> done{false};
  std::thread producer([&] {
    for (uint64_t i = 1; i <= 200000; ++i) lv.publish({i, ~i});
    done = true;
  });
  uint64_t last = 0, reads = 0;
  while (!done.load() || last < 200000) {
    if (auto v = lv.read()) {
      ASSERT_EQ(v->b, ~v->a);  // never torn
      ASSERT_GE(v->a, last);   // never goes back in time
      last = v->a;
      ++reads;
    }
  }
  producer.join();
  EXPECT_EQ(last, 200000u);
  EXPECT_GT(reads, 0u);
}

TEST(ServiceGpsMapping, FilterSnapshotBecomesGpsInputFieldsUnchanged) {
  using orthonav::estimation::eskf::Confidence;
  orthonav::estimation::eskf::GpsOutputSnapshot s;
  s.valid = true;
  s.position = {46.7, 10.2, 2000.0};
  s.v_ned_mps = Eigen::Vector3d(25.0, -1.0, 0.5);
  s.horiz_accuracy_m = 14.0;
  s.vert_accuracy_m = 3.0;
  s.speed_accuracy_mps = 0.4;
  s.hdop = 2.8;
  s.vdop = 1.1;
  s.fix_type = 3;
  s.satellites_visible = 12;
  s.confidence = Confidence::kHigh;
  const auto o = orthonav::service::to_gps_output(s, false);
  ASSERT_TRUE(o);
  EXPECT_EQ(o->lat_deg, 46.7);
  EXPECT_EQ(o->lon_deg, 10.2);
  EXPECT_EQ(o->alt_msl_m, 2000.0);
  EXPECT_EQ(o->horiz_accuracy_m, 14.0);
  EXPECT_EQ(o->hdop, 2.8);
  EXPECT_EQ(o->fix_type, 3);
  EXPECT_EQ(o->satellites_visible, 12);
  ASSERT_TRUE(o->vn_mps && o->ve_mps);
  EXPECT_EQ(*o->vn_mps, 25.0);
  EXPECT_EQ(*o->ve_mps, -1.0);
  EXPECT_FALSE(o->vd_mps);  // height is the barometer's: vd is not sent unless asked for
  EXPECT_EQ(validate(*o, {}), GpsDrop::kNone);
  ASSERT_TRUE(orthonav::service::to_gps_output(s, true)->vd_mps);
  s.valid = false;  // no valid estimate: nothing to send
  EXPECT_FALSE(orthonav::service::to_gps_output(s, false));
}

// FcLink end to end over UDP against a minimal in-process autopilot: heartbeats, GPS_INPUT content
// and rate, telemetry, the hint ACK, and signing both ways.
TEST(FcLinkLoopback, ServesAnAutopilotOverUdpWithSigning) {
  const int peer = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(peer, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  socklen_t al = sizeof a;
  ::getsockname(peer, reinterpret_cast<sockaddr*>(&a), &al);
  const int port = ntohs(a.sin_port);

  const auto key = mavlink::SigningKey::from_passphrase("bench key");
  FcConfig cfg;
  cfg.signing_key = key;
  cfg.signing_link_id = 3;
  cfg.request_streams = true;
  std::atomic<int> hints{0};
  FcCallbacks cb;
  cb.on_hint = [&](const ReLocalizationHint& h) {
    EXPECT_NEAR(h.lat_deg, 46.5, 1e-5);
    ++hints;
  };
  std::atomic<int> sim_poses{0};
  std::atomic<double> sim_pose_lat{0.0}, sim_pose_yaw_rate{0.0};
  cb.ingest.on_sim_pose = [&](const SimPoseSample& p) {
    sim_pose_lat.store(p.lat_deg);
    if (p.has_body_rate) sim_pose_yaw_rate.store(p.body_rate_radps[2]);
    ++sim_poses;
  };
  FcLink fcl(cfg, std::make_unique<link::UdpTransport>(link::UdpConfig{"127.0.0.1", port, false}), cb,
             [](const TimeSample&) { return std::optional<GpsOutput>(good_output()); },
             [] { return TelemetryValues{2.0f, 31.5f, 0.0f}; });
  fcl.start();

  sockaddr_in from{};
  socklen_t fl = sizeof from;
  mavlink::Parser parser;
  mavlink::SignatureVerifier verifier(key);
  std::map<std::string, int> count;
  int unsigned_frames = 0, bad_sig = 0;
  std::vector<double> gps_t;
  std::optional<mavlink::GpsInput> gps;
  std::optional<mavlink::CommandAck> ack;
  bool sent_setup = false;
  uint64_t sig_ts = mavlink::signing_timestamp_from_unix_us(
      static_cast<uint64_t>(to_unix_us(std::chrono::system_clock::now())));
  auto send_signed = [&](const auto& msg, uint8_t seq, uint8_t sysid = 1) {
    const mavlink::SignParams sp{&key, 0, ++sig_ts};
    const auto f = mavlink::encode(msg, {seq, sysid, 1}, &sp);
    ::sendto(peer, f.data.data(), f.size, 0, reinterpret_cast<sockaddr*>(&from), fl);
  };
  const auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - t0 < 2500ms) {
    pollfd p{peer, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;
    std::array<uint8_t, 2048> buf;
    const ssize_t n = ::recvfrom(peer, buf.data(), buf.size(), 0, reinterpret_cast<sockaddr*>(&from), &fl);
    ASSERT_GT(n, 0);
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    parser.push(std::span<const uint8_t>(buf.data(), static_cast<std::size_t>(n)), [&](const mavlink::Frame& f) {
      if (!f.is_signed) ++unsigned_frames;
      else if (verifier.check(f) != mavlink::SignatureCheck::kOk) ++bad_sig;
      count[f.info->name]++;
      if (auto g = f.as<mavlink::GpsInput>()) {
        gps = g;
        gps_t.push_back(t);
      }
      if (auto k = f.as<mavlink::CommandAck>(); k && k->command == MAV_CMD_USER_1) ack = k;
      if (auto hb = f.as<mavlink::Heartbeat>()) {
        EXPECT_EQ(hb->type, MAV_TYPE_ONBOARD_CONTROLLER);
        EXPECT_EQ(hb->autopilot, MAV_AUTOPILOT_INVALID);
        EXPECT_EQ(f.compid, 191);
      }
    });
    if (!sent_setup) {
      sent_setup = true;
      mavlink::Heartbeat hb;
      hb.type = MAV_TYPE_FIXED_WING;
      hb.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA;
      hb.mavlink_version = 3;
      send_signed(hb, 0);
      mavlink::CommandLong c;
      c.command = MAV_CMD_USER_1;
      c.target_system = 1;
      c.target_component = 191;
      c.param5 = 46.5f;
      c.param6 = 10.25f;
      send_signed(c, 1);
      // An unsigned frame must be dropped when signing is on.
      const auto uf = mavlink::encode(hb, {2, 1, 1});
      ::sendto(peer, uf.data.data(), uf.size, 0, reinterpret_cast<sockaddr*>(&from), fl);
      // The true pose from our autopilot's simulator is taken; one from another system, or one with
      // a NaN attitude, is not.
      mavlink::SimState ss;
      ss.lat_int = 467000000;
      ss.lon_int = 102500000;
      ss.alt = 2000.0f;
      ss.zgyro = 0.25f;  // the true body rate (the render camera carries the pose to its exposure with it)
      send_signed(ss, 3);
      mavlink::SimState other = ss;
      other.lat_int = 100000000;
      send_signed(other, 0, 7);
      mavlink::SimState broken = ss;
      broken.roll = std::nanf("");
      send_signed(broken, 4);
    }
  }
  const auto status = fcl.status();
  fcl.stop();
  ::close(peer);

  EXPECT_EQ(unsigned_frames, 0);
  EXPECT_EQ(bad_sig, 0);
  EXPECT_GE(count["HEARTBEAT"], 2);
  EXPECT_GE(count["NAMED_VALUE_FLOAT"], 6);
  EXPECT_GE(count["COMMAND_LONG"], 1);  // a SET_MESSAGE_INTERVAL once the autopilot was found
  ASSERT_TRUE(gps);
  EXPECT_EQ(gps->lat, 467012345);
  EXPECT_EQ(gps->alt, 2012.5f);
  EXPECT_GE(gps_t.size(), 22u);
  EXPECT_LE(gps_t.size(), 27u);
  for (std::size_t i = 1; i < gps_t.size(); ++i) EXPECT_LT(gps_t[i] - gps_t[i - 1], 0.2);
  ASSERT_TRUE(ack);
  EXPECT_EQ(ack->result, MAV_RESULT_ACCEPTED);
  EXPECT_EQ(hints.load(), 1);
  EXPECT_EQ(sim_poses.load(), 1);
  EXPECT_NEAR(sim_pose_lat.load(), 46.7, 1e-9);
  EXPECT_NEAR(sim_pose_yaw_rate.load(), 0.25, 1e-7);
  EXPECT_EQ(status["ingest"]["sim_pose_dropped"], 1);
  EXPECT_GE(status["autopilot"]["frames_from_others"].get<int>(), 1);  // counted, not used
  EXPECT_EQ(status["signing"]["unsigned_dropped"], 1);
  EXPECT_EQ(status["autopilot"]["alive"], true);
  EXPECT_EQ(status["commands"]["hints_accepted"], 1);
}

// UDP listen mode: once the autopilot is heard, GPS_INPUT goes to it only, even when a ground
// station on the same port is the latest sender.
TEST(FcLinkLoopback, UdpListenPinsRepliesToTheAutopilot) {
  FcConfig cfg;
  cfg.request_streams = false;
  auto transport = std::make_unique<link::UdpTransport>(link::UdpConfig{"127.0.0.1", 0, true});
  link::UdpTransport* udp = transport.get();
  FcLink fcl(cfg, std::move(transport), {}, [](const TimeSample&) { return std::optional<GpsOutput>(good_output()); },
             [] { return TelemetryValues{}; });
  fcl.start();
  int port = 0;
  for (int i = 0; i < 100 && (port = udp->local_port()) == 0; ++i) std::this_thread::sleep_for(10ms);
  ASSERT_GT(port, 0);
  auto make_peer = [] {
    const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    return fd;
  };
  const int autopilot = make_peer(), gcs = make_peer();
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  to.sin_port = htons(static_cast<uint16_t>(port));
  auto send_hb = [&](int fd, uint8_t sysid, uint8_t compid, uint8_t type) {
    mavlink::Heartbeat hb;
    hb.type = type;
    hb.autopilot = type == MAV_TYPE_GCS ? MAV_AUTOPILOT_INVALID : MAV_AUTOPILOT_ARDUPILOTMEGA;
    hb.mavlink_version = 3;
    const auto f = mavlink::encode(hb, {0, sysid, compid});
    ::sendto(fd, f.data.data(), f.size, 0, reinterpret_cast<const sockaddr*>(&to), sizeof to);
  };
  auto count_gps = [](int fd) {
    int n = 0;
    mavlink::Parser parser;
    std::array<uint8_t, 2048> buf;
    for (;;) {
      const ssize_t r = ::recv(fd, buf.data(), buf.size(), 0);
      if (r <= 0) break;
      parser.push(std::span<const uint8_t>(buf.data(), static_cast<std::size_t>(r)),
                  [&](const mavlink::Frame& f) { n += f.msgid == mavlink::GpsInput::kId; });
    }
    return n;
  };
  send_hb(autopilot, 1, 1, MAV_TYPE_FIXED_WING);
  std::this_thread::sleep_for(200ms);
  int to_autopilot = count_gps(autopilot), to_gcs = 0;
  for (int i = 0; i < 12; ++i) {  // the ground station keeps talking on the same port
    send_hb(gcs, 255, 190, MAV_TYPE_GCS);
    std::this_thread::sleep_for(100ms);
    to_autopilot += count_gps(autopilot);
    to_gcs += count_gps(gcs);
  }
  fcl.stop();
  ::close(autopilot);
  ::close(gcs);
  EXPECT_GE(to_autopilot, 10);
  EXPECT_EQ(to_gcs, 0);
}

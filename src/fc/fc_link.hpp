// The flight-controller edge of orthonav: one object that owns the MAVLink link to the autopilot.
// It sends our HEARTBEAT (1 Hz, MAV_TYPE_ONBOARD_CONTROLLER), tracks the autopilot's, requests the
// streams we need, turns sensor messages into samples on our clock, runs the GPS_INPUT timer,
// sends telemetry (NAMED_VALUE_FLOAT, STATUSTEXT), answers commands and counts every drop.
//
// Threads: the link's reader (parse, ingest, commands), the GPS_INPUT timer (never waits on the
// others: its provider must be lock-free, and the send path holds a mutex only around encoding and
// a non-blocking write), and a housekeeping thread (heartbeat, telemetry, requests, timeouts).
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "fc/autopilot_tracker.hpp"
#include "fc/clock.hpp"
#include "fc/commands.hpp"
#include "fc/counters.hpp"
#include "fc/gps_input.hpp"
#include "fc/ingest.hpp"
#include "fc/statustext.hpp"
#include "fc/stream_requests.hpp"
#include "link/link.hpp"
#include "link/tlog_writer.hpp"
#include "mavlink/parser.hpp"
#include "mavlink/signing.hpp"

namespace orthonav::fc {

struct FcConfig {
  uint8_t sysid = 0;             // 0: adopt the autopilot's system id once it is found (1 until then)
  uint8_t compid = 191;          // MAV_COMP_ID_ONBOARD_COMPUTER
  uint8_t autopilot_sysid = 0;   // 0: the first autopilot heard
  double autopilot_timeout_s = 3.0;
  bool request_streams = true;
  std::vector<StreamWant> streams = default_stream_wants();
  GpsInputConfig gps;
  StatusTextConfig statustext;
  double telemetry_hz = 1.0;
  std::optional<mavlink::SigningKey> signing_key;  // set: sign outgoing, verify incoming
  uint8_t signing_link_id = 0;
  bool accept_unsigned = false;  // with a key: also accept unsigned frames
  std::string tlog_path;         // "": no recording
  link::LinkOptions link;
};

// The ground-station telemetry values (L5), read once a second.
struct TelemetryValues {
  float gps_conf = 0.0f;   // 1 HIGH .. 4 VERY_LOW (5 MANUAL, 0 none)
  float gps_drift_m = 0.0f;
  float sat_match = 0.0f;  // 0 inactive, 1 matching, 2 failed
};

struct FcCallbacks {
  IngestCallbacks ingest;  // reader thread
  std::function<void(const ReLocalizationHint&)> on_hint;            // reader thread
  std::function<void(bool alive, const AutopilotInfo&)> on_autopilot;  // housekeeping thread only
  // Every frame from the autopilot, after ingest (reader thread): PARAM_VALUE, SYSTEM_TIME, ... for
  // tools such as `orthonav doctor`.
  std::function<void(const mavlink::Frame&, double t_s)> on_autopilot_frame;
};

class FcLink {
 public:
  // Throws std::invalid_argument for a bad configuration, std::runtime_error if the tlog cannot be created.
  FcLink(FcConfig cfg, std::unique_ptr<link::Transport> transport, FcCallbacks callbacks, GpsProvider gps_provider,
         std::function<TelemetryValues()> telemetry, ClockFn clock = system_now);
  ~FcLink();
  FcLink(const FcLink&) = delete;
  FcLink& operator=(const FcLink&) = delete;

  void start();
  void stop();

  // Queue an alert (MAV_SEVERITY_*). Thread-safe; rate-limited and de-duplicated.
  void post_statustext(uint8_t severity, const std::string& text);

  // Every counter, for `orthonav run` status lines.
  nlohmann::json status() const;
  GpsInputStats gps_stats() const { return gps_->stats(); }
  bool autopilot_alive() const;
  std::optional<AutopilotInfo> autopilot() const;
  uint8_t our_sysid() const { return our_sysid_.load(); }
  // PARAM_REQUEST_READ of one parameter by name (the answer comes as PARAM_VALUE through
  // on_autopilot_frame). False when no autopilot has been heard yet or the send failed.
  bool request_param(const std::string& name);

 private:
  template <class Msg>
  bool send(const Msg& m) {
    std::array<uint8_t, Msg::kMaxLen> p{};
    m.pack(p);
    return send_payload(Msg::kId, Msg::kCrcExtra, p);
  }
  bool send_payload(uint32_t msgid, uint8_t crc_extra, std::span<const uint8_t> payload);
  void on_bytes(std::span<const uint8_t> bytes, std::chrono::steady_clock::time_point arrival);
  void on_idle(std::chrono::steady_clock::time_point now);
  void publish_parser_counters();
  void handle_frame(const mavlink::Frame& f, const TimeSample& arrival);
  bool from_autopilot(const mavlink::Frame& f, double t_s);
  void handle_autopilot_event(AutopilotEvent ev, const AutopilotInfo& info);
  void housekeeping();
  void send_heartbeat();
  void send_telemetry(const TimeSample& now);
  void log_gps_changes(const GpsInputStats& s, double t_s);

  FcConfig cfg_;
  FcCallbacks cb_;
  std::function<TelemetryValues()> telemetry_;
  ClockFn clock_;
  double start_t_s_ = 0.0;

  std::unique_ptr<link::TlogWriter> tlog_;
  std::unique_ptr<link::Link> link_;
  std::unique_ptr<GpsInputLoop> gps_;

  // Send path (all threads): sequence number, signing timestamp, encode, non-blocking write.
  link::PiMutex send_mutex_;  // the GPS_INPUT thread takes it: priority inheritance
  uint8_t seq_ = 0;
  uint64_t last_sig_ts_ = 0;
  std::atomic<uint8_t> our_sysid_{1};

  // Reader thread only.
  mavlink::Parser parser_;
  std::optional<mavlink::SignatureVerifier> verifier_;
  SensorIngest ingest_;
  std::optional<uint8_t> last_autopilot_seq_;
  std::chrono::steady_clock::time_point last_bytes_{};

  // Reader + housekeeping.
  mutable std::mutex state_mutex_;
  AutopilotTracker tracker_;
  StreamRequester requester_;
  AutopilotEvent pending_autopilot_event_ = AutopilotEvent::kNone;  // heard by the reader, reported by housekeeping

  StatusTextOutbox statustext_;

  std::atomic<bool> running_{false};
  std::mutex wait_mutex_;
  std::condition_variable wait_cv_;
  std::thread housekeeping_;

  // Counters (status output).
  Counter p_bytes_, p_frames_, p_v1_, p_signed_, p_bad_crc_, p_unknown_, p_bad_len_, p_bad_incompat_, p_garbage_;
  Counter sig_bad_, sig_replay_, sig_stale_, sig_unsigned_dropped_;
  Counter from_other_, autopilot_seq_lost_;
  Counter hints_accepted_, hints_denied_, cmd_unsupported_, cmd_ignored_, cmd_not_for_us_, acks_sent_;
  Counter heartbeats_sent_, telemetry_sent_, statustext_frames_sent_, send_failed_, timesync_replies_;
  std::atomic<bool> autopilot_alive_{false};

  // Housekeeping-thread state for change logs.
  bool gps_was_sending_ = false;
  bool realtime_reported_ = false;
  uint64_t gps_logged_invalid_ = 0, gps_logged_failed_ = 0;
  double gps_log_t_s_ = 0.0;
};

}  // namespace orthonav::fc

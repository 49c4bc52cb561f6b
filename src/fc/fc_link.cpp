#include "fc/fc_link.hpp"

#include <spdlog/spdlog.h>

#include <cmath>
#include <stdexcept>

#include "mavlink/frame.hpp"
#include "mavlink/messages.hpp"

namespace orthonav::fc {

using namespace mavlink::enums;

FcLink::FcLink(FcConfig cfg, std::unique_ptr<link::Transport> transport, FcCallbacks callbacks, GpsProvider gps_provider,
               std::function<TelemetryValues()> telemetry, ClockFn clock)
    : cfg_(std::move(cfg)),
      cb_(std::move(callbacks)),
      telemetry_(std::move(telemetry)),
      clock_(std::move(clock)),
      ingest_(cb_.ingest),
      tracker_(cfg_.autopilot_timeout_s, cfg_.autopilot_sysid),
      requester_(cfg_.streams),
      statustext_(cfg_.statustext) {
  if (!transport) throw std::invalid_argument("FcLink needs a transport");
  if (cfg_.compid == 0) throw std::invalid_argument("component id 0 is the broadcast id; use 191 (onboard computer)");
  if (!(cfg_.autopilot_timeout_s >= 1.0 && cfg_.autopilot_timeout_s <= 60.0))
    throw std::invalid_argument("autopilot heartbeat timeout must be 1..60 s");
  if (!(cfg_.telemetry_hz > 0.0 && cfg_.telemetry_hz <= 10.0)) throw std::invalid_argument("telemetry rate must be (0, 10] Hz");
  our_sysid_.store(cfg_.sysid != 0 ? cfg_.sysid : 1);
  if (cfg_.signing_key) verifier_.emplace(*cfg_.signing_key);
  if (!cfg_.tlog_path.empty()) tlog_ = std::make_unique<link::TlogWriter>(cfg_.tlog_path);
  gps_ = std::make_unique<GpsInputLoop>(
      cfg_.gps, std::move(gps_provider), [this](const mavlink::GpsInput& m) { return send(m); }, clock_);
  cfg_.link.name = "fc link";
  link_ = std::make_unique<link::Link>(
      std::move(transport), cfg_.link,
      [this](std::span<const uint8_t> b, std::chrono::steady_clock::time_point t) { on_bytes(b, t); },
      [this](bool up) {
        // Bytes from before a reconnect must not be glued to bytes after it.
        if (!up) parser_.reset();
      },
      [this](std::chrono::steady_clock::time_point now) { on_idle(now); });
}

FcLink::~FcLink() { stop(); }

void FcLink::start() {
  if (running_.exchange(true)) return;
  start_t_s_ = to_t_s(clock_().mono);
  link_->start();
  gps_->start();
  housekeeping_ = std::thread([this] { housekeeping(); });
  spdlog::info("fc: {} as sysid {} compid {}; GPS_INPUT at {} Hz to gps_id {}", link_->describe(),
               cfg_.sysid ? std::to_string(cfg_.sysid) : "auto", cfg_.compid, cfg_.gps.rate_hz, cfg_.gps.gps_id);
}

void FcLink::stop() {
  if (!running_.exchange(false)) return;
  { std::lock_guard lock(wait_mutex_); }
  wait_cv_.notify_all();
  if (housekeeping_.joinable()) housekeeping_.join();
  gps_->stop();
  link_->stop();
  if (tlog_) tlog_->close();
}

bool FcLink::autopilot_alive() const { return autopilot_alive_.load(); }

std::optional<AutopilotInfo> FcLink::autopilot() const {
  std::lock_guard lock(state_mutex_);
  return tracker_.autopilot();
}

bool FcLink::request_param(const std::string& name) {
  const auto ap = autopilot();
  if (!ap || name.empty() || name.size() > 16) return false;
  mavlink::ParamRequestRead m;
  m.target_system = ap->sysid;
  m.target_component = ap->compid;
  std::copy(name.begin(), name.end(), m.param_id.begin());  // NUL-padded; no terminator at 16 characters
  m.param_index = -1;  // by name
  return send(m);
}

void FcLink::post_statustext(uint8_t severity, const std::string& text) {
  statustext_.post(severity, text, to_t_s(clock_().mono));
}

bool FcLink::send_payload(uint32_t msgid, uint8_t crc_extra, std::span<const uint8_t> payload) {
  // Everything under this lock is bounded and short: encode (+ SHA-256 when signing), one
  // non-blocking write, one copy into the tlog buffer. Never a log line, never blocking I/O.
  std::lock_guard lock(send_mutex_);
  const TimeSample now = clock_();
  const int64_t unix_us = to_unix_us(now.wall);
  mavlink::FrameHeader h{seq_, our_sysid_.load(std::memory_order_relaxed), cfg_.compid};
  mavlink::EncodedFrame f;
  if (cfg_.signing_key) {
    // Signing timestamps must strictly increase per link, whatever the wall clock does.
    const uint64_t ts = std::max(mavlink::signing_timestamp_from_unix_us(unix_us > 0 ? static_cast<uint64_t>(unix_us) : 0),
                                 last_sig_ts_ + 1);
    last_sig_ts_ = ts;
    const mavlink::SignParams sp{&*cfg_.signing_key, cfg_.signing_link_id, ts};
    f = mavlink::encode_v2(h, msgid, crc_extra, payload, &sp);
  } else {
    f = mavlink::encode_v2(h, msgid, crc_extra, payload);
  }
  const bool sent = link_->send(f.bytes()) == link::SendResult::kSent;
  if (!sent) {
    send_failed_.inc();
    return false;
  }
  ++seq_;  // only frames that went out use up a sequence number, so the peer's loss count stays honest
  if (tlog_) tlog_->record(static_cast<uint64_t>(std::max<int64_t>(unix_us, 0)), f.bytes());
  return true;
}

void FcLink::on_bytes(std::span<const uint8_t> bytes, std::chrono::steady_clock::time_point arrival_mono) {
  const TimeSample arrival{clock_().wall, arrival_mono};
  last_bytes_ = arrival_mono;
  parser_.push(bytes, [&](const mavlink::Frame& f) { handle_frame(f, arrival); });
  publish_parser_counters();
}

void FcLink::on_idle(std::chrono::steady_clock::time_point now) {
  // The link went quiet with bytes pending: a real frame never pauses mid-way for 200 ms, so what
  // waits is a false start; release any frames queued behind it.
  if (parser_.buffered() == 0 || now - last_bytes_ < std::chrono::milliseconds(200)) return;
  const TimeSample arrival{clock_().wall, now};
  parser_.flush([&](const mavlink::Frame& f) { handle_frame(f, arrival); });
  publish_parser_counters();
}

void FcLink::publish_parser_counters() {
  const auto& c = parser_.counters();
  p_bytes_.set(c.bytes_in);
  p_frames_.set(c.frames);
  p_v1_.set(c.frames_v1);
  p_signed_.set(c.frames_signed);
  p_bad_crc_.set(c.bad_crc);
  p_unknown_.set(c.unknown_msgid);
  p_bad_len_.set(c.bad_length);
  p_bad_incompat_.set(c.bad_incompat);
  p_garbage_.set(c.garbage_bytes);
}

void FcLink::handle_autopilot_event(AutopilotEvent ev, const AutopilotInfo& info) {
  switch (ev) {
    case AutopilotEvent::kNone:
      return;
    case AutopilotEvent::kFound:
    case AutopilotEvent::kRegained:
      autopilot_alive_.store(true);
      if (cfg_.sysid == 0) our_sysid_.store(info.sysid);
      spdlog::info("fc: autopilot {} (sysid {} compid {}, MAV_TYPE {}, MAV_AUTOPILOT {})",
                   ev == AutopilotEvent::kFound ? "found" : "heartbeat back", info.sysid, info.compid, info.type,
                   info.autopilot);
      if (cfg_.request_streams) {
        std::lock_guard lock(state_mutex_);
        requester_.restart(to_t_s(clock_().mono));
      }
      if (cb_.on_autopilot) cb_.on_autopilot(true, info);
      return;
    case AutopilotEvent::kLost:
      autopilot_alive_.store(false);
      spdlog::warn("fc: autopilot heartbeat lost (sysid {} compid {}): nothing heard for {:.1f} s", info.sysid,
                   info.compid, cfg_.autopilot_timeout_s);
      if (cb_.on_autopilot) cb_.on_autopilot(false, info);
      return;
  }
}

void FcLink::handle_frame(const mavlink::Frame& f, const TimeSample& arrival) {
  using namespace mavlink;
  if (verifier_) {
    const int64_t unix_us = to_unix_us(arrival.wall);
    const auto check = verifier_->check(f, signing_timestamp_from_unix_us(unix_us > 0 ? static_cast<uint64_t>(unix_us) : 0));
    switch (check) {
      case SignatureCheck::kOk: break;
      case SignatureCheck::kUnsigned:
        if (!cfg_.accept_unsigned) {
          sig_unsigned_dropped_.inc();
          return;
        }
        break;
      case SignatureCheck::kBadSignature: sig_bad_.inc(); return;
      case SignatureCheck::kReplay: sig_replay_.inc(); return;
      case SignatureCheck::kStale: sig_stale_.inc(); return;
    }
  }
  if (tlog_) tlog_->record(static_cast<uint64_t>(std::max<int64_t>(to_unix_us(arrival.wall), 0)), f.bytes());
  const double t_s = to_t_s(arrival.mono);

  switch (f.msgid) {
    case Heartbeat::kId: {
      const auto hb = *f.as<Heartbeat>();
      AutopilotEvent ev;
      std::optional<AutopilotInfo> info;
      {
        std::lock_guard lock(state_mutex_);
        ev = tracker_.on_heartbeat(f.sysid, f.compid, hb, t_s);
        info = tracker_.autopilot();
      }
      if (ev == AutopilotEvent::kFound) last_autopilot_seq_.reset();
      // Reported from the housekeeping thread, with the losses, so on_autopilot has one caller.
      if (ev != AutopilotEvent::kNone) {
        std::lock_guard lock(state_mutex_);
        pending_autopilot_event_ = ev;
      }
      break;
    }
    case CommandLong::kId: {
      const auto cmd = *f.as<CommandLong>();
      const CommandOutcome out = handle_command(cmd, f.sysid, f.compid, our_sysid_.load(), cfg_.compid, t_s);
      switch (out.verdict) {
        case CommandVerdict::kNotForUs: cmd_not_for_us_.inc(); break;
        case CommandVerdict::kIgnored: cmd_ignored_.inc(); break;
        case CommandVerdict::kAccepted:
          hints_accepted_.inc();
          spdlog::info("fc: re-localization hint {:.6f}, {:.6f} from sysid {} compid {}", out.hint->lat_deg,
                       out.hint->lon_deg, f.sysid, f.compid);
          break;
        case CommandVerdict::kDenied:
          hints_denied_.inc();
          spdlog::warn("fc: {}", out.reason);
          statustext_.post(MAV_SEVERITY_WARNING, "orthonav: hint rejected, lat/lon invalid", t_s);
          break;
        case CommandVerdict::kUnsupported:
          cmd_unsupported_.inc();
          spdlog::info("fc: {} (sysid {} compid {})", out.reason, f.sysid, f.compid);
          break;
      }
      if (out.ack && send(*out.ack)) acks_sent_.inc();
      if (out.hint) {
        statustext_.post(MAV_SEVERITY_INFO, "orthonav: re-localization hint accepted", t_s);
        if (cb_.on_hint) cb_.on_hint(*out.hint);
      }
      from_autopilot(f, t_s);  // keeps the sequence accounting whole; commands are not sensor data
      return;
    }
    case CommandAck::kId: {
      const auto ack = *f.as<CommandAck>();
      const uint8_t us = our_sysid_.load();
      if ((ack.target_system == 0 || ack.target_system == us) && (ack.target_component == 0 || ack.target_component == cfg_.compid)) {
        std::lock_guard lock(state_mutex_);
        if (tracker_.is_from_autopilot(f.sysid, f.compid)) requester_.on_ack(ack, t_s);
      }
      break;
    }
    case Timesync::kId: {
      // Answer time-sync requests like any MAVLink component: tc1 = our time in ns.
      const auto ts = *f.as<Timesync>();
      const bool for_us = (ts.target_system == 0 || ts.target_system == our_sysid_.load()) &&
                          (ts.target_component == 0 || ts.target_component == cfg_.compid);
      if (ts.tc1 == 0 && for_us) {
        Timesync reply;
        reply.tc1 = static_cast<int64_t>(std::llround(t_s * 1e9));
        reply.ts1 = ts.ts1;
        reply.target_system = f.sysid;
        reply.target_component = f.compid;
        if (send(reply)) timesync_replies_.inc();
      }
      break;
    }
    default:
      break;
  }

  if (from_autopilot(f, t_s)) {
    link_->pin_peer_to_last_sender();  // UDP listen: replies go to the autopilot, not to whoever sent last
    ingest_.on_frame(f, arrival);
    if (cb_.on_autopilot_frame) cb_.on_autopilot_frame(f, t_s);
  }
}

bool FcLink::from_autopilot(const mavlink::Frame& f, double t_s) {
  bool ours;
  {
    std::lock_guard lock(state_mutex_);
    ours = tracker_.is_from_autopilot(f.sysid, f.compid);
    if (ours) requester_.on_message(f.msgid, t_s);
  }
  if (!ours) {
    if (f.msgid != mavlink::Heartbeat::kId) from_other_.inc();
    return false;
  }
  // Sequence gaps from the autopilot: frames lost on the way (radio, buffer overruns).
  if (last_autopilot_seq_) autopilot_seq_lost_.inc(static_cast<uint8_t>(f.seq - *last_autopilot_seq_ - 1));
  last_autopilot_seq_ = f.seq;
  return true;
}

void FcLink::send_heartbeat() {
  mavlink::Heartbeat hb;
  hb.type = static_cast<uint8_t>(MAV_TYPE_ONBOARD_CONTROLLER);
  hb.autopilot = static_cast<uint8_t>(MAV_AUTOPILOT_INVALID);
  hb.base_mode = 0;
  hb.custom_mode = 0;
  // ACTIVE while we feed the autopilot a position, STANDBY otherwise.
  hb.system_status = static_cast<uint8_t>(gps_->stats().sending ? MAV_STATE_ACTIVE : MAV_STATE_STANDBY);
  hb.mavlink_version = 3;
  if (send(hb)) heartbeats_sent_.inc();
}

void FcLink::send_telemetry(const TimeSample& now) {
  if (!telemetry_) return;
  TelemetryValues v;
  try {
    v = telemetry_();
  } catch (...) {
    return;
  }
  const auto boot_ms = static_cast<uint32_t>(std::max(0.0, (to_t_s(now.mono) - start_t_s_) * 1000.0));
  auto named = [&](const char* name, float value) {
    mavlink::NamedValueFloat m;
    m.time_boot_ms = boot_ms;
    for (std::size_t i = 0; name[i] && i < m.name.size(); ++i) m.name[i] = name[i];
    m.value = value;
    if (send(m)) telemetry_sent_.inc();
  };
  named("gps_conf", v.gps_conf);
  named("gps_drift", v.gps_drift_m);
  named("sat_match", v.sat_match);
}

void FcLink::log_gps_changes(const GpsInputStats& s, double t_s) {
  if (!realtime_reported_ && s.ticks > 0) {
    realtime_reported_ = true;
    if (cfg_.gps.realtime_priority > 0 && !s.realtime)
      spdlog::warn("fc: GPS_INPUT timer runs without real-time priority (SCHED_FIFO {} refused): run as root or grant "
                   "CAP_SYS_NICE (systemd: AmbientCapabilities=CAP_SYS_NICE, LimitRTPRIO={}) for steady timing under load",
                   cfg_.gps.realtime_priority, cfg_.gps.realtime_priority);
    else if (s.realtime)
      spdlog::info("fc: GPS_INPUT timer at SCHED_FIFO priority {}", cfg_.gps.realtime_priority);
  }
  if (s.sending != gps_was_sending_) {
    if (s.sending) {
      spdlog::info("fc: GPS_INPUT flowing at {} Hz", cfg_.gps.rate_hz);
      statustext_.post(MAV_SEVERITY_INFO, "orthonav: GPS_INPUT started", t_s);
    } else if (s.sent > 0) {
      spdlog::warn("fc: GPS_INPUT stopped (no valid estimate or link down); the autopilot falls back to its own navigation");
      statustext_.post(MAV_SEVERITY_WARNING, "orthonav: no valid position, GPS_INPUT stopped", t_s);
    }
    gps_was_sending_ = s.sending;
  }
  // The timer thread never logs (a blocked log sink must not stall it); report its drops here.
  if (t_s - gps_log_t_s_ >= 10.0) {
    if (s.dropped_invalid != gps_logged_invalid_) {
      std::string why;
      for (std::size_t i = 1; i < s.dropped_by_reason.size(); ++i)
        if (s.dropped_by_reason[i]) why += std::string(why.empty() ? "" : ", ") + to_string(static_cast<GpsDrop>(i)) + " " + std::to_string(s.dropped_by_reason[i]);
      spdlog::warn("fc: GPS_INPUT refused {} implausible estimates so far ({})", s.dropped_invalid, why);
    }
    if (s.send_failed != gps_logged_failed_)
      spdlog::warn("fc: {} GPS_INPUT messages could not be sent so far (link down or busy)", s.send_failed);
    gps_logged_invalid_ = s.dropped_invalid;
    gps_logged_failed_ = s.send_failed;
    gps_log_t_s_ = t_s;
  }
}

void FcLink::housekeeping() {
  using clock = std::chrono::steady_clock;
  const auto tick = std::chrono::milliseconds(50);
  auto next = clock::now();
  double next_heartbeat = 0.0, next_telemetry = 0.0;
  while (running_.load()) {
    const TimeSample now = clock_();
    const double t_s = to_t_s(now.mono);
    if (t_s >= next_heartbeat) {
      send_heartbeat();
      next_heartbeat = std::max(next_heartbeat + 1.0, t_s + 0.5);
    }
    if (t_s >= next_telemetry) {
      send_telemetry(now);
      next_telemetry = std::max(next_telemetry + 1.0 / cfg_.telemetry_hz, t_s + 0.5 / cfg_.telemetry_hz);
    }
    AutopilotEvent ev, heard = AutopilotEvent::kNone;
    std::optional<AutopilotInfo> info;
    std::vector<StreamRequest> requests;
    {
      std::lock_guard lock(state_mutex_);
      std::swap(heard, pending_autopilot_event_);
      info = tracker_.autopilot();
    }
    if (heard != AutopilotEvent::kNone && info) handle_autopilot_event(heard, *info);  // found / regained
    {
      std::lock_guard lock(state_mutex_);
      ev = tracker_.poll(t_s);
      info = tracker_.autopilot();
      if (cfg_.request_streams && info && tracker_.alive()) requests = requester_.poll(t_s, info->sysid, info->compid);
    }
    if (info) handle_autopilot_event(ev, *info);
    for (const auto& r : requests) std::visit([this](const auto& m) { send(m); }, r);
    for (const auto& st : statustext_.drain(t_s))
      if (send(st)) statustext_frames_sent_.inc();
    log_gps_changes(gps_->stats(), t_s);

    next += tick;
    std::unique_lock lock(wait_mutex_);
    wait_cv_.wait_until(lock, next, [this] { return !running_.load(); });
    if (clock::now() > next + tick) next = clock::now();
  }
}

nlohmann::json FcLink::status() const {
  using nlohmann::json;
  const auto ls = link_->stats();
  const auto gs = gps_->stats();
  const auto is = ingest_.stats();
  const auto ss = statustext_.stats();
  json j;
  j["link"] = {{"endpoint", link_->describe()}, {"connected", ls.connected}, {"connects", ls.connects},
               {"disconnects", ls.disconnects}, {"open_failures", ls.open_failures}, {"bytes_in", ls.bytes_in},
               {"bytes_out", ls.bytes_out}, {"frames_out", ls.frames_out},
               {"dropped_not_connected", ls.dropped_not_connected}, {"dropped_busy", ls.dropped_busy},
               {"send_errors", ls.send_errors}};
  j["parser"] = {{"bytes", p_bytes_.get()}, {"frames", p_frames_.get()}, {"frames_v1", p_v1_.get()},
                 {"frames_signed", p_signed_.get()}, {"bad_crc", p_bad_crc_.get()}, {"unknown_msgid", p_unknown_.get()},
                 {"bad_length", p_bad_len_.get()}, {"bad_incompat", p_bad_incompat_.get()},
                 {"garbage_bytes", p_garbage_.get()}};
  j["signing"] = {{"enabled", cfg_.signing_key.has_value()}, {"bad_signature", sig_bad_.get()},
                  {"replayed", sig_replay_.get()}, {"stale", sig_stale_.get()},
                  {"unsigned_dropped", sig_unsigned_dropped_.get()}};
  {
    std::lock_guard lock(state_mutex_);
    const auto ap = tracker_.autopilot();
    j["autopilot"] = {{"alive", tracker_.alive()}, {"sysid", ap ? ap->sysid : 0}, {"compid", ap ? ap->compid : 0},
                      {"losses", tracker_.losses()}, {"seq_lost", autopilot_seq_lost_.get()},
                      {"frames_from_others", from_other_.get()}};
    const auto rs = requester_.stats();
    json streams = json::array();
    for (const auto& e : requester_.entries(to_t_s(clock_().mono)))
      streams.push_back({{"msgid", e.msgid}, {"accepted", e.accepted}, {"fallback", e.fallback}, {"arriving", e.arriving}});
    j["streams"] = {{"interval_requests", rs.interval_requests}, {"accepted", rs.accepted}, {"refused", rs.refused},
                    {"timeouts", rs.timeouts}, {"data_stream_requests", rs.data_stream_requests},
                    {"re_requests", rs.re_requests}, {"wanted", streams}};
  }
  json by_reason = json::object();
  for (std::size_t i = 1; i < gs.dropped_by_reason.size(); ++i)
    by_reason[to_string(static_cast<GpsDrop>(i))] = gs.dropped_by_reason[i];
  j["gps_input"] = {{"rate_hz", cfg_.gps.rate_hz}, {"sending", gs.sending}, {"ticks", gs.ticks}, {"sent", gs.sent},
                    {"no_estimate", gs.no_estimate}, {"dropped_invalid", gs.dropped_invalid},
                    {"dropped_by_reason", by_reason}, {"send_failed", gs.send_failed},
                    {"provider_errors", gs.provider_errors}, {"late_ticks", gs.late_ticks},
                    {"gap_p50_ms", gs.gap_p50_ms}, {"gap_p99_ms", gs.gap_p99_ms}, {"gap_max_ms", gs.gap_max_ms},
                    {"gaps_over_200ms", gs.gaps_over_200ms}, {"realtime", gs.realtime}};
  j["ingest"] = {{"imu", is.imu}, {"imu_msgid", is.imu_msgid}, {"imu_dropped", is.imu_dropped},
                 {"imu_redundant", is.imu_redundant}, {"attitude", is.attitude},
                 {"attitude_dropped", is.attitude_dropped}, {"altitude", is.altitude},
                 {"altitude_dropped", is.altitude_dropped}, {"fixes", is.fixes}, {"fixes_rejected", is.fixes_rejected},
                 {"baro", is.baro}, {"baro_dropped", is.baro_dropped}, {"sim_pose", is.sim_pose},
                 {"sim_pose_dropped", is.sim_pose_dropped},
                 {"clamped_time", is.clamped_time}, {"autopilot_reboots", is.clock_resets},
                 {"boot_offset_s", is.boot_offset_s},
                 {"arrival_lag_ms", 1e3 * is.arrival_lag_s}};
  j["commands"] = {{"hints_accepted", hints_accepted_.get()}, {"hints_denied", hints_denied_.get()},
                   {"unsupported", cmd_unsupported_.get()}, {"ignored_broadcast", cmd_ignored_.get()},
                   {"not_for_us", cmd_not_for_us_.get()}, {"acks_sent", acks_sent_.get()}};
  j["statustext"] = {{"posted", ss.posted}, {"frames_sent", statustext_frames_sent_.get()},
                     {"suppressed_duplicates", ss.suppressed_duplicates}, {"dropped_queue_full", ss.dropped_queue_full},
                     {"truncated", ss.truncated}};
  j["sent"] = {{"heartbeats", heartbeats_sent_.get()}, {"named_value_float", telemetry_sent_.get()},
               {"timesync_replies", timesync_replies_.get()}, {"send_failed", send_failed_.get()}};
  if (tlog_) j["tlog"] = {{"path", cfg_.tlog_path}, {"records", tlog_->records()}, {"dropped", tlog_->dropped()},
                          {"write_errors", tlog_->write_errors()}};
  return j;
}

}  // namespace orthonav::fc

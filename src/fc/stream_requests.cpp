#include "fc/stream_requests.hpp"

#include <cmath>

namespace orthonav::fc {

using namespace mavlink::enums;

std::vector<StreamWant> simulator_stream_wants() {
  // SITL: the true pose for the rendered camera (SIMSTATE is also part of EXTRA1 with ATTITUDE).
  return {{mavlink::SimState::kId, 30.0, static_cast<uint8_t>(MAV_DATA_STREAM_EXTRA1), mavlink::Simstate::kId}};
}

std::vector<StreamWant> default_stream_wants() {
  return {
      {mavlink::HighresImu::kId, 100.0, static_cast<uint8_t>(MAV_DATA_STREAM_RAW_SENSORS), mavlink::RawImu::kId},
      {mavlink::Attitude::kId, 50.0, static_cast<uint8_t>(MAV_DATA_STREAM_EXTRA1), 0},
      {mavlink::GlobalPositionInt::kId, 10.0, static_cast<uint8_t>(MAV_DATA_STREAM_POSITION), 0},
      {mavlink::GpsRawInt::kId, 5.0, static_cast<uint8_t>(MAV_DATA_STREAM_EXTENDED_STATUS), 0},
      {mavlink::VfrHud::kId, 5.0, static_cast<uint8_t>(MAV_DATA_STREAM_EXTRA2), 0},
      {mavlink::ScaledPressure::kId, 10.0, static_cast<uint8_t>(MAV_DATA_STREAM_RAW_SENSORS), 0},
      {mavlink::EkfStatusReport::kId, 1.0, static_cast<uint8_t>(MAV_DATA_STREAM_EXTRA3), 0},
  };
}

StreamRequester::StreamRequester(std::vector<StreamWant> wants, double ack_timeout_s, int attempts, double quiet_after_s)
    : ack_timeout_s_(ack_timeout_s), attempts_(attempts), quiet_after_s_(quiet_after_s) {
  for (const auto& w : wants) slots_.push_back(Slot{w, w.msgid});
}

void StreamRequester::restart(double t_s) {
  for (auto& s : slots_) {
    const double seen = s.last_seen_t_s;
    s = Slot{s.want, s.want.msgid};
    s.last_seen_t_s = seen;
    s.next_t_s = t_s;
  }
  waiting_ = -1;
  started_ = true;
}

mavlink::CommandLong StreamRequester::interval_command(const Slot& s, uint8_t sysid, uint8_t compid) const {
  mavlink::CommandLong c;
  c.target_system = sysid;
  c.target_component = compid;
  c.command = static_cast<uint16_t>(MAV_CMD_SET_MESSAGE_INTERVAL);
  c.confirmation = static_cast<uint8_t>(std::min(s.attempts, 255));
  c.param1 = static_cast<float>(s.msgid);
  c.param2 = static_cast<float>(std::lround(1e6 / s.want.rate_hz));  // interval in microseconds
  return c;
}

void StreamRequester::refuse(Slot& s, double t_s) {
  if (s.want.alternative_msgid != 0 && !s.tried_alternative) {
    s.tried_alternative = true;
    s.msgid = s.want.alternative_msgid;
    s.state = State::kIdle;
    s.attempts = 0;
    s.next_t_s = t_s;
    return;
  }
  s.state = State::kFallback;
  s.fallback_sent = 0;
  s.next_t_s = t_s;
}

std::vector<StreamRequest> StreamRequester::poll(double t_s, uint8_t sysid, uint8_t compid) {
  std::vector<StreamRequest> out;
  if (!started_) return out;

  if (waiting_ >= 0) {
    Slot& s = slots_[waiting_];
    if (t_s < s.next_t_s) return out;  // still waiting for its ACK
    ++stats_.timeouts;
    waiting_ = -1;
    if (s.attempts >= attempts_) refuse(s, t_s);
    else s.state = State::kIdle;
  }

  for (std::size_t i = 0; i < slots_.size(); ++i) {
    Slot& s = slots_[i];
    if (t_s < s.next_t_s) continue;
    switch (s.state) {
      case State::kIdle:
        if (waiting_ >= 0) break;  // one SET_MESSAGE_INTERVAL in flight at a time: ACKs do not name the message
        ++s.attempts;
        ++stats_.interval_requests;
        out.emplace_back(interval_command(s, sysid, compid));
        s.state = State::kWaitAck;
        s.next_t_s = t_s + ack_timeout_s_;
        waiting_ = static_cast<int>(i);
        break;
      case State::kFallback: {
        mavlink::RequestDataStream r;
        r.target_system = sysid;
        r.target_component = compid;
        r.req_stream_id = s.want.fallback_stream;
        r.req_message_rate = static_cast<uint16_t>(std::clamp(std::lround(s.want.rate_hz), 1L, 50L));
        r.start_stop = 1;
        out.emplace_back(r);
        ++stats_.data_stream_requests;
        // No ACK exists for REQUEST_DATA_STREAM: send it a few times, a second apart.
        if (++s.fallback_sent >= attempts_) {
          s.state = State::kDone;
          s.done_t_s = t_s;
        }
        s.next_t_s = t_s + 1.0;
        break;
      }
      case State::kAccepted:
      case State::kDone: {
        const double since = s.last_seen_t_s < 0 ? 1e9 : t_s - s.last_seen_t_s;
        const double since_done = t_s - s.done_t_s;
        if (since > quiet_after_s_ && since_done > quiet_after_s_) {
          // Accepted but not arriving (or the autopilot forgot it): next option, or the stream request again.
          ++stats_.re_requests;
          if (s.state == State::kAccepted) {
            refuse(s, t_s);
          } else {
            s.state = State::kFallback;
            s.fallback_sent = 0;
            s.next_t_s = t_s;
          }
        }
        break;
      }
      case State::kWaitAck:
        break;
    }
  }
  return out;
}

void StreamRequester::on_ack(const mavlink::CommandAck& ack, double t_s) {
  if (ack.command != MAV_CMD_SET_MESSAGE_INTERVAL || waiting_ < 0) return;
  if (ack.result == MAV_RESULT_IN_PROGRESS) return;
  Slot& s = slots_[waiting_];
  waiting_ = -1;
  if (ack.result == MAV_RESULT_ACCEPTED) {
    ++stats_.accepted;
    s.state = State::kAccepted;
    s.done_t_s = t_s;
  } else {
    ++stats_.refused;
    refuse(s, t_s);
  }
}

void StreamRequester::on_message(uint32_t msgid, double t_s) {
  for (auto& s : slots_)
    if (s.msgid == msgid || s.want.msgid == msgid || s.want.alternative_msgid == msgid) s.last_seen_t_s = t_s;
}

std::vector<StreamRequester::Entry> StreamRequester::entries(double t_s) const {
  std::vector<Entry> out;
  for (const auto& s : slots_)
    out.push_back({s.msgid, s.state == State::kAccepted, s.state == State::kFallback || s.state == State::kDone,
                   s.last_seen_t_s >= 0 && t_s - s.last_seen_t_s < 2.0});
  return out;
}

}  // namespace orthonav::fc

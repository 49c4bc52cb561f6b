// Asks the autopilot for the messages orthonav needs, at the rates it needs: SET_MESSAGE_INTERVAL
// (COMMAND_LONG 511) one at a time, waiting for its COMMAND_ACK; an alternative message if one is
// refused (HIGHRES_IMU -> RAW_IMU); REQUEST_DATA_STREAM for the stream group when the autopilot
// does not support intervals. Re-requests a stream that stops arriving. Pure; time passed in.
#pragma once

#include <cstdint>
#include <optional>
#include <variant>
#include <vector>

#include "mavlink/messages.hpp"

namespace orthonav::fc {

struct StreamWant {
  uint32_t msgid = 0;
  double rate_hz = 0.0;
  uint8_t fallback_stream = 0;     // MAV_DATA_STREAM for REQUEST_DATA_STREAM
  uint32_t alternative_msgid = 0;  // tried when msgid is refused (0: none)
};

std::vector<StreamWant> default_stream_wants();
// What a camera rendered from a simulator's true pose needs on top (SIM_STATE, else SIMSTATE).
std::vector<StreamWant> simulator_stream_wants();

using StreamRequest = std::variant<mavlink::CommandLong, mavlink::RequestDataStream>;

struct StreamRequestStats {
  uint64_t interval_requests = 0;
  uint64_t accepted = 0;
  uint64_t refused = 0;
  uint64_t timeouts = 0;
  uint64_t data_stream_requests = 0;
  uint64_t re_requests = 0;  // a stream went quiet and was asked for again
};

class StreamRequester {
 public:
  explicit StreamRequester(std::vector<StreamWant> wants, double ack_timeout_s = 1.0, int attempts = 3,
                           double quiet_after_s = 5.0);

  // Start (again) from scratch: the autopilot was found or came back (it may have rebooted).
  void restart(double t_s);
  // What to send now (possibly nothing). Target: the autopilot.
  std::vector<StreamRequest> poll(double t_s, uint8_t target_sysid, uint8_t target_compid);
  void on_ack(const mavlink::CommandAck& ack, double t_s);
  void on_message(uint32_t msgid, double t_s);

  StreamRequestStats stats() const { return stats_; }
  // For status output: per wanted stream, the message id in use and whether it is arriving.
  struct Entry {
    uint32_t msgid;
    bool accepted;
    bool fallback;
    bool arriving;
  };
  std::vector<Entry> entries(double t_s) const;

 private:
  enum class State { kIdle, kWaitAck, kAccepted, kFallback, kDone };
  struct Slot {
    StreamWant want;
    uint32_t msgid;
    State state = State::kIdle;
    int attempts = 0;
    bool tried_alternative = false;
    int fallback_sent = 0;
    double next_t_s = 0.0;
    double last_seen_t_s = -1.0;
    double done_t_s = 0.0;
  };
  mavlink::CommandLong interval_command(const Slot& s, uint8_t sysid, uint8_t compid) const;
  void refuse(Slot& s, double t_s);

  std::vector<Slot> slots_;
  double ack_timeout_s_;
  int attempts_;
  double quiet_after_s_;
  int waiting_ = -1;  // index of the slot whose ACK we wait for
  bool started_ = false;
  StreamRequestStats stats_;
};

}  // namespace orthonav::fc

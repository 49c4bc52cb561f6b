// Which autopilot we are talking to and whether it is alive: locks on to the first (or the
// configured) system that sends an autopilot HEARTBEAT, declares it lost when its heartbeat is
// missing for longer than the timeout, and regained when it returns. Pure; time passed in.
#pragma once

#include <cstdint>
#include <optional>

#include "mavlink/messages.hpp"

namespace orthonav::fc {

struct AutopilotInfo {
  uint8_t sysid = 0;
  uint8_t compid = 0;
  uint8_t type = 0;       // MAV_TYPE
  uint8_t autopilot = 0;  // MAV_AUTOPILOT
  uint8_t base_mode = 0;
  uint32_t custom_mode = 0;
  uint8_t system_status = 0;
};

enum class AutopilotEvent { kNone, kFound, kLost, kRegained };

class AutopilotTracker {
 public:
  explicit AutopilotTracker(double timeout_s = 3.0, uint8_t want_sysid = 0) : timeout_s_(timeout_s), want_sysid_(want_sysid) {}

  // True if this heartbeat is from something that flies the vehicle (not a GCS, camera, us...).
  static bool is_autopilot(const mavlink::Heartbeat& hb);

  AutopilotEvent on_heartbeat(uint8_t sysid, uint8_t compid, const mavlink::Heartbeat& hb, double t_s);
  AutopilotEvent poll(double t_s);

  bool alive() const { return alive_; }
  std::optional<AutopilotInfo> autopilot() const { return info_; }
  bool is_from_autopilot(uint8_t sysid, uint8_t compid) const {
    return info_ && info_->sysid == sysid && info_->compid == compid;
  }
  uint64_t losses() const { return losses_; }
  double last_seen_t_s() const { return last_seen_t_s_; }

 private:
  double timeout_s_;
  uint8_t want_sysid_;
  std::optional<AutopilotInfo> info_;
  bool alive_ = false;
  double last_seen_t_s_ = 0.0;
  uint64_t losses_ = 0;
};

}  // namespace orthonav::fc

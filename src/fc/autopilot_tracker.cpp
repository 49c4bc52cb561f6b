#include "fc/autopilot_tracker.hpp"

namespace orthonav::fc {

bool AutopilotTracker::is_autopilot(const mavlink::Heartbeat& hb) {
  using namespace mavlink::enums;
  if (hb.autopilot == MAV_AUTOPILOT_INVALID) return false;
  switch (hb.type) {
    case MAV_TYPE_GCS:
    case MAV_TYPE_ONBOARD_CONTROLLER:
    case MAV_TYPE_GIMBAL:
    case MAV_TYPE_ADSB:
    case MAV_TYPE_CAMERA:
    case MAV_TYPE_CHARGING_STATION:
    case MAV_TYPE_FLARM:
    case MAV_TYPE_SERVO:
    case MAV_TYPE_ODID:
    case MAV_TYPE_GPS:
    case MAV_TYPE_WINCH:
    case MAV_TYPE_GENERIC:
      return false;
    default:
      return true;
  }
}

AutopilotEvent AutopilotTracker::on_heartbeat(uint8_t sysid, uint8_t compid, const mavlink::Heartbeat& hb, double t_s) {
  if (!is_autopilot(hb)) return AutopilotEvent::kNone;
  if (want_sysid_ != 0 && sysid != want_sysid_) return AutopilotEvent::kNone;
  AutopilotInfo info{sysid, compid, hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status};
  if (!info_) {
    info_ = info;
    alive_ = true;
    last_seen_t_s_ = t_s;
    return AutopilotEvent::kFound;
  }
  const bool same = info_->sysid == sysid && info_->compid == compid;
  if (!same) {
    // Another autopilot: switch only if ours is gone (e.g. the board was replaced on the bench).
    if (alive_) return AutopilotEvent::kNone;
    info_ = info;
    alive_ = true;
    last_seen_t_s_ = t_s;
    return AutopilotEvent::kFound;
  }
  info_ = info;
  last_seen_t_s_ = t_s;
  if (!alive_) {
    alive_ = true;
    return AutopilotEvent::kRegained;
  }
  return AutopilotEvent::kNone;
}

AutopilotEvent AutopilotTracker::poll(double t_s) {
  if (alive_ && t_s - last_seen_t_s_ > timeout_s_) {
    alive_ = false;
    ++losses_;
    return AutopilotEvent::kLost;
  }
  return AutopilotEvent::kNone;
}

}  // namespace orthonav::fc

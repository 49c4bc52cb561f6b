#include "fc/commands.hpp"

#include <cmath>

namespace orthonav::fc {

namespace {
mavlink::CommandAck make_ack(const mavlink::CommandLong& cmd, uint32_t result, uint8_t to_sysid, uint8_t to_compid) {
  mavlink::CommandAck a;
  a.command = static_cast<uint16_t>(cmd.command);
  a.result = static_cast<uint8_t>(result);
  a.target_system = to_sysid;
  a.target_component = to_compid;
  return a;
}
}  // namespace

CommandOutcome handle_command(const mavlink::CommandLong& cmd, uint8_t sender_sysid, uint8_t sender_compid,
                              uint8_t our_sysid, uint8_t our_compid, double t_s) {
  using namespace mavlink::enums;
  CommandOutcome out;
  const bool sys_ok = cmd.target_system == 0 || cmd.target_system == our_sysid;
  const bool comp_ok = cmd.target_component == 0 || cmd.target_component == our_compid;
  if (!sys_ok || !comp_ok) return out;
  const bool broadcast = cmd.target_component == 0;

  if (cmd.command != MAV_CMD_USER_1) {
    if (broadcast) {
      out.verdict = CommandVerdict::kIgnored;
      return out;
    }
    out.verdict = CommandVerdict::kUnsupported;
    out.reason = "command " + std::to_string(cmd.command) + " is not implemented by orthonav";
    out.ack = make_ack(cmd, MAV_RESULT_UNSUPPORTED, sender_sysid, sender_compid);
    return out;
  }

  const double lat = cmd.param5, lon = cmd.param6;
  if (!std::isfinite(lat) || !std::isfinite(lon) || std::fabs(lat) > 90.0 || std::fabs(lon) > 180.0 ||
      (lat == 0.0 && lon == 0.0)) {
    out.verdict = CommandVerdict::kDenied;
    out.reason = "re-localization hint rejected: lat/lon (param5/param6, degrees) must be finite, |lat|<=90, "
                 "|lon|<=180 and not 0,0; got " + std::to_string(lat) + ", " + std::to_string(lon);
    out.ack = make_ack(cmd, MAV_RESULT_DENIED, sender_sysid, sender_compid);
    return out;
  }
  out.verdict = CommandVerdict::kAccepted;
  out.hint = ReLocalizationHint{lat, lon, t_s, sender_sysid, sender_compid};
  out.ack = make_ack(cmd, MAV_RESULT_ACCEPTED, sender_sysid, sender_compid);
  return out;
}

}  // namespace orthonav::fc

// Commands from the ground station: COMMAND_LONG MAV_CMD_USER_1 carries an operator
// re-localization hint (lat/lon in degrees in param5/param6). Decides the COMMAND_ACK and whether
// a hint event is raised. Pure: no I/O, the caller sends the ACK and routes the hint.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "mavlink/messages.hpp"

namespace orthonav::fc {

struct ReLocalizationHint {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double t_s = 0.0;        // when it arrived, on our clock
  uint8_t from_sysid = 0;  // who sent it (for the log)
  uint8_t from_compid = 0;
  double sigma_m = 200.0;  // how far off the operator may be (MAV_CMD_USER_1 carries none; the HTTP API may)
};

enum class CommandVerdict {
  kNotForUs,     // addressed to another system/component: no ACK
  kIgnored,      // broadcast command we do not handle: no ACK, someone else may
  kAccepted,     // hint raised, ACK ACCEPTED
  kDenied,       // hint rejected (not finite / out of range / 0,0), ACK DENIED
  kUnsupported,  // addressed to us but not a command we implement, ACK UNSUPPORTED
};

struct CommandOutcome {
  CommandVerdict verdict = CommandVerdict::kNotForUs;
  std::optional<mavlink::CommandAck> ack;
  std::optional<ReLocalizationHint> hint;
  std::string reason;  // for the log
};

CommandOutcome handle_command(const mavlink::CommandLong& cmd, uint8_t sender_sysid, uint8_t sender_compid,
                              uint8_t our_sysid, uint8_t our_compid, double t_s);

}  // namespace orthonav::fc

// Connection strings for the flight-controller link, parsed into a transport:
//   serial:/dev/ttyTHS1:921600[:rtscts]   udp://127.0.0.1:14550 (listen)   udpin:// (same)
//   udpout://192.168.1.10:14550 (send to)  tcp://127.0.0.1:5760 (client)
//   tcpin://127.0.0.1:5760 (serve one client at a time, as SITL does: the simulated autopilot)
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "link/transport.hpp"

namespace orthonav::link {

enum class ConnectionKind { kSerial, kUdpListen, kUdpOut, kTcp, kTcpListen };

struct ConnectionSpec {
  ConnectionKind kind = ConnectionKind::kSerial;
  std::string host;    // or the serial device path
  int port = 0;        // or the baud rate
  bool rtscts = false;
  std::string text;    // as given
};

// Throws std::invalid_argument explaining the accepted forms when `text` is not one of them.
ConnectionSpec parse_connection(std::string_view text);
bool looks_like_connection(std::string_view text);

std::unique_ptr<Transport> make_transport(const ConnectionSpec& spec);

}  // namespace orthonav::link

// TCP transport: a client (ArduPilot SITL's tcp:5760, a telemetry bridge) that connects with a
// timeout, or a server that accepts one client at a time (the simulated autopilot). TCP_NODELAY so
// small frames are not held back; a closed or reset connection reads as kClosed.
#pragma once

#include <string>

#include "link/fd_util.hpp"
#include "link/stream_transport.hpp"

namespace orthonav::link {

struct TcpConfig {
  std::string host;
  int port = 0;
  int connect_timeout_ms = 2000;  // listen: how long one open() waits for a client
  bool listen = false;            // serve host:port and take one client at a time
};

class TcpTransport final : public StreamTransport {
 public:
  explicit TcpTransport(TcpConfig cfg);
  std::string describe() const override;
  std::string open() override;

 private:
  TcpConfig cfg_;
  std::string accept_client();
  detail::UniqueFd listen_fd_;  // serving: kept open across clients
};

}  // namespace orthonav::link

// UDP transport. Listen mode (`udp://addr:port`) binds and replies to whoever sent the last
// datagram, so a restarted peer on a new port is picked up automatically; out mode
// (`udpout://host:port`) sends to a fixed address from an ephemeral port and takes replies there.
#pragma once

#include <sys/socket.h>

#include <mutex>
#include <string>

#include "link/fd_util.hpp"
#include "link/pi_mutex.hpp"
#include "link/transport.hpp"

namespace orthonav::link {

struct UdpConfig {
  std::string host;
  int port = 0;
  bool listen = true;
};

class UdpTransport final : public Transport {
 public:
  explicit UdpTransport(UdpConfig cfg);
  ~UdpTransport() override { close(); }
  std::string describe() const override;
  std::string open() override;
  void close() override;
  bool is_open() const override { return fd_.valid(); }
  IoResult read(std::span<uint8_t> buf, int timeout_ms) override;
  IoResult write(std::span<const uint8_t> frame) override;
  void pin_peer_to_last_sender() override;

  // The local port actually bound (useful with port 0 in tests).
  int local_port() const;

 private:
  UdpConfig cfg_;
  detail::UniqueFd fd_;
  // The reader thread updates the peer while senders use it: guarded, held only to copy an address.
  mutable PiMutex peer_mutex_;
  sockaddr_storage peer_{};
  socklen_t peer_len_ = 0;  // 0: no peer known yet (listen mode before the first datagram)
  sockaddr_storage last_from_{};
  socklen_t last_from_len_ = 0;
  bool pinned_ = false;     // listen: the peer is the autopilot, not the latest sender
};

// Resolves host:port (numeric or name) for a datagram or stream socket; "" on success else the reason.
std::string resolve(const std::string& host, int port, int socktype, sockaddr_storage& out, socklen_t& out_len);

}  // namespace orthonav::link

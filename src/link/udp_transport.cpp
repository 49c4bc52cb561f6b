#include "link/udp_transport.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

namespace orthonav::link {

std::string resolve(const std::string& host, int port, int socktype, sockaddr_storage& out, socklen_t& out_len) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = socktype;
  hints.ai_flags = AI_NUMERICSERV;
  addrinfo* res = nullptr;
  const std::string service = std::to_string(port);
  const int rc = ::getaddrinfo(host.empty() ? nullptr : host.c_str(), service.c_str(), &hints, &res);
  if (rc != 0 || !res) return "cannot resolve '" + host + "': " + ::gai_strerror(rc);
  std::memcpy(&out, res->ai_addr, res->ai_addrlen);
  out_len = res->ai_addrlen;
  ::freeaddrinfo(res);
  return {};
}

UdpTransport::UdpTransport(UdpConfig cfg) : cfg_(std::move(cfg)) {}

std::string UdpTransport::describe() const {
  return std::string(cfg_.listen ? "udp listen " : "udp to ") + cfg_.host + ":" + std::to_string(cfg_.port);
}

std::string UdpTransport::open() {
  close();
  sockaddr_storage addr{};
  socklen_t len = 0;
  if (auto err = resolve(cfg_.host, cfg_.port, SOCK_DGRAM, addr, len); !err.empty()) return err;
  detail::UniqueFd fd(::socket(addr.ss_family, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
  if (!fd.valid()) return "socket: " + detail::errno_text(errno);
  std::lock_guard lock(peer_mutex_);
  if (cfg_.listen) {
    // No SO_REUSEADDR: on UDP it would let a second program bind the same port and steal datagrams.
    if (::bind(fd.get(), reinterpret_cast<sockaddr*>(&addr), len) != 0)
      return "cannot listen on udp " + cfg_.host + ":" + std::to_string(cfg_.port) + ": " + detail::errno_text(errno) +
             (errno == EADDRINUSE ? " (another program, e.g. a ground station, holds the port)" : "");
    peer_len_ = 0;
    pinned_ = false;
  } else {
    peer_ = addr;
    peer_len_ = len;
  }
  fd_ = std::move(fd);
  return {};
}

void UdpTransport::close() { fd_.reset(); }

int UdpTransport::local_port() const {
  if (!fd_.valid()) return 0;
  sockaddr_storage a{};
  socklen_t l = sizeof a;
  if (::getsockname(fd_.get(), reinterpret_cast<sockaddr*>(&a), &l) != 0) return 0;
  if (a.ss_family == AF_INET) return ntohs(reinterpret_cast<sockaddr_in*>(&a)->sin_port);
  if (a.ss_family == AF_INET6) return ntohs(reinterpret_cast<sockaddr_in6*>(&a)->sin6_port);
  return 0;
}

IoResult UdpTransport::read(std::span<uint8_t> buf, int timeout_ms) {
  if (!fd_.valid()) return {IoStatus::kClosed, 0, "not open"};
  pollfd p{fd_.get(), POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r <= 0) return {r < 0 && errno != EINTR ? IoStatus::kError : IoStatus::kTimeout, 0,
                      r < 0 ? "poll: " + detail::errno_text(errno) : std::string()};
  sockaddr_storage from{};
  socklen_t from_len = sizeof from;
  const ssize_t n = ::recvfrom(fd_.get(), buf.data(), buf.size(), 0, reinterpret_cast<sockaddr*>(&from), &from_len);
  if (n < 0) {
    // ICMP port-unreachable from an earlier send surfaces here: the peer is away, not our socket.
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR || errno == ECONNREFUSED) return {IoStatus::kTimeout, 0, {}};
    return {IoStatus::kError, 0, "recvfrom: " + detail::errno_text(errno)};
  }
  if (cfg_.listen) {
    // Until the autopilot is known, reply to the latest sender; then only to the autopilot (the
    // link pins it on each of its frames, so an autopilot that restarts on a new port is followed,
    // and a ground station on the same port never takes GPS_INPUT over).
    std::lock_guard lock(peer_mutex_);
    last_from_ = from;
    last_from_len_ = from_len;
    if (!pinned_) {
      peer_ = from;
      peer_len_ = from_len;
    }
  }
  return {IoStatus::kOk, static_cast<std::size_t>(n), {}};
}

void UdpTransport::pin_peer_to_last_sender() {
  if (!cfg_.listen) return;
  std::lock_guard lock(peer_mutex_);
  if (last_from_len_ == 0) return;
  peer_ = last_from_;
  peer_len_ = last_from_len_;
  pinned_ = true;
}

IoResult UdpTransport::write(std::span<const uint8_t> frame) {
  if (!fd_.valid()) return {IoStatus::kClosed, 0, "not open"};
  sockaddr_storage peer;
  socklen_t peer_len;
  {
    std::lock_guard lock(peer_mutex_);
    peer = peer_;
    peer_len = peer_len_;
  }
  if (peer_len == 0) return {IoStatus::kWouldBlock, 0, "no peer yet (waiting for the first datagram)"};
  const ssize_t n = ::sendto(fd_.get(), frame.data(), frame.size(), MSG_DONTWAIT | MSG_NOSIGNAL,
                             reinterpret_cast<const sockaddr*>(&peer), peer_len);
  if (n == static_cast<ssize_t>(frame.size())) return {IoStatus::kOk, frame.size(), {}};
  if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS))
    return {IoStatus::kWouldBlock, 0, "socket buffer full"};
  if (n < 0 && errno == ECONNREFUSED) return {IoStatus::kWouldBlock, 0, "peer not listening"};
  return {IoStatus::kError, 0, "sendto: " + detail::errno_text(errno)};
}

}  // namespace orthonav::link

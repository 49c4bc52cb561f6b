#include "link/tcp_transport.hpp"

#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>

#include <cerrno>

#include "link/udp_transport.hpp"  // resolve()

namespace orthonav::link {

TcpTransport::TcpTransport(TcpConfig cfg) : StreamTransport(true), cfg_(std::move(cfg)) {}

std::string TcpTransport::describe() const {
  return (cfg_.listen ? "tcp server " : "tcp ") + cfg_.host + ":" + std::to_string(cfg_.port);
}

namespace {

// A non-blocking TCP socket for host:port (resolved into addr/len); "" or why not.
std::string stream_socket(const TcpConfig& cfg, detail::UniqueFd& fd, sockaddr_storage& addr, socklen_t& len) {
  if (auto err = resolve(cfg.host, cfg.port, SOCK_STREAM, addr, len); !err.empty()) return err;
  fd = detail::UniqueFd(::socket(addr.ss_family, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
  if (!fd.valid()) return "socket: " + detail::errno_text(errno);
  return {};
}

}  // namespace

std::string TcpTransport::accept_client() {
  const std::string where = cfg_.host + ":" + std::to_string(cfg_.port);
  if (!listen_fd_.valid()) {
    sockaddr_storage addr{};
    socklen_t len = 0;
    detail::UniqueFd fd;
    if (auto err = stream_socket(cfg_, fd, addr, len); !err.empty()) return err;
    const int one = 1;
    ::setsockopt(fd.get(), SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (::bind(fd.get(), reinterpret_cast<sockaddr*>(&addr), len) != 0)
      return "cannot listen on " + where + ": " + detail::errno_text(errno) + " (is another program serving it?)";
    if (::listen(fd.get(), 1) != 0) return "cannot listen on " + where + ": " + detail::errno_text(errno);
    listen_fd_ = std::move(fd);
  }
  pollfd p{listen_fd_.get(), POLLIN, 0};
  if (::poll(&p, 1, cfg_.connect_timeout_ms) <= 0) return "no client connected to " + where + " yet";
  detail::UniqueFd client(::accept4(listen_fd_.get(), nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC));
  if (!client.valid()) return "accept on " + where + ": " + detail::errno_text(errno);
  const int one = 1;
  ::setsockopt(client.get(), IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  adopt(std::move(client));
  return {};
}

std::string TcpTransport::open() {
  close();
  if (cfg_.listen) return accept_client();
  sockaddr_storage addr{};
  socklen_t len = 0;
  detail::UniqueFd fd;
  if (auto err = stream_socket(cfg_, fd, addr, len); !err.empty()) return err;
  const int one = 1;
  ::setsockopt(fd.get(), IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  ::setsockopt(fd.get(), SOL_SOCKET, SO_KEEPALIVE, &one, sizeof one);
  const std::string where = cfg_.host + ":" + std::to_string(cfg_.port);
  if (::connect(fd.get(), reinterpret_cast<sockaddr*>(&addr), len) != 0) {
    if (errno != EINPROGRESS) return "cannot connect to " + where + ": " + detail::errno_text(errno);
    pollfd p{fd.get(), POLLOUT, 0};
    const int r = ::poll(&p, 1, cfg_.connect_timeout_ms);
    if (r == 0) return "cannot connect to " + where + ": no answer within " + std::to_string(cfg_.connect_timeout_ms) + " ms";
    int soerr = 0;
    socklen_t sl = sizeof soerr;
    ::getsockopt(fd.get(), SOL_SOCKET, SO_ERROR, &soerr, &sl);
    if (r < 0 || soerr != 0)
      return "cannot connect to " + where + ": " + detail::errno_text(r < 0 ? errno : soerr) +
             (soerr == ECONNREFUSED ? " (is the autopilot / SITL running and serving this port?)" : "");
  }
  adopt(std::move(fd));
  return {};
}

}  // namespace orthonav::link

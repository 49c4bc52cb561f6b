#include "link/fd_util.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace orthonav::link::detail {

std::string errno_text(int err) { return std::string(std::strerror(err)) + " (errno " + std::to_string(err) + ")"; }

UniqueFd& UniqueFd::operator=(UniqueFd&& o) noexcept {
  if (this != &o) reset(o.release());
  return *this;
}

void UniqueFd::reset(int fd) {
  if (fd_ >= 0) ::close(fd_);
  fd_ = fd;
}

IoResult poll_read(int fd, std::span<uint8_t> buf, int timeout_ms) {
  pollfd p{fd, POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r < 0) {
    if (errno == EINTR) return {IoStatus::kTimeout, 0, {}};
    return {IoStatus::kError, 0, "poll: " + errno_text(errno)};
  }
  if (r == 0) return {IoStatus::kTimeout, 0, {}};
  if (p.revents & POLLNVAL) return {IoStatus::kClosed, 0, "descriptor no longer valid"};
  if ((p.revents & POLLIN) == 0 && (p.revents & (POLLHUP | POLLERR)))
    return {IoStatus::kClosed, 0, "hang-up (peer closed or device removed)"};
  const ssize_t n = ::read(fd, buf.data(), buf.size());
  if (n > 0) return {IoStatus::kOk, static_cast<std::size_t>(n), {}};
  if (n == 0) return {IoStatus::kClosed, 0, "end of stream (peer closed or device removed)"};
  if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return {IoStatus::kTimeout, 0, {}};
  if (errno == EIO || errno == ENXIO || errno == ENODEV || errno == ECONNRESET || errno == EPIPE)
    return {IoStatus::kClosed, 0, "read: " + errno_text(errno)};
  return {IoStatus::kError, 0, "read: " + errno_text(errno)};
}

namespace {
// send() on sockets so a vanished peer cannot raise SIGPIPE; plain write() on ttys.
ssize_t write_some(bool is_socket, int fd, const uint8_t* p, std::size_t n) {
  if (is_socket) return ::send(fd, p, n, MSG_NOSIGNAL | MSG_DONTWAIT);
  return ::write(fd, p, n);
}

IoResult write_error(int err) {
  if (err == EAGAIN || err == EWOULDBLOCK) return {IoStatus::kWouldBlock, 0, "kernel buffer full"};
  if (err == EPIPE || err == ECONNRESET || err == EIO || err == ENXIO || err == ENODEV || err == ENOTCONN)
    return {IoStatus::kClosed, 0, "write: " + errno_text(err)};
  return {IoStatus::kError, 0, "write: " + errno_text(err)};
}
}  // namespace

IoResult StreamWriter::flush(int fd) {
  while (tail_len_ > 0) {
    const ssize_t n = write_some(is_socket_, fd, tail_.data(), tail_len_);
    if (n < 0) {
      if (errno == EINTR) continue;
      return write_error(errno);
    }
    std::memmove(tail_.data(), tail_.data() + n, tail_len_ - static_cast<std::size_t>(n));
    tail_len_ -= static_cast<std::size_t>(n);
  }
  return {};
}

IoResult StreamWriter::write(int fd, std::span<const uint8_t> frame) {
  if (tail_len_ > 0) {
    IoResult f = flush(fd);
    if (f.status != IoStatus::kOk) return f;
  }
  std::size_t done = 0;
  while (done < frame.size()) {
    const ssize_t n = write_some(is_socket_, fd, frame.data() + done, frame.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      if ((errno == EAGAIN || errno == EWOULDBLOCK) && done > 0) break;  // keep the tail
      return write_error(errno);
    }
    done += static_cast<std::size_t>(n);
  }
  const std::size_t rest = frame.size() - done;
  if (rest > 0) {
    if (rest > tail_.size()) return {IoStatus::kError, done, "frame larger than the tail buffer"};
    std::memcpy(tail_.data(), frame.data() + done, rest);
    tail_len_ = rest;
  }
  return {IoStatus::kOk, frame.size(), {}};
}

}  // namespace orthonav::link::detail

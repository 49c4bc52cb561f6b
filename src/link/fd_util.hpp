// Internal helpers shared by the POSIX transports: an owned file descriptor, poll-based reads and
// a small tail buffer that completes frames the kernel only partly accepted.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "link/transport.hpp"

namespace orthonav::link::detail {

std::string errno_text(int err);

class UniqueFd {
 public:
  UniqueFd() = default;
  explicit UniqueFd(int fd) : fd_(fd) {}
  UniqueFd(const UniqueFd&) = delete;
  UniqueFd& operator=(const UniqueFd&) = delete;
  UniqueFd(UniqueFd&& o) noexcept : fd_(o.release()) {}
  UniqueFd& operator=(UniqueFd&& o) noexcept;
  ~UniqueFd() { reset(); }
  int get() const { return fd_; }
  bool valid() const { return fd_ >= 0; }
  int release() {
    const int f = fd_;
    fd_ = -1;
    return f;
  }
  void reset(int fd = -1);

 private:
  int fd_ = -1;
};

// poll() for readability then read(); maps EOF/EIO/POLLHUP to kClosed.
IoResult poll_read(int fd, std::span<uint8_t> buf, int timeout_ms);

// Frame-atomic writes on a non-blocking stream fd: a frame the kernel only partly takes has its tail
// kept here and sent first next time; while a tail is pending, new frames are refused (kWouldBlock).
class StreamWriter {
 public:
  explicit StreamWriter(bool is_socket) : is_socket_(is_socket) {}
  IoResult write(int fd, std::span<const uint8_t> frame);
  IoResult flush(int fd);
  void clear() { tail_len_ = 0; }
  bool pending() const { return tail_len_ > 0; }

 private:
  std::array<uint8_t, 512> tail_{};
  std::size_t tail_len_ = 0;
  bool is_socket_;
};

}  // namespace orthonav::link::detail

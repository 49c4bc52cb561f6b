// What the byte-stream transports (serial, TCP) share: one owned non-blocking file descriptor,
// poll-based reads and frame-atomic writes. A subclass opens the descriptor its own way and hands
// it over with adopt(); everything after that is the same for a UART and a socket.
#pragma once

#include "link/fd_util.hpp"
#include "link/transport.hpp"

namespace orthonav::link {

class StreamTransport : public Transport {
 public:
  ~StreamTransport() override { StreamTransport::close(); }
  void close() override;
  bool is_open() const override { return fd_.valid(); }
  IoResult read(std::span<uint8_t> buf, int timeout_ms) override;
  IoResult write(std::span<const uint8_t> frame) override;
  IoResult flush() override;

 protected:
  explicit StreamTransport(bool is_socket) : writer_(is_socket) {}
  // Takes over an opened, non-blocking descriptor (a partly written frame of the last one is dropped).
  void adopt(detail::UniqueFd fd);

 private:
  detail::UniqueFd fd_;
  detail::StreamWriter writer_;
};

}  // namespace orthonav::link

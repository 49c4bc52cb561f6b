// Serial port transport (UART to the autopilot, e.g. /dev/ttyTHS1 on a Jetson): termios raw 8N1,
// no flow control unless asked, exclusive open. A removed USB adapter reads as kClosed and is
// reopened by the link; a pseudo-terminal slave works the same way (tests use one).
#pragma once

#include <string>

#include "link/fd_util.hpp"
#include "link/transport.hpp"

namespace orthonav::link {

struct SerialConfig {
  std::string device;
  int baud = 115200;
  bool rtscts = false;  // hardware flow control
};

// True for the rates termios can set (57600..921600 and the common others).
bool is_supported_baud(int baud);

class SerialTransport final : public Transport {
 public:
  explicit SerialTransport(SerialConfig cfg);
  ~SerialTransport() override { close(); }
  std::string describe() const override;
  std::string open() override;
  void close() override;
  bool is_open() const override { return fd_.valid(); }
  IoResult read(std::span<uint8_t> buf, int timeout_ms) override;
  IoResult write(std::span<const uint8_t> frame) override;
  IoResult flush() override;

 private:
  SerialConfig cfg_;
  detail::UniqueFd fd_;
  detail::StreamWriter writer_{false};
};

}  // namespace orthonav::link

// Serial port transport (UART to the autopilot, e.g. /dev/ttyTHS1 on a Jetson): termios raw 8N1,
// no flow control unless asked, exclusive open. A removed USB adapter reads as kClosed and is
// reopened by the link; a pseudo-terminal slave works the same way (tests use one).
#pragma once

#include <string>

#include "link/stream_transport.hpp"

namespace orthonav::link {

struct SerialConfig {
  std::string device;
  int baud = 115200;
  bool rtscts = false;  // hardware flow control
};

// True for the rates termios can set (57600..921600 and the common others).
bool is_supported_baud(int baud);

class SerialTransport final : public StreamTransport {
 public:
  explicit SerialTransport(SerialConfig cfg);
  std::string describe() const override;
  std::string open() override;

 private:
  SerialConfig cfg_;
};

}  // namespace orthonav::link

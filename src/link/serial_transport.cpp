#include "link/serial_transport.hpp"

#include <fcntl.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>

namespace orthonav::link {

namespace {
speed_t to_speed(int baud) {
  switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 500000: return B500000;
    case 576000: return B576000;
    case 921600: return B921600;
    case 1000000: return B1000000;
    case 1500000: return B1500000;
    case 2000000: return B2000000;
    default: return B0;
  }
}
}  // namespace

bool is_supported_baud(int baud) { return to_speed(baud) != B0; }

SerialTransport::SerialTransport(SerialConfig cfg) : StreamTransport(false), cfg_(std::move(cfg)) {}

std::string SerialTransport::describe() const {
  return "serial " + cfg_.device + " @ " + std::to_string(cfg_.baud) + (cfg_.rtscts ? " rtscts" : "");
}

std::string SerialTransport::open() {
  close();
  const speed_t speed = to_speed(cfg_.baud);
  if (speed == B0) return "unsupported baud rate " + std::to_string(cfg_.baud);
  detail::UniqueFd fd(::open(cfg_.device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC));
  if (!fd.valid()) {
    const int err = errno;
    std::string hint;
    if (err == EACCES) hint = " (add the user to the 'dialout' group or run as root)";
    if (err == ENOENT) hint = " (device not present: check the cable / device name)";
    return "cannot open " + cfg_.device + ": " + detail::errno_text(err) + hint;
  }
  // Exclusive: a second process (e.g. a stray mavproxy) would steal bytes and corrupt both streams.
  if (::ioctl(fd.get(), TIOCEXCL) != 0 && errno != ENOTTY) {
    return "cannot lock " + cfg_.device + " for exclusive use: " + detail::errno_text(errno);
  }
  termios tio{};
  if (::tcgetattr(fd.get(), &tio) != 0) return cfg_.device + " is not a serial port: " + detail::errno_text(errno);
  ::cfmakeraw(&tio);
  tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | PARENB | CSIZE);
  tio.c_cflag |= CS8 | CLOCAL | CREAD;
  if (cfg_.rtscts) {
    tio.c_cflag |= CRTSCTS;
  } else {
    tio.c_cflag &= ~static_cast<tcflag_t>(CRTSCTS);
  }
  tio.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  ::cfsetispeed(&tio, speed);
  ::cfsetospeed(&tio, speed);
  if (::tcsetattr(fd.get(), TCSANOW, &tio) != 0)
    return "cannot configure " + cfg_.device + " (8N1 @ " + std::to_string(cfg_.baud) + "): " + detail::errno_text(errno);
  ::tcflush(fd.get(), TCIOFLUSH);  // stale bytes from before we owned the port
  adopt(std::move(fd));
  return {};
}

}  // namespace orthonav::link

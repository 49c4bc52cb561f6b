#include "link/stream_transport.hpp"

namespace orthonav::link {

void StreamTransport::close() {
  fd_.reset();
  writer_.clear();
}

void StreamTransport::adopt(detail::UniqueFd fd) {
  fd_ = std::move(fd);
  writer_.clear();
}

IoResult StreamTransport::read(std::span<uint8_t> buf, int timeout_ms) {
  if (!fd_.valid()) return {IoStatus::kClosed, 0, "not open"};
  return detail::poll_read(fd_.get(), buf, timeout_ms);
}

IoResult StreamTransport::write(std::span<const uint8_t> frame) {
  if (!fd_.valid()) return {IoStatus::kClosed, 0, "not open"};
  return writer_.write(fd_.get(), frame);
}

IoResult StreamTransport::flush() {
  if (!fd_.valid()) return {IoStatus::kClosed, 0, "not open"};
  return writer_.flush(fd_.get());
}

}  // namespace orthonav::link

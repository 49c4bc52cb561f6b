// Byte transports to the flight controller behind one interface: serial (termios), UDP (listen or
// send-to), TCP client. Non-blocking writes (a full kernel buffer drops a frame, it never stalls the
// caller); reads wait at most the given timeout. Errors are values with a readable reason.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

namespace orthonav::link {

enum class IoStatus {
  kOk,          // bytes moved (read: bytes > 0)
  kTimeout,     // read: nothing arrived in time
  kWouldBlock,  // write: kernel buffer full or no peer known yet; the frame was not sent
  kClosed,      // the endpoint went away (peer closed, device unplugged): reopen
  kError,       // any other failure; `error` says what
};

struct IoResult {
  IoStatus status = IoStatus::kOk;
  std::size_t bytes = 0;
  std::string error;
};

class Transport {
 public:
  virtual ~Transport() = default;
  // For logs: "serial /dev/ttyTHS1 @ 921600", "tcp 127.0.0.1:5760", ...
  virtual std::string describe() const = 0;
  // Opens the endpoint; returns "" on success, else an actionable reason. Safe to call again after close().
  virtual std::string open() = 0;
  virtual void close() = 0;
  virtual bool is_open() const = 0;
  // Waits up to timeout_ms for bytes. Called from one reader thread only.
  virtual IoResult read(std::span<uint8_t> buf, int timeout_ms) = 0;
  // Writes one whole frame or nothing (stream transports finish a partially written frame later,
  // from flush(), so the byte stream stays well formed). Never blocks.
  virtual IoResult write(std::span<const uint8_t> frame) = 0;
  // Pushes out the rest of a partially written frame, if any. Never blocks.
  virtual IoResult flush() { return {}; }
  // Datagram transports that reply to whoever sent last: from now on reply only to the sender of
  // the last datagram read (the autopilot), whoever else sends to the port. Reader thread only.
  virtual void pin_peer_to_last_sender() {}
};

}  // namespace orthonav::link

// A self-healing link over any Transport: one reader thread opens the endpoint, hands received
// bytes to a callback and, when the endpoint fails, closes it and reopens it with exponential
// back-off, logging each step. send() may be called from any thread and never blocks on I/O.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>

#include "link/pi_mutex.hpp"
#include "link/transport.hpp"

namespace orthonav::link {

struct LinkOptions {
  int read_timeout_ms = 50;
  std::chrono::milliseconds backoff_initial{250};
  std::chrono::milliseconds backoff_max{2000};  // short: an autopilot link should come back fast
  std::string name = "fc link";                 // prefix of the log lines
};

enum class SendResult { kSent, kNotConnected, kBusy, kError };

struct LinkStats {
  uint64_t bytes_in = 0;
  uint64_t bytes_out = 0;
  uint64_t frames_out = 0;
  uint64_t dropped_not_connected = 0;  // send() while the endpoint was down
  uint64_t dropped_busy = 0;           // kernel buffer full / no UDP peer yet
  uint64_t send_errors = 0;
  uint64_t connects = 0;
  uint64_t disconnects = 0;
  uint64_t open_failures = 0;
  bool connected = false;
};

class Link {
 public:
  using BytesHandler = std::function<void(std::span<const uint8_t> bytes, std::chrono::steady_clock::time_point arrival)>;
  using StateHandler = std::function<void(bool connected)>;
  // Called on the reader thread when a read timed out with nothing received.
  using IdleHandler = std::function<void(std::chrono::steady_clock::time_point now)>;

  Link(std::unique_ptr<Transport> transport, LinkOptions options, BytesHandler on_bytes, StateHandler on_state = {},
       IdleHandler on_idle = {});
  ~Link();
  Link(const Link&) = delete;
  Link& operator=(const Link&) = delete;

  void start();
  void stop();

  // One whole frame. Holds a mutex only around a non-blocking write syscall.
  SendResult send(std::span<const uint8_t> frame);

  bool connected() const { return open_.load(std::memory_order_acquire); }
  // From the bytes handler (reader thread): reply only to the sender of these bytes from now on
  // (UDP listen: the autopilot). No effect on point-to-point transports.
  void pin_peer_to_last_sender() { transport_->pin_peer_to_last_sender(); }
  LinkStats stats() const;
  std::string describe() const { return description_; }

 private:
  void run();
  void close_transport(const std::string& why);
  bool wait_backoff(std::chrono::milliseconds d);

  std::unique_ptr<Transport> transport_;
  LinkOptions opt_;
  BytesHandler on_bytes_;
  StateHandler on_state_;
  IdleHandler on_idle_;
  std::string description_;

  std::atomic<bool> running_{false};
  std::atomic<bool> open_{false};    // writers touch the transport only while this is true
  std::atomic<bool> broken_{false};  // a writer saw the endpoint fail; the reader reconnects
  PiMutex write_mutex_;  // on the GPS_INPUT send path: priority inheritance
  std::mutex wait_mutex_;
  std::condition_variable wait_cv_;
  std::thread thread_;

  std::atomic<uint64_t> bytes_in_{0}, bytes_out_{0}, frames_out_{0}, dropped_not_connected_{0}, dropped_busy_{0},
      send_errors_{0}, connects_{0}, disconnects_{0}, open_failures_{0};
};

}  // namespace orthonav::link

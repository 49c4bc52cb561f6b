#include "link/link.hpp"

#include <spdlog/spdlog.h>

#include <array>

namespace orthonav::link {

Link::Link(std::unique_ptr<Transport> transport, LinkOptions options, BytesHandler on_bytes, StateHandler on_state,
           IdleHandler on_idle)
    : transport_(std::move(transport)),
      opt_(std::move(options)),
      on_bytes_(std::move(on_bytes)),
      on_state_(std::move(on_state)),
      on_idle_(std::move(on_idle)),
      description_(transport_->describe()) {}

Link::~Link() { stop(); }

void Link::start() {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this] { run(); });
}

void Link::stop() {
  if (!running_.exchange(false)) return;
  {
    std::lock_guard lock(wait_mutex_);
  }
  wait_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (open_.load()) close_transport("");
}

SendResult Link::send(std::span<const uint8_t> frame) {
  if (!open_.load(std::memory_order_acquire)) {
    dropped_not_connected_.fetch_add(1, std::memory_order_relaxed);
    return SendResult::kNotConnected;
  }
  IoResult r;
  {
    std::lock_guard lock(write_mutex_);
    if (!open_.load(std::memory_order_relaxed)) {
      dropped_not_connected_.fetch_add(1, std::memory_order_relaxed);
      return SendResult::kNotConnected;
    }
    r = transport_->write(frame);
  }
  switch (r.status) {
    case IoStatus::kOk:
      bytes_out_.fetch_add(frame.size(), std::memory_order_relaxed);
      frames_out_.fetch_add(1, std::memory_order_relaxed);
      return SendResult::kSent;
    case IoStatus::kWouldBlock:
    case IoStatus::kTimeout:
      dropped_busy_.fetch_add(1, std::memory_order_relaxed);
      return SendResult::kBusy;
    case IoStatus::kClosed:
      broken_.store(true, std::memory_order_release);
      dropped_not_connected_.fetch_add(1, std::memory_order_relaxed);
      return SendResult::kNotConnected;
    case IoStatus::kError:
      send_errors_.fetch_add(1, std::memory_order_relaxed);
      return SendResult::kError;
  }
  return SendResult::kError;
}

LinkStats Link::stats() const {
  LinkStats s;
  s.bytes_in = bytes_in_.load();
  s.bytes_out = bytes_out_.load();
  s.frames_out = frames_out_.load();
  s.dropped_not_connected = dropped_not_connected_.load();
  s.dropped_busy = dropped_busy_.load();
  s.send_errors = send_errors_.load();
  s.connects = connects_.load();
  s.disconnects = disconnects_.load();
  s.open_failures = open_failures_.load();
  s.connected = open_.load();
  return s;
}

void Link::close_transport(const std::string& why) {
  // Writers touch the transport only under write_mutex_ and while open_ is set: clear it, wait for
  // a write in progress (a non-blocking syscall) to finish, then close outside the lock. Closing
  // may block (a tty draining its output) and must never hold up the GPS_INPUT thread.
  open_.store(false, std::memory_order_release);
  { std::lock_guard lock(write_mutex_); }
  transport_->close();
  broken_.store(false);
  if (!why.empty()) {
    disconnects_.fetch_add(1);
    if (on_state_) on_state_(false);
  }
}

bool Link::wait_backoff(std::chrono::milliseconds d) {
  std::unique_lock lock(wait_mutex_);
  return !wait_cv_.wait_for(lock, d, [this] { return !running_.load(); });
}

void Link::run() {
  std::array<uint8_t, 4096> buf;
  auto backoff = opt_.backoff_initial;
  std::string last_failure;
  auto last_failure_log = std::chrono::steady_clock::time_point{};
  uint64_t repeated_failures = 0;

  while (running_.load()) {
    if (!open_.load(std::memory_order_relaxed)) {
      // Writers do not touch the transport while open_ is false, so opening needs no lock.
      const std::string err = transport_->open();
      if (!err.empty()) {
        open_failures_.fetch_add(1);
        const auto now = std::chrono::steady_clock::now();
        // Say every new reason at once; repeat an unchanged one only every 10 s.
        if (err != last_failure || now - last_failure_log > std::chrono::seconds(10)) {
          spdlog::warn("{}: {}; retrying every {} ms at most{}", opt_.name, err, opt_.backoff_max.count(),
                       repeated_failures ? " (" + std::to_string(repeated_failures) + " failed attempts so far)" : "");
          last_failure = err;
          last_failure_log = now;
        }
        ++repeated_failures;
        if (!wait_backoff(backoff)) break;
        backoff = std::min(backoff * 2, opt_.backoff_max);
        continue;
      }
      open_.store(true, std::memory_order_release);
      connects_.fetch_add(1);
      spdlog::info("{}: connected ({}){}", opt_.name, description_,
                   connects_.load() > 1 ? " - link restored" : "");
      last_failure.clear();
      repeated_failures = 0;
      backoff = opt_.backoff_initial;
      if (on_state_) on_state_(true);
    }

    IoResult r = transport_->read(buf, opt_.read_timeout_ms);
    const auto arrival = std::chrono::steady_clock::now();
    if (r.status == IoStatus::kOk && r.bytes > 0) {
      bytes_in_.fetch_add(r.bytes, std::memory_order_relaxed);
      if (on_bytes_) on_bytes_(std::span<const uint8_t>(buf.data(), r.bytes), arrival);
    } else if (r.status == IoStatus::kTimeout && on_idle_) {
      on_idle_(arrival);
    }
    {
      // A writer holding the lock flushes the tail itself before its frame: never wait for it here.
      std::unique_lock lock(write_mutex_, std::try_to_lock);
      if (lock.owns_lock()) {
        IoResult f = transport_->flush();
        if (f.status == IoStatus::kClosed) broken_.store(true);
      }
    }
    if (r.status == IoStatus::kClosed || r.status == IoStatus::kError || broken_.load()) {
      const std::string why = !r.error.empty() ? r.error : "write failed";
      spdlog::warn("{}: lost ({}): {}; reconnecting in {} ms", opt_.name, description_, why, backoff.count());
      close_transport(why);
      if (!wait_backoff(backoff)) break;
      backoff = std::min(backoff * 2, opt_.backoff_max);
    }
  }
}

}  // namespace orthonav::link

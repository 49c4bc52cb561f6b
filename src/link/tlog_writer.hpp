// Records the flight-controller link to a .tlog (8-byte big-endian Unix microseconds + frame per
// record) that Mission Planner, MAVExplorer and pymavlink open. record() only copies into a
// pre-sized buffer under a short lock; a background thread does the file I/O, so a slow disk can
// never delay the GPS_INPUT loop (if the buffer fills, records are dropped and counted).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <span>
#include <thread>
#include <vector>

#include "link/pi_mutex.hpp"

namespace orthonav::link {

class TlogWriter {
 public:
  // Creates/truncates `path`; throws std::runtime_error with the path and reason if it cannot.
  explicit TlogWriter(const std::filesystem::path& path, std::size_t buffer_bytes = 4u << 20);
  ~TlogWriter();
  TlogWriter(const TlogWriter&) = delete;
  TlogWriter& operator=(const TlogWriter&) = delete;

  // Thread-safe, non-blocking. False: dropped (buffer full or closed).
  bool record(uint64_t unix_us, std::span<const uint8_t> frame);
  // Flushes everything recorded so far and stops the writer thread.
  void close();

  uint64_t records() const { return records_.load(); }
  uint64_t dropped() const { return dropped_.load(); }
  uint64_t write_errors() const { return write_errors_.load(); }

 private:
  void run();

  std::filesystem::path path_;
  std::FILE* file_ = nullptr;
  std::size_t cap_;
  std::vector<uint8_t> front_, back_;
  PiMutex mutex_;  // taken by the GPS_INPUT thread: priority inheritance
  std::condition_variable_any cv_;
  bool stop_ = false;
  std::thread thread_;
  std::atomic<uint64_t> records_{0}, dropped_{0}, write_errors_{0};
};

}  // namespace orthonav::link

#include "link/tlog_writer.hpp"

#include <spdlog/spdlog.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace orthonav::link {

TlogWriter::TlogWriter(const std::filesystem::path& path, std::size_t buffer_bytes) : path_(path), cap_(buffer_bytes) {
  file_ = std::fopen(path.c_str(), "wb");
  if (!file_)
    throw std::runtime_error("cannot create tlog '" + path.string() + "': " + std::strerror(errno) +
                             " (check the folder exists and is writable)");
  front_.reserve(cap_);
  back_.reserve(cap_);
  thread_ = std::thread([this] { run(); });
}

TlogWriter::~TlogWriter() { close(); }

bool TlogWriter::record(uint64_t unix_us, std::span<const uint8_t> frame) {
  {
    std::lock_guard lock(mutex_);
    if (stop_ || front_.size() + 8 + frame.size() > cap_) {
      dropped_.fetch_add(1, std::memory_order_relaxed);
      return false;
    }
    for (int i = 7; i >= 0; --i) front_.push_back(static_cast<uint8_t>(unix_us >> (8 * i)));
    front_.insert(front_.end(), frame.begin(), frame.end());  // within reserved capacity: no allocation
  }
  records_.fetch_add(1, std::memory_order_relaxed);
  return true;
}

void TlogWriter::close() {
  {
    std::lock_guard lock(mutex_);
    if (stop_) return;
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (file_) {
    std::fclose(file_);
    file_ = nullptr;
  }
}

void TlogWriter::run() {
  bool reported = false;
  for (;;) {
    bool stopping;
    {
      std::unique_lock lock(mutex_);
      cv_.wait_for(lock, std::chrono::milliseconds(200), [this] { return stop_; });
      std::swap(front_, back_);
      stopping = stop_;
    }
    if (!back_.empty()) {
      const std::size_t n = std::fwrite(back_.data(), 1, back_.size(), file_);
      if (n != back_.size() || std::fflush(file_) != 0) {
        write_errors_.fetch_add(1);
        if (!reported) spdlog::error("tlog {}: write failed: {} (recording continues, data lost)", path_.string(), std::strerror(errno));
        reported = true;
      }
      back_.clear();
    }
    if (stopping) {
      std::lock_guard lock(mutex_);
      if (front_.empty()) break;
    }
  }
}

}  // namespace orthonav::link

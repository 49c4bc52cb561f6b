// The sliding buffer the streaming decoders (Parser, TlogReader) read frames out of: bytes are
// appended at the end, consumed from the start, and moved down only when room is needed.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>

namespace orthonav::mavlink {

template <std::size_t N>
class ByteWindow {
 public:
  // Appends as much of `in` as fits; returns how many bytes it took.
  std::size_t fill(std::span<const uint8_t> in) {
    if (start_ > 0) {
      std::memmove(buf_.data(), buf_.data() + start_, end_ - start_);
      end_ -= start_;
      start_ = 0;
    }
    const std::size_t n = std::min(in.size(), N - end_);
    std::memcpy(buf_.data() + end_, in.data(), n);
    end_ += n;
    return n;
  }
  // Consumes up to n bytes from the start; returns how many.
  std::size_t drop(std::size_t n) {
    n = std::min(n, end_ - start_);
    start_ += n;
    return n;
  }
  // Forgets everything held; returns how many bytes that was.
  std::size_t clear() {
    const std::size_t n = size();
    start_ = end_ = 0;
    return n;
  }
  std::span<const uint8_t> view() const { return {buf_.data() + start_, end_ - start_}; }
  std::size_t size() const { return end_ - start_; }
  bool empty() const { return end_ == start_; }

 private:
  std::array<uint8_t, N> buf_{};
  std::size_t start_ = 0, end_ = 0;
};

}  // namespace orthonav::mavlink

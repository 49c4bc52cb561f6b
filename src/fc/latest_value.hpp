// Lock-free hand-over of "the latest value" from one producer thread to one consumer thread
// (a triple buffer). The GPS_INPUT timer reads the newest estimate through it without ever
// waiting for the thread that computes estimates.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <optional>
#include <type_traits>

namespace orthonav::fc {

template <class T>
class LatestValue {
  static_assert(std::is_copy_assignable_v<T>);

 public:
  // Producer only.
  void publish(const T& v) {
    slots_[back_] = v;
    // Hand the written slot over; take whichever slot was in the middle.
    const uint8_t prev = middle_.exchange(static_cast<uint8_t>(back_ | kFresh), std::memory_order_acq_rel);
    back_ = prev & kIndex;
  }

  // Consumer only. The newest published value, or nullopt if nothing was ever published.
  std::optional<T> read() {
    if (middle_.load(std::memory_order_relaxed) & kFresh) {
      const uint8_t prev = middle_.exchange(front_, std::memory_order_acq_rel);
      front_ = prev & kIndex;
      have_ = true;
    }
    if (!have_) return std::nullopt;
    return slots_[front_];
  }

 private:
  static constexpr uint8_t kFresh = 0x4;
  static constexpr uint8_t kIndex = 0x3;
  std::array<T, 3> slots_{};
  std::atomic<uint8_t> middle_{1};
  uint8_t back_ = 0;   // producer's
  uint8_t front_ = 2;  // consumer's
  bool have_ = false;  // consumer's
};

}  // namespace orthonav::fc

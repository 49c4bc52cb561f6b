// A relaxed atomic event counter: written by one thread, read by the status reporter.
#pragma once

#include <atomic>
#include <cstdint>

namespace orthonav::fc {

struct Counter {
  std::atomic<uint64_t> v{0};
  void inc(uint64_t n = 1) { v.fetch_add(n, std::memory_order_relaxed); }
  void set(uint64_t n) { v.store(n, std::memory_order_relaxed); }
  uint64_t get() const { return v.load(std::memory_order_relaxed); }
};

}  // namespace orthonav::fc

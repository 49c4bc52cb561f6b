// The ESKF's history for exact delayed fusion: every IMU sample (an "epoch"), a checkpoint of the
// whole filter core every few epochs, and a log of every measurement in canonical order. A late
// measurement is inserted into the log, the filter restored from the checkpoint before it and
// re-run over the stored IMU and measurements: the same operations in the same order as if it had
// arrived on time, so the result is identical. Fixed capacity, allocated once; no heap per step.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "estimation/aid_source.hpp"

namespace orthonav::estimation::eskf {

struct ImuRecord {
  double t_s = 0.0;
  Eigen::Vector3d gyro_radps = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_mps2 = Eigen::Vector3d::Zero();
  bool has_sample = false;  // false: an epoch without IMU (start-up, or the clock driven by a measurement)
};

// A fixed-capacity FIFO that drops its oldest entry when full (counted by the caller): for what the
// filter hands out (events, queued outcomes) when nobody takes it in time. Allocated once.
template <typename T>
class DropOldestRing {
 public:
  void reset(size_t capacity) {
    buf_.assign(std::max<size_t>(capacity, 1), T{});
    head_ = count_ = 0;
  }
  // Returns false when the ring was full and its oldest entry was dropped to make room.
  bool push(const T& v) {
    bool kept_all = true;
    if (count_ == buf_.size()) {
      head_ = (head_ + 1) % buf_.size();
      --count_;
      kept_all = false;
    }
    buf_[(head_ + count_) % buf_.size()] = v;
    ++count_;
    return kept_all;
  }
  // Appends every entry, oldest first, to out and empties the ring; returns how many.
  size_t take(std::vector<T>& out) {
    const size_t n = count_;
    for (size_t i = 0; i < n; ++i) out.push_back(buf_[(head_ + i) % buf_.size()]);
    head_ = count_ = 0;
    return n;
  }
  void clear() { head_ = count_ = 0; }
  size_t size() const { return count_; }

 private:
  std::vector<T> buf_;
  size_t head_ = 0, count_ = 0;
};

// IMU epochs by sequence number, oldest overwritten first.
class ImuRing {
 public:
  void reset(size_t capacity) {
    buf_.assign(std::max<size_t>(capacity, 2), ImuRecord{});
    first_ = next_ = 0;
  }
  int64_t push(const ImuRecord& r) {
    const int64_t seq = next_++;
    buf_[static_cast<size_t>(seq) % buf_.size()] = r;
    if (next_ - first_ > static_cast<int64_t>(buf_.size())) first_ = next_ - static_cast<int64_t>(buf_.size());
    return seq;
  }
  bool contains(int64_t seq) const { return seq >= first_ && seq < next_; }
  ImuRecord& at(int64_t seq) { return buf_[static_cast<size_t>(seq) % buf_.size()]; }
  const ImuRecord& at(int64_t seq) const { return buf_[static_cast<size_t>(seq) % buf_.size()]; }
  int64_t oldest() const { return first_; }
  int64_t newest() const { return next_ - 1; }
  bool empty() const { return next_ == first_; }
  // The last epoch with t <= t_s, or -1 when t_s precedes every stored epoch.
  int64_t floor_epoch(double t_s) const {
    if (empty() || t_s < at(first_).t_s) return -1;
    int64_t lo = first_, hi = next_ - 1;  // invariant: t(lo) <= t_s
    while (lo < hi) {
      const int64_t mid = lo + (hi - lo + 1) / 2;
      if (at(mid).t_s <= t_s) lo = mid; else hi = mid - 1;
    }
    return lo;
  }
  // The gyro averaged over [a_s, b_s] as the filter integrates it: each sample held until the next
  // (the last one to b_s), epochs without a sample skipped. False when no sample covers any of it.
  bool mean_gyro(double a_s, double b_s, Eigen::Vector3d* mean_radps) const {
    if (empty() || !(b_s > a_s)) return false;
    const int64_t start = std::max(floor_epoch(a_s), first_);
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    double w = 0.0;
    for (int64_t e = start; e < next_ && at(e).t_s < b_s; ++e) {
      const double lo = std::max(a_s, at(e).t_s);
      const double hi = e + 1 < next_ ? std::min(b_s, at(e + 1).t_s) : b_s;
      if (!at(e).has_sample || !(hi > lo)) continue;
      sum += (hi - lo) * at(e).gyro_radps;
      w += hi - lo;
    }
    if (!(w > 0.0)) return false;
    *mean_radps = sum / w;
    return true;
  }
  size_t memory_bytes() const { return buf_.capacity() * sizeof(ImuRecord); }

 private:
  std::vector<ImuRecord> buf_;
  int64_t first_ = 0, next_ = 0;
};

// Checkpoints of a filter core at epochs that are multiples of `every`.
template <class Core>
class CheckpointRing {
 public:
  void reset(size_t slots, int every) {
    every_ = std::max(1, every);
    slots_.assign(std::max<size_t>(slots, 2), Slot{});
  }
  int every() const { return every_; }
  bool due(int64_t epoch) const { return epoch % every_ == 0; }
  void store(int64_t epoch, const Core& core) {
    Slot& s = slots_[slot_of(epoch)];
    s.epoch = epoch;
    s.core = core;
  }
  // The checkpoint at the largest multiple of `every` <= epoch, if it is still held.
  const Core* at_or_before(int64_t epoch, int64_t* found_epoch) const {
    if (epoch < 0) return nullptr;
    const int64_t e = epoch - epoch % every_;
    const Slot& s = slots_[slot_of(e)];
    if (s.epoch != e) return nullptr;
    if (found_epoch) *found_epoch = e;
    return &s.core;
  }
  size_t memory_bytes() const { return slots_.capacity() * sizeof(Slot); }

 private:
  struct Slot {
    int64_t epoch = -1;
    Core core{};
  };
  size_t slot_of(int64_t epoch) const { return static_cast<size_t>(epoch / every_) % slots_.size(); }
  std::vector<Slot> slots_;
  int every_ = 8;
};

// What the log holds. At equal time stamps records are fused in this order, whatever order they
// arrived in (so on-time and late arrivals give the same sequence).
enum class RecordKind : uint8_t { kAttitude, kAltitude, kVisualOdometry, kSatellite, kHint, kClone, kHeading };

struct MeasurementRecord {
  int64_t epoch = -1;       // IMU epoch it is fused at (last epoch with t <= t_s)
  double t_s = 0.0;         // measurement time
  RecordKind kind = RecordKind::kClone;
  uint64_t seq = 0;         // arrival order (last tie-break)
  bool processed = false;   // events are reported the first time only
  bool queued = false;      // submit answered kQueued: its first outcome is reported (QueuedOutcome)
  FusionOutcome outcome = FusionOutcome::kNone;
  Eigen::Vector3d z = Eigen::Vector3d::Zero();      // rpy rad | alt m | lat, lon deg | VO d_ne m, heading offset rad | yaw rad
  Eigen::Matrix2d r = Eigen::Matrix2d::Zero();      // 2x2 covariance (NE models), m^2 | (0,0): yaw variance, rad^2
  double t0_s = 0.0;                                // VO interval start
  double lever_m = 0.0;                             // satellite fix, clone, VO end: the camera's height above the ground
  bool tilt_from_filter = false;                    // satellite fix: placed with the filter's roll/pitch
};

inline bool record_before(const MeasurementRecord& a, const MeasurementRecord& b) {
  if (a.epoch != b.epoch) return a.epoch < b.epoch;
  if (a.t_s != b.t_s) return a.t_s < b.t_s;
  if (a.kind != b.kind) return a.kind < b.kind;
  return a.seq < b.seq;
}

// Sorted, capacity fixed at reset (inserts shift within the reserved storage).
class MeasurementLog {
 public:
  void reset(size_t capacity) {
    v_.clear();
    v_.reserve(capacity);
    capacity_ = capacity;
  }
  bool full() const { return v_.size() >= capacity_; }
  // Returns the index of the inserted record.
  size_t insert(const MeasurementRecord& r) {
    auto it = std::upper_bound(v_.begin(), v_.end(), r, record_before);
    return static_cast<size_t>(v_.insert(it, r) - v_.begin());
  }
  void prune_before(int64_t epoch) {
    auto it = std::find_if(v_.begin(), v_.end(), [&](const MeasurementRecord& m) { return m.epoch >= epoch; });
    v_.erase(v_.begin(), it);
  }
  void drop_oldest() {
    if (!v_.empty()) v_.erase(v_.begin());
  }
  size_t first_at_or_after(int64_t epoch) const {
    auto it = std::lower_bound(v_.begin(), v_.end(), epoch,
                               [](const MeasurementRecord& m, int64_t e) { return m.epoch < e; });
    return static_cast<size_t>(it - v_.begin());
  }
  size_t size() const { return v_.size(); }
  MeasurementRecord& operator[](size_t i) { return v_[i]; }
  const MeasurementRecord& operator[](size_t i) const { return v_[i]; }
  const MeasurementRecord* find_seq(uint64_t seq) const {
    for (auto it = v_.rbegin(); it != v_.rend(); ++it) {
      if (it->seq == seq) return &*it;
    }
    return nullptr;
  }
  size_t memory_bytes() const { return v_.capacity() * sizeof(MeasurementRecord); }

 private:
  std::vector<MeasurementRecord> v_;
  size_t capacity_ = 0;
};

}  // namespace orthonav::estimation::eskf

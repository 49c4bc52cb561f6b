#include "estimation/output_predictor.hpp"

#include <bit>
#include <thread>

namespace orthonav::estimation::eskf {

namespace {

// flags/times 4, nominal state 16, IMU sample 7, [p; v] covariance 36, noise 1, anchors 6,
// force_matching 1, origin 3.
static_assert(OutputPredictor::kWords == 4 + 16 + 7 + 36 + 1 + 6 + 1 + 3, "PublishedState packing");

class Writer {
 public:
  explicit Writer(std::array<double, OutputPredictor::kWords>& out) : out_(out) {}
  void put(double v) { out_[i_++] = v; }
  void put(bool v) { put(v ? 1.0 : 0.0); }
  template <class M>
  void put_all(const M& m) {
    for (Eigen::Index k = 0; k < m.size(); ++k) put(m.data()[k]);
  }
  size_t used() const { return i_; }

 private:
  std::array<double, OutputPredictor::kWords>& out_;
  size_t i_ = 0;
};

class Reader {
 public:
  explicit Reader(const std::array<double, OutputPredictor::kWords>& in) : in_(in) {}
  double get() { return in_[i_++]; }
  bool get_bool() { return get() != 0.0; }
  template <class M>
  void get_all(M& m) {
    for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = get();
  }

 private:
  const std::array<double, OutputPredictor::kWords>& in_;
  size_t i_ = 0;
};

}  // namespace

OutputPredictor::Packed OutputPredictor::pack(const PublishedState& s) {
  Packed p{};
  Writer w(p);
  w.put(s.initialized);
  w.put(s.numerical_ok);
  w.put(s.t_s);
  w.put(s.t_last_input_s);
  w.put_all(s.x.p_ned_m);
  w.put_all(s.x.v_ned_mps);
  w.put_all(s.x.q_body_to_ned.coeffs());
  w.put_all(s.x.b_accel_mps2);
  w.put_all(s.x.b_gyro_radps);
  w.put(s.has_imu);
  w.put_all(s.gyro_radps);
  w.put_all(s.accel_mps2);
  w.put_all(s.p_pv);
  w.put(s.accel_noise_density);
  w.put(s.anchors.startup_s);
  w.put(s.anchors.sat_fused_s);
  w.put(s.anchors.vo_fused_s);
  w.put(s.anchors.hint_fused_s);
  w.put(s.anchors.vo_active);
  w.put(s.anchors.matching_throttled);
  w.put(s.force_matching);
  w.put(s.origin.lat_deg);
  w.put(s.origin.lon_deg);
  w.put(s.origin.alt_m);
  return p;
}

PublishedState OutputPredictor::unpack(const Packed& p) {
  PublishedState s;
  Reader r(p);
  s.initialized = r.get_bool();
  s.numerical_ok = r.get_bool();
  s.t_s = r.get();
  s.t_last_input_s = r.get();
  r.get_all(s.x.p_ned_m);
  r.get_all(s.x.v_ned_mps);
  r.get_all(s.x.q_body_to_ned.coeffs());
  r.get_all(s.x.b_accel_mps2);
  r.get_all(s.x.b_gyro_radps);
  s.has_imu = r.get_bool();
  r.get_all(s.gyro_radps);
  r.get_all(s.accel_mps2);
  r.get_all(s.p_pv);
  s.accel_noise_density = r.get();
  s.anchors.startup_s = r.get();
  s.anchors.sat_fused_s = r.get();
  s.anchors.vo_fused_s = r.get();
  s.anchors.hint_fused_s = r.get();
  s.anchors.vo_active = r.get_bool();
  s.anchors.matching_throttled = r.get_bool();
  s.force_matching = r.get_bool();
  s.origin.lat_deg = r.get();
  s.origin.lon_deg = r.get();
  s.origin.alt_m = r.get();
  return s;
}

void OutputPredictor::publish(const PublishedState& state) {
  const Packed p = pack(state);
  // Odd sequence = write in progress. Release fence: the odd value is visible before any word.
  const uint64_t q = seq_.load(std::memory_order_relaxed);
  seq_.store(q + 1, std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  for (size_t i = 0; i < kWords; ++i) words_[i].store(std::bit_cast<uint64_t>(p[i]), std::memory_order_relaxed);
  seq_.store(q + 2, std::memory_order_release);
}

PublishedState OutputPredictor::latest() const {
  Packed p{};
  for (int attempt = 0;; ++attempt) {
    const uint64_t q0 = seq_.load(std::memory_order_acquire);
    if ((q0 & 1u) == 0) {
      for (size_t i = 0; i < kWords; ++i) p[i] = std::bit_cast<double>(words_[i].load(std::memory_order_relaxed));
      std::atomic_thread_fence(std::memory_order_acquire);
      if (seq_.load(std::memory_order_relaxed) == q0) break;
    }
    // A publish overlapped: it takes ~100 ns, unless the writer was descheduled mid-way.
    if (attempt > 64) std::this_thread::yield();
  }
  return unpack(p);
}

GpsOutputSnapshot OutputPredictor::predict(double t_s) const {
  const PublishedState s = latest();
  if (!s.initialized) {
    GpsOutputSnapshot o;
    o.t_s = t_s;
    return o;
  }
  const geo::LocalFrame frame(s.origin);
  return make_gps_output(s, t_s, config_, frame);
}

}  // namespace orthonav::estimation::eskf

#include "sim/imu.hpp"

#include <cmath>

#include "geo/attitude.hpp"
#include "sim/sim_error.hpp"

namespace orthonav::sim {

ImuNoiseModel ImuNoiseModel::noiseless() {
  ImuNoiseModel m;
  m.gyro_noise_density_radps_per_rthz = 0.0;
  m.gyro_bias_instability_radps = 0.0;
  m.gyro_turn_on_bias_sigma_radps = 0.0;
  m.gyro_scale_factor_sigma = 0.0;
  m.accel_noise_density_mps2_per_rthz = 0.0;
  m.accel_bias_instability_mps2 = 0.0;
  m.accel_turn_on_bias_sigma_mps2 = 0.0;
  m.accel_scale_factor_sigma = 0.0;
  return m;
}

std::vector<dataset::ImuSample> exact_imu(const Trajectory& trajectory) {
  const auto& st = trajectory.states();
  const double dt = trajectory.dt_s();
  const Eigen::Vector3d g_ned(0.0, 0.0, kGravityMps2);
  std::vector<dataset::ImuSample> imu(st.size() - 1);
  for (size_t k = 0; k + 1 < st.size(); ++k) {
    dataset::ImuSample& s = imu[k];
    s.t_s = st[k].t_s;
    s.gyro_radps = geo::quat_log(st[k].q_body_to_ned.conjugate() * st[k + 1].q_body_to_ned) / dt;
    const Eigen::Vector3d a_ned = (st[k + 1].v_ned_mps - st[k].v_ned_mps) / dt;
    s.accel_mps2 = st[k].q_body_to_ned.conjugate() * (a_ned - g_ned);
  }
  return imu;
}

namespace {

// First-order Gauss-Markov process with steady-state sigma and correlation time tau.
class GaussMarkov3 {
 public:
  GaussMarkov3(double sigma, double tau_s, double dt_s, Rng& rng) : sigma_(sigma) {
    phi_ = tau_s > 0.0 ? std::exp(-dt_s / tau_s) : 0.0;
    drive_ = sigma * std::sqrt(1.0 - phi_ * phi_);
    for (int i = 0; i < 3; ++i) x_[i] = rng.normal(sigma);  // start in steady state
  }
  const Eigen::Vector3d& value() const { return x_; }
  void step(Rng& rng) {
    if (sigma_ == 0.0) return;
    for (int i = 0; i < 3; ++i) x_[i] = phi_ * x_[i] + rng.normal(drive_);
  }

 private:
  double sigma_, phi_ = 0.0, drive_ = 0.0;
  Eigen::Vector3d x_ = Eigen::Vector3d::Zero();
};

Eigen::Vector3d normal3(Rng& rng, double sigma) { return {rng.normal(sigma), rng.normal(sigma), rng.normal(sigma)}; }

}  // namespace

struct ImuErrorGenerator::Impl {
  Impl(const ImuNoiseModel& m, uint64_t seed, double dt)
      : rng(seed),
        e{normal3(rng, m.gyro_turn_on_bias_sigma_radps), normal3(rng, m.accel_turn_on_bias_sigma_mps2),
          Eigen::Vector3d::Ones() + normal3(rng, m.gyro_scale_factor_sigma),
          Eigen::Vector3d::Ones() + normal3(rng, m.accel_scale_factor_sigma)},
        gyro_bias(m.gyro_bias_instability_radps, m.gyro_bias_correlation_time_s, dt, rng),
        accel_bias(m.accel_bias_instability_mps2, m.accel_bias_correlation_time_s, dt, rng),
        // Discrete white noise of a held sample: sigma = density * sqrt(rate).
        gyro_sigma(m.gyro_noise_density_radps_per_rthz * std::sqrt(1.0 / dt)),
        accel_sigma(m.accel_noise_density_mps2_per_rthz * std::sqrt(1.0 / dt)) {}
  Rng rng;  // first: the members below draw from it in declaration order
  ImuErrors e;
  GaussMarkov3 gyro_bias, accel_bias;
  double gyro_sigma, accel_sigma;
};

ImuErrorGenerator::ImuErrorGenerator(const ImuNoiseModel& model, uint64_t seed, double dt_s) {
  if (!(dt_s > 0.0) || !std::isfinite(dt_s)) throw SimError("IMU samples must have increasing timestamps");
  impl_ = std::make_unique<Impl>(model, seed, dt_s);
}
ImuErrorGenerator::~ImuErrorGenerator() = default;

dataset::ImuSample ImuErrorGenerator::apply(const dataset::ImuSample& exact) {
  Impl& m = *impl_;
  dataset::ImuSample out;
  out.t_s = exact.t_s;
  out.gyro_radps = m.e.gyro_scale.cwiseProduct(exact.gyro_radps) + m.e.gyro_turn_on_bias_radps + m.gyro_bias.value() +
                   normal3(m.rng, m.gyro_sigma);
  out.accel_mps2 = m.e.accel_scale.cwiseProduct(exact.accel_mps2) + m.e.accel_turn_on_bias_mps2 +
                   m.accel_bias.value() + normal3(m.rng, m.accel_sigma);
  m.gyro_bias.step(m.rng);
  m.accel_bias.step(m.rng);
  return out;
}

const ImuErrors& ImuErrorGenerator::errors() const { return impl_->e; }

std::vector<dataset::ImuSample> add_imu_errors(const std::vector<dataset::ImuSample>& exact, const ImuNoiseModel& m,
                                               uint64_t seed, ImuErrors* realised) {
  if (exact.size() < 2) return exact;
  ImuErrorGenerator gen(m, seed, exact[1].t_s - exact[0].t_s);
  std::vector<dataset::ImuSample> out(exact.size());
  for (size_t k = 0; k < exact.size(); ++k) out[k] = gen.apply(exact[k]);
  if (realised) *realised = gen.errors();
  return out;
}

TelemetrySynth::TelemetrySynth(const TelemetryNoiseModel& model, uint64_t seed)
    : model_(model), rng_(seed), slow_rng_(derive_seed(seed, "ahrs-slow-tilt")) {
  yaw_bias_rad_ = rng_.normal(model_.yaw_bias_turn_on_sigma_rad);  // drawn either way: the seed's streams stay
  if (model_.yaw_bias_turn_on_rad) yaw_bias_rad_ = *model_.yaw_bias_turn_on_rad;
  if (model_.roll_pitch_slow_sigma_rad > 0.0) {  // started in its stationary distribution
    slow_roll_rad_ = slow_rng_.normal(model_.roll_pitch_slow_sigma_rad);
    slow_pitch_rad_ = slow_rng_.normal(model_.roll_pitch_slow_sigma_rad);
  }
}

AutopilotReport TelemetrySynth::report(double t_s, double truth_alt_m, const Eigen::Quaterniond& q_body_to_ned) {
  const double dt = std::max(0.0, t_s - last_t_s_);
  last_t_s_ = t_s;
  baro_drift_m_ += rng_.normal(model_.baro_drift_random_walk_m_per_rts * std::sqrt(dt));
  yaw_bias_rad_ += rng_.normal(model_.yaw_bias_random_walk_rad_per_rts * std::sqrt(dt));
  if (model_.roll_pitch_slow_sigma_rad > 0.0) {
    // Exact discretisation of the Gauss-Markov process: x <- phi x + sigma sqrt(1 - phi^2) n.
    const double phi = std::exp(-dt / std::max(model_.roll_pitch_slow_tau_s, 1e-3));
    const double q = model_.roll_pitch_slow_sigma_rad * std::sqrt(1.0 - phi * phi);
    slow_roll_rad_ = phi * slow_roll_rad_ + slow_rng_.normal(q);
    slow_pitch_rad_ = phi * slow_pitch_rad_ + slow_rng_.normal(q);
  }
  const geo::EulerRad e = geo::euler_from_quat(q_body_to_ned);
  AutopilotReport r;
  r.alt_m = truth_alt_m + baro_drift_m_ + rng_.normal(model_.baro_noise_sigma_m);
  r.roll_deg = geo::rad2deg(geo::wrap_pi(e.roll + slow_roll_rad_ + rng_.normal(model_.roll_pitch_noise_sigma_rad)));
  r.pitch_deg = geo::rad2deg(e.pitch + slow_pitch_rad_ + rng_.normal(model_.roll_pitch_noise_sigma_rad));
  r.yaw_deg = geo::rad2deg(geo::wrap_pi(e.yaw + yaw_bias_rad_ + rng_.normal(model_.yaw_noise_sigma_rad)));
  return r;
}

}  // namespace orthonav::sim

// ESKF cost on one core: IMU prediction (whole on_imu step and the covariance maths alone),
// measurement updates (maths alone and through the filter), a 400 ms late fix with its replay, a
// camera frame with and without the exposure window's wait, the GPS_INPUT predictor call, and the
// history buffer's memory.
#include <benchmark/benchmark.h>

#include <random>

#include "estimation/eskf.hpp"
#include "estimation/eskf_measurements.hpp"
#include "estimation/eskf_update.hpp"
#include "estimation/strapdown.hpp"
#include "geo/attitude.hpp"

using namespace orthonav::estimation;
using namespace orthonav::estimation::eskf;
namespace geo = orthonav::geo;

namespace {

constexpr double kRate = 200.0;

struct Stream {
  std::vector<double> t;
  std::vector<Eigen::Vector3d> gyro, accel;
};

// A gently turning, level flight at 25 m/s (exact specific force, small noise).
Stream make_stream(size_t n) {
  Stream s;
  std::mt19937_64 rng(1);
  std::normal_distribution<double> nd(0.0, 1.0);
  const double w = 0.05;  // rad/s yaw rate
  for (size_t k = 0; k < n; ++k) {
    s.t.push_back(static_cast<double>(k) / kRate);
    s.gyro.emplace_back(1e-3 * nd(rng), 1e-3 * nd(rng), w);
    s.accel.emplace_back(0.02 * nd(rng), 25.0 * w + 0.02 * nd(rng), -orthonav::estimation::kGravityMps2);
  }
  return s;
}

void start(Eskf& f) {
  InitialFix fix;
  fix.position = {46.8, 10.2, 500.0};
  fix.v_ned_mps = Eigen::Vector3d(25.0, 0.0, 0.0);
  f.initialize(fix);
  f.fuse_attitude(0.0, {0.0, 0.0, 0.0});
}

// Runs the filter for `seconds` with attitude, baro, frames/VO and fixes (realistic P, clones).
void warm(Eskf& f, const Stream& s, size_t n, size_t* k) {
  double last_frame = 0.0;
  f.mark_frame(0.0);
  for (; *k < n; ++*k) {
    const double t = s.t[*k];
    f.on_imu(t, s.gyro[*k], s.accel[*k]);
    if (*k % 67 == 0 && *k > 0) {
      f.fuse_attitude(t, geo::euler_from_quat(f.state().q_body_to_ned));
      f.fuse_altitude(t, 500.0 - f.state().p_ned_m.z());
      f.fuse_vo(last_frame, t, Eigen::Vector2d(25.0 * (t - last_frame), 0.0), 0.25 * Eigen::Matrix2d::Identity());
      f.mark_frame(t);
      last_frame = t;
    }
  }
}

void BM_PredictOnImu(benchmark::State& state) {
  const size_t n = 2000000;
  static const Stream s = make_stream(n);
  Eskf f;
  start(f);
  size_t k = 1;
  warm(f, s, 2000, &k);
  for (auto _ : state) {
    if (k == n) {
      state.PauseTiming();
      start(f);
      k = 1;
      state.ResumeTiming();
    }
    f.on_imu(s.t[k], s.gyro[k], s.accel[k]);
    ++k;
  }
  state.counters["history_KiB"] = static_cast<double>(f.history_memory_bytes()) / 1024.0;
}
BENCHMARK(BM_PredictOnImu);

void BM_PropagateCovarianceOnly(benchmark::State& state) {
  NominalState x;
  x.q_body_to_ned = geo::quat_from_euler({0.3, 0.05, 1.0});
  AugCov p = AugCov::Identity() * 0.1;
  const ImuNoise noise;
  const HeadingBiasNoise heading;
  const VoScaleNoise scale;
  const CameraTiltNoise tilt;
  const AhrsTiltNoise ahrs_tilt;
  const CameraTimeNoise camera_time;
  const Eigen::Vector3d g(0.01, 0.02, 0.1), a(0.1, 2.0, -9.8);
  for (auto _ : state) {
    propagate_covariance(p, x, g, a, 1.0 / kRate, noise, heading, scale, tilt, ahrs_tilt, camera_time);
    benchmark::DoNotOptimize(p.data());
  }
}
BENCHMARK(BM_PropagateCovarianceOnly);

template <int M>
void BM_UpdateMaths(benchmark::State& state) {
  Eskf f;
  start(f);
  static const Stream s = make_stream(4000);
  size_t k = 1;
  warm(f, s, 4000, &k);
  const AugCov p0 = f.augmented_covariance();
  NominalState x = f.state();
  Clones clones = f.clones();
  Eigen::Matrix<double, M, kAugSize> h = Eigen::Matrix<double, M, kAugSize>::Zero();
  for (int i = 0; i < M; ++i) h(i, i < 2 ? i : 8) = 1.0;
  const Eigen::Matrix<double, M, 1> y = Eigen::Matrix<double, M, 1>::Constant(0.1);
  const Eigen::Matrix<double, M, M> r = Eigen::Matrix<double, M, M>::Identity() * 4.0;
  AugCov p = p0;
  for (auto _ : state) {
    p = p0;
    const UpdateResult<M> u = kalman_update<M>(p, y, h, r, 1e9);
    inject_correction(x, clones, p, u.dx);
    benchmark::DoNotOptimize(p.data());
  }
}
BENCHMARK(BM_UpdateMaths<1>)->Name("BM_UpdateMaths/altitude_1d");
BENCHMARK(BM_UpdateMaths<2>)->Name("BM_UpdateMaths/position_2d");
BENCHMARK(BM_UpdateMaths<3>)->Name("BM_UpdateMaths/attitude_3d");

// Through the filter: an IMU step plus one on-time satellite fix (subtract BM_PredictOnImu).
void BM_ImuStepPlusOnTimeFix(benchmark::State& state) {
  const size_t n = 2000000;
  static const Stream s = make_stream(n);
  Eskf f;
  start(f);
  size_t k = 1;
  warm(f, s, 2000, &k);
  for (auto _ : state) {
    if (k == n) {
      state.PauseTiming();
      start(f);
      k = 1;
      state.ResumeTiming();
    }
    f.on_imu(s.t[k], s.gyro[k], s.accel[k]);
    f.fuse_position_ne(s.t[k], f.state().p_ned_m.head<2>(), 25.0 * Eigen::Matrix2d::Identity());
    ++k;
  }
}
BENCHMARK(BM_ImuStepPlusOnTimeFix);

// A fix 400 ms late: roll back to the checkpoint before it, fuse, re-run ~80 IMU steps.
void BM_FixFused400MsLate(benchmark::State& state) {
  const size_t n = 2000000;
  static const Stream s = make_stream(n);
  Eskf f;
  start(f);
  size_t k = 1;
  warm(f, s, 2000, &k);
  const size_t lag = static_cast<size_t>(0.4 * kRate);
  for (auto _ : state) {
    state.PauseTiming();
    for (int i = 0; i < 67 && k < n; ++i, ++k) f.on_imu(s.t[k], s.gyro[k], s.accel[k]);
    if (k >= n) {
      start(f);
      k = 1;
      warm(f, s, 2000, &k);
    }
    state.ResumeTiming();
    f.fuse_position_ne(s.t[k - lag], f.state().p_ned_m.head<2>(), 25.0 * Eigen::Matrix2d::Identity());
  }
}
BENCHMARK(BM_FixFused400MsLate);

// One camera frame's worth of filter work at 3 fps: 67 IMU steps, a VO displacement and the next clone.
// Arg 1: camera measurements wait until the IMU has passed their stamp by rate_window_s, then a replay
// fuses them (the default); arg 0: fused at once (session 17's model). The difference is the wait's cost.
void BM_CameraFrame(benchmark::State& state) {
  const size_t n = 2000000;
  static const Stream s = make_stream(n);
  EskfConfig cfg;
  if (state.range(0) == 0) cfg.camera_time.rate_window_s = 0.0;
  Eskf f(cfg);
  size_t k = 1;
  double last = 0.0;
  auto restart = [&] {
    start(f);
    k = 1;
    warm(f, s, 2000, &k);
    last = f.time_s();
    f.mark_frame(last);
  };
  restart();
  for (auto _ : state) {
    if (k + 67 >= n) {
      state.PauseTiming();
      restart();
      state.ResumeTiming();
    }
    for (int i = 0; i < 67; ++i, ++k) f.on_imu(s.t[k], s.gyro[k], s.accel[k]);
    const double t = s.t[k - 1];
    f.fuse_vo(last, t, Eigen::Vector2d(25.0 * (t - last), 0.0), 0.25 * Eigen::Matrix2d::Identity());
    f.mark_frame(t);
    last = t;
  }
  state.counters["replays_per_frame"] =
      benchmark::Counter(static_cast<double>(f.counters().replays), benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_CameraFrame)->Arg(1)->Arg(0);

void BM_PredictorForGpsInput(benchmark::State& state) {
  Eskf f;
  start(f);
  static const Stream s = make_stream(4000);
  size_t k = 1;
  warm(f, s, 4000, &k);
  const double t = f.time_s() + 0.05;
  for (auto _ : state) {
    GpsOutputSnapshot g = f.predictor().predict(t);
    benchmark::DoNotOptimize(g);
  }
}
BENCHMARK(BM_PredictorForGpsInput);

}  // namespace

BENCHMARK_MAIN();

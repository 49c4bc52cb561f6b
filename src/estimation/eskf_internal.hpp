// Helpers shared by the filter's translation units (eskf.cpp, eskf_intake.cpp, eskf_fusion.cpp,
// eskf_control.cpp); not part of the filter's interface.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "estimation/eskf_state.hpp"

namespace orthonav::estimation::eskf::detail {

inline constexpr size_t kEventCapacity = 128;
inline constexpr double kCloneTimeToleranceS = 1e-6;

inline bool finite3(const Eigen::Vector3d& v) { return v.allFinite(); }

// A stated 2x2 covariance made usable: symmetric, finite, eigenvalues >= min_sigma^2.
inline bool sanitize_cov2(Eigen::Matrix2d& r, double min_sigma_m) {
  if (!r.allFinite()) return false;
  r = 0.5 * (r + r.transpose());
  if (!(r(0, 0) > 0.0) || !(r(1, 1) > 0.0) || r.determinant() <= 0.0) return false;
  const double half_trace = 0.5 * (r(0, 0) + r(1, 1)), half_diff = 0.5 * (r(0, 0) - r(1, 1));
  const double lambda_min = half_trace - std::sqrt(half_diff * half_diff + r(0, 1) * r(0, 1));
  const double floor = min_sigma_m * min_sigma_m;
  if (lambda_min < floor) r += (floor - lambda_min) * Eigen::Matrix2d::Identity();
  return true;
}

// Noise variance for a scalar measurement whose error has a part that does not average out (baro
// drift, a map's registration error): never let the posterior variance of the observed quantity go
// below floor^2. Deweighting the measurement keeps every correlation consistent (adding variance
// afterwards would turn a constant error into fresh white noise).
inline double floor_noise(double prior_var, double r_var, double floor_sigma) {
  const double f2 = floor_sigma * floor_sigma;
  if (!(prior_var > f2 * (1.0 + 1e-9))) return 1e12 * std::max(1.0, f2);  // already at the floor: no information
  return std::max(r_var, prior_var * f2 / (prior_var - f2));
}

inline void zero_rows_cols(AugCov& p, int offset, int size) {
  p.middleRows(offset, size).setZero();
  p.middleCols(offset, size).setZero();
}

}  // namespace orthonav::estimation::eskf::detail

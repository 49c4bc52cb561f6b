#include "sim/terrain.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "maps/dem.hpp"
#include "sim/random.hpp"
#include "sim/sim_error.hpp"

namespace orthonav::sim {

Misregistration Misregistration::draw(double rms_m, double wavelength_m, double offset_m, uint64_t seed) {
  Misregistration m;
  Rng rng(derive_seed(seed, "misregistration"));
  const double dir = rng.uniform(0.0, 2.0 * std::numbers::pi);
  m.offset_ne_m = offset_m * Eigen::Vector2d(std::cos(dir), std::sin(dir));
  m.field_n = SmoothField(rms_m, wavelength_m, derive_seed(seed, "misreg-n"));
  m.field_e = SmoothField(rms_m, wavelength_m, derive_seed(seed, "misreg-e"));
  return m;
}

SmoothField::SmoothField(double rms, double wavelength_m, uint64_t seed, int components) : rms_(rms) {
  if (!(rms > 0.0)) {
    rms_ = 0.0;
    return;
  }
  if (!(wavelength_m > 0.0) || components < 1) throw SimError("smooth field: wavelength and components must be positive");
  Rng rng(seed);
  for (int i = 0; i < components; ++i) {
    const double dir = rng.uniform(0.0, 2.0 * std::numbers::pi);
    const double lambda = wavelength_m * std::pow(2.0, rng.uniform(-1.0, 1.0));
    const double k = 2.0 * std::numbers::pi / lambda;
    waves_.push_back({k * std::cos(dir), k * std::sin(dir), rng.uniform(0.0, 2.0 * std::numbers::pi)});
  }
  // Each cosine has variance 1/2: sum of n has n/2; scale to the RMS asked for.
  amplitude_ = rms * std::sqrt(2.0 / components);
}

double SmoothField::at(double north_m, double east_m) const {
  double s = 0.0;
  for (const Wave& w : waves_) s += std::cos(w.kn * north_m + w.ke * east_m + w.phase);
  return amplitude_ * s;
}

Terrain Terrain::flat(double ground_down_m) {
  Terrain t;
  t.min_down_ = t.max_down_ = ground_down_m;
  return t;
}

Terrain Terrain::sampled(double north0_m, double east0_m, double extent_north_m, double extent_east_m,
                         double spacing_m, const std::function<double(double, double)>& down_m) {
  if (!(spacing_m > 0.0) || !(extent_north_m > 0.0) || !(extent_east_m > 0.0))
    throw SimError("terrain: the grid needs a positive spacing and extent");
  Terrain t;
  t.n0_ = north0_m;
  t.e0_ = east0_m;
  t.spacing_ = spacing_m;
  t.rows_ = static_cast<int>(std::ceil(extent_north_m / spacing_m)) + 1;
  t.cols_ = static_cast<int>(std::ceil(extent_east_m / spacing_m)) + 1;
  if (static_cast<double>(t.rows_) * t.cols_ > 4.0e7) throw SimError("terrain: grid too large; use a coarser spacing");
  t.down_.resize(static_cast<size_t>(t.rows_) * t.cols_);
  t.min_down_ = std::numeric_limits<double>::infinity();
  t.max_down_ = -std::numeric_limits<double>::infinity();
  for (int r = 0; r < t.rows_; ++r) {
    for (int c = 0; c < t.cols_; ++c) {
      const double d = down_m(north0_m + r * spacing_m, east0_m + c * spacing_m);
      if (!std::isfinite(d)) throw SimError("terrain: a height is not finite");
      t.down_[static_cast<size_t>(r) * t.cols_ + c] = static_cast<float>(d);
      t.min_down_ = std::min(t.min_down_, d);
      t.max_down_ = std::max(t.max_down_, d);
    }
  }
  return t;
}

Terrain Terrain::from_world(const geo::LocalFrame& frame, double ground_elevation_m, const maps::Dem* dem,
                            const SmoothField& relief, double north0_m, double east0_m, double extent_north_m,
                            double extent_east_m, double spacing_m) {
  if (!dem && relief.rms() == 0.0) return flat(0.0);
  return sampled(north0_m, east0_m, extent_north_m, extent_east_m, spacing_m, [&](double n, double e) {
    const geo::LatLonAlt p = frame.from_ned({n, e, 0.0});
    double h = ground_elevation_m;
    if (dem) {
      if (const auto z = dem->elevation_m({p.lat_deg, p.lon_deg})) h = *z;
    }
    h += relief.at(n, e);
    // Exact: the tangent plane's down of a point at height h above the ellipsoid there.
    return frame.to_ned({p.lat_deg, p.lon_deg, h}).z();
  });
}

double Terrain::down_m(double north_m, double east_m) const {
  if (is_flat()) return min_down_;
  const double x = std::clamp((east_m - e0_) / spacing_, 0.0, cols_ - 1.0);
  const double y = std::clamp((north_m - n0_) / spacing_, 0.0, rows_ - 1.0);
  const int c = std::min(static_cast<int>(x), cols_ - 2), r = std::min(static_cast<int>(y), rows_ - 2);
  const double fx = x - c, fy = y - r;
  const float* p = &down_[static_cast<size_t>(r) * cols_ + c];
  const double a = p[0] + fx * (p[1] - p[0]);
  const double b = p[cols_] + fx * (p[cols_ + 1] - p[cols_]);
  return a + fy * (b - a);
}

std::optional<Eigen::Vector3d> Terrain::intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& dir) const {
  if (!(dir.z() > 1e-9)) return std::nullopt;
  auto above = [&](double t) {  // > 0 while the ray is above the ground
    const Eigen::Vector3d p = o + t * dir;
    return down_m(p.x(), p.y()) - p.z();
  };
  if (above(0.0) <= 0.0) return std::nullopt;
  if (is_flat()) return o + dir * ((min_down_ - o.z()) / dir.z());
  // March from where the ray reaches the highest ground to where it passes the lowest, in steps of
  // half a grid cell horizontally, then bisect the first crossing (the first hit: occlusion).
  double t = std::max(0.0, (min_down_ - o.z()) / dir.z());
  const double t_end = (max_down_ - o.z()) / dir.z() + 1e-6;
  const double horiz = std::hypot(dir.x(), dir.y());
  const double step = horiz > 1e-12 ? 0.5 * spacing_ / horiz : t_end - t + 1.0;
  double t_prev = t;
  while (above(t) > 0.0) {
    if (t >= t_end) return o + t_end * dir;  // numerically at the lowest ground
    t_prev = t;
    t = std::min(t + step, t_end);
  }
  double lo = t_prev, hi = t;
  for (int i = 0; i < 40 && hi - lo > 1e-6; ++i) {
    const double mid = 0.5 * (lo + hi);
    (above(mid) > 0.0 ? lo : hi) = mid;
  }
  return o + hi * dir;
}

}  // namespace orthonav::sim

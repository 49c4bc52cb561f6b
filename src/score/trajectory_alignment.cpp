#include "score/trajectory_alignment.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <numbers>

namespace orthonav::score {

Eigen::Vector2d Alignment2d::apply(const Eigen::Vector2d& p) const {
  const double a = rotation_deg * std::numbers::pi / 180.0;
  return scale * Eigen::Rotation2Dd(a).toRotationMatrix() * p + translation_m;
}

Alignment2d align_tracks(const std::vector<Eigen::Vector2d>& est, const std::vector<Eigen::Vector2d>& truth,
                         bool with_scale) {
  Alignment2d out;
  const size_t n = est.size();
  if (n < 3 || truth.size() != n) return out;
  Eigen::Matrix2Xd src(2, n), dst(2, n);
  for (size_t i = 0; i < n; ++i) {
    if (!est[i].allFinite() || !truth[i].allFinite()) return out;
    src.col(Eigen::Index(i)) = est[i];
    dst.col(Eigen::Index(i)) = truth[i];
  }
  // Degenerate when either track has (almost) no extent: rotation and scale are then undefined.
  const auto extent = [](const Eigen::Matrix2Xd& m) { return (m.colwise() - m.rowwise().mean()).norm(); };
  if (extent(src) < 1e-6 || extent(dst) < 1e-6) return out;
  // Dynamic-size operands: GCC 12 warns falsely (-Wstringop-overread) inside Eigen's fixed-size 2-row umeyama.
  const Eigen::Matrix3d t = Eigen::umeyama(Eigen::MatrixXd(src), Eigen::MatrixXd(dst), with_scale);
  if (!t.allFinite()) return out;
  const Eigen::Matrix2d sr = t.topLeftCorner<2, 2>();
  out.scale = std::sqrt(std::abs(sr.determinant()));
  out.rotation_deg = std::atan2(sr(1, 0), sr(0, 0)) * 180.0 / std::numbers::pi;
  out.translation_m = t.topRightCorner<2, 1>();
  double sum2 = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const double r = (sr * est[i] + out.translation_m - truth[i]).norm();
    out.residual_m.push_back(r);
    sum2 += r * r;
  }
  out.rms_m = std::sqrt(sum2 / double(n));
  out.final_m = out.residual_m.back();
  out.ok = true;
  return out;
}

double path_length_m(const std::vector<Eigen::Vector2d>& track) {
  double len = 0.0;
  for (size_t i = 1; i < track.size(); ++i) len += (track[i] - track[i - 1]).norm();
  return len;
}

}  // namespace orthonav::score

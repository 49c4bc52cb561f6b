// Trajectory alignment for scoring relative motion (visual odometry without an absolute anchor):
// the least-squares 2-D similarity (or rigid) transform from an estimated track onto the truth
// (Umeyama's method, Eigen::umeyama), and the residuals after it.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace orthonav::score {

struct Alignment2d {
  bool ok = false;
  double rotation_deg = 0.0;  // counter-clockwise in the (east, north) plane
  double scale = 1.0;
  Eigen::Vector2d translation_m = Eigen::Vector2d::Zero();
  double rms_m = 0.0;         // RMS distance after alignment (absolute trajectory error)
  double final_m = 0.0;       // distance of the last point after alignment
  std::vector<double> residual_m;
  Eigen::Vector2d apply(const Eigen::Vector2d& p) const;
};

// est and truth: the same instants in order, (east, north) metres. with_scale = false fits a
// rigid transform (rotation + translation) only. Needs at least 3 points and some extent.
Alignment2d align_tracks(const std::vector<Eigen::Vector2d>& est, const std::vector<Eigen::Vector2d>& truth,
                         bool with_scale);

// Length of a polyline (m).
double path_length_m(const std::vector<Eigen::Vector2d>& track);

}  // namespace orthonav::score

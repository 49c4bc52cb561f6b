#include "vision/camera_geometry.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace orthonav::vision {

namespace {

bool finite(double x) { return std::isfinite(x); }

// Bilinear lookup in a grid of samples taken every `step` pixels (grid(j, i) at pixel (i*step, j*step)).
cv::Vec2f grid_at(const cv::Mat& grid, int step, int u, int v) {
  const double gx = double(u) / step, gy = double(v) / step;
  const int i0 = std::min(int(gx), grid.cols - 2), j0 = std::min(int(gy), grid.rows - 2);
  const float fx = float(gx - i0), fy = float(gy - j0);
  const cv::Vec2f a = grid.at<cv::Vec2f>(j0, i0), b = grid.at<cv::Vec2f>(j0, i0 + 1);
  const cv::Vec2f c = grid.at<cv::Vec2f>(j0 + 1, i0), d = grid.at<cv::Vec2f>(j0 + 1, i0 + 1);
  // A missing corner poisons the cell, so invalid regions never get interpolated garbage.
  if (a[0] < -1e5f || b[0] < -1e5f || c[0] < -1e5f || d[0] < -1e5f) return {-1e6f, -1e6f};
  return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy;
}

}  // namespace

GroundProjector::GroundProjector(const geo::CameraModel& camera, const geo::EulerRad& attitude, double height_agl_m,
                                 HeightBelow height_below)
    : camera_(camera), height_m_(height_agl_m), height_below_(std::move(height_below)) {
  valid_ = camera.width_px > 0 && camera.height_px > 0 && camera.fx_px > 0 && camera.fy_px > 0 && finite(camera.cx_px) &&
           finite(camera.cy_px) && finite(attitude.roll) && finite(attitude.pitch) && finite(attitude.yaw) &&
           finite(height_agl_m) && height_agl_m > 1.0 && camera.q_cam_to_body.norm() > 0.5;
  for (double d : camera.distortion) valid_ = valid_ && finite(d);
  if (!valid_) return;
  r_cam_to_ned_ = geo::quat_from_euler(attitude).toRotationMatrix() * camera.q_cam_to_body.normalized().toRotationMatrix();
  k_ = (cv::Mat_<double>(3, 3) << camera.fx_px, 0, camera.cx_px, 0, camera.fy_px, camera.cy_px, 0, 0, 1);
  dist_ = cv::Mat(1, 5, CV_64F);
  for (int i = 0; i < 5; ++i) dist_.at<double>(i) = camera.distortion[size_t(i)];
}

double GroundProjector::nadir_gsd_m() const {
  return valid_ ? height_m_ / std::sqrt(camera_.fx_px * camera_.fy_px) : 0.0;
}

double GroundProjector::height_below_at(const Eigen::Vector2d& en_m) const {
  if (!height_below_) return height_m_;
  const double h = height_below_(en_m);
  return finite(h) ? h : height_m_;
}

std::optional<Eigen::Vector2d> GroundProjector::ray_to_ground(const Eigen::Vector3d& ray_cam) const {
  const Eigen::Vector3d d = r_cam_to_ned_ * ray_cam;
  const double n = d.norm();
  if (!(n > 0) || d.z() < std::sin(kMinDepressionRad) * n) return std::nullopt;
  // The ray reaches the plane h metres below the camera at (east, north) = h / d.z * (d.y, d.x).
  const auto at_depth = [&](double h) { const double t = h / d.z(); return Eigen::Vector2d(t * d.y(), t * d.x()); };
  Eigen::Vector2d g = at_depth(height_m_);
  if (!height_below_) return g;
  for (int k = 0; k < kTerrainIterations; ++k) {
    const double h = height_below_at(g);
    if (!(h > 1.0)) return std::nullopt;  // terrain at or above the camera along this ray
    const Eigen::Vector2d next = at_depth(h);
    const double step_m = (next - g).norm();
    g = next;
    if (step_m < kTerrainToleranceM) return g;
  }
  return std::nullopt;
}

std::optional<Eigen::Vector2d> GroundProjector::pixel_to_ground_en_m(const cv::Point2d& px) const {
  if (!valid_ || !finite(px.x) || !finite(px.y)) return std::nullopt;
  std::vector<cv::Point2d> in{px}, out;
  cv::undistortPoints(in, out, k_, dist_);
  return ray_to_ground({out[0].x, out[0].y, 1.0});
}

void GroundProjector::pixels_to_ground_en_m(const std::vector<cv::Point2f>& px, std::vector<Eigen::Vector2d>& en_m,
                                            std::vector<unsigned char>& ok) const {
  en_m.assign(px.size(), Eigen::Vector2d::Zero());
  ok.assign(px.size(), 0);
  if (!valid_ || px.empty()) return;
  std::vector<cv::Point2f> norm;
  cv::undistortPoints(px, norm, k_, dist_);
  for (size_t i = 0; i < px.size(); ++i) {
    if (!finite(norm[i].x) || !finite(norm[i].y)) continue;
    if (auto g = ray_to_ground({norm[i].x, norm[i].y, 1.0})) {
      en_m[i] = *g;
      ok[i] = 1;
    }
  }
}

std::optional<cv::Point2d> GroundProjector::ground_en_to_pixel(const Eigen::Vector2d& en_m) const {
  if (!valid_) return std::nullopt;
  const Eigen::Vector3d p_ned(en_m.y(), en_m.x(), height_below_at(en_m));
  const Eigen::Vector3d c = r_cam_to_ned_.transpose() * p_ned;
  // Only points in front of the camera and below the depression limit are imaged consistently.
  if (c.z() <= 1e-6 || p_ned.z() < std::sin(kMinDepressionRad) * p_ned.norm()) return std::nullopt;
  const double x = c.x() / c.z(), y = c.y() / c.z();
  const auto& k = camera_.distortion;
  const double r2 = x * x + y * y;
  const double radial = 1 + k[0] * r2 + k[1] * r2 * r2 + k[4] * r2 * r2 * r2;
  const double xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x);
  const double yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y;
  return cv::Point2d(camera_.fx_px * xd + camera_.cx_px, camera_.fy_px * yd + camera_.cy_px);
}

std::vector<Eigen::Vector2d> GroundProjector::footprint_en_m(int samples_per_edge) const {
  std::vector<Eigen::Vector2d> out;
  if (!valid_) return out;
  const int n = std::max(1, samples_per_edge);
  const double w = camera_.width_px - 1.0, h = camera_.height_px - 1.0;
  std::vector<cv::Point2f> px;
  for (int i = 0; i < n; ++i) {
    const double f = double(i) / n;
    px.emplace_back(float(f * w), 0.f);
    px.emplace_back(float(w), float(f * h));
    px.emplace_back(float((1 - f) * w), float(h));
    px.emplace_back(0.f, float((1 - f) * h));
  }
  // Interior samples keep a partly-over-the-horizon frame's footprint meaningful.
  for (int j = 1; j < n; ++j)
    for (int i = 1; i < n; ++i) px.emplace_back(float(w * i / n), float(h * j / n));
  std::vector<Eigen::Vector2d> en;
  std::vector<unsigned char> ok;
  pixels_to_ground_en_m(px, en, ok);
  for (size_t i = 0; i < en.size(); ++i)
    if (ok[i]) out.push_back(en[i]);
  return out;
}

cv::Mat to_grey8(const cv::Mat& frame) {
  if (frame.empty() || frame.dims != 2 || frame.rows < 2 || frame.cols < 2) return {};
  cv::Mat src = frame;
  if (src.depth() != CV_8U) {
    double lo = 0, hi = 0;
    cv::minMaxLoc(src.reshape(1), &lo, &hi);
    if (!(hi > lo) || !finite(lo) || !finite(hi)) return {};
    src.convertTo(src, CV_8U, 255.0 / (hi - lo), -lo * 255.0 / (hi - lo));
  }
  cv::Mat grey;
  switch (src.channels()) {
    case 1: grey = src; break;
    case 3: cv::cvtColor(src, grey, cv::COLOR_BGR2GRAY); break;
    case 4: cv::cvtColor(src, grey, cv::COLOR_BGRA2GRAY); break;
    default: return {};
  }
  return grey;
}

OrthoImage orthorectify(const cv::Mat& frame, const GroundProjector& projector, double gsd_m, int max_side_px) {
  OrthoImage o;
  if (!projector.valid() || !(gsd_m > 0) || !finite(gsd_m) || max_side_px < 8) return o;
  cv::Mat grey = to_grey8(frame);
  if (grey.empty()) return o;
  const auto fp = projector.footprint_en_m(8);
  if (fp.size() < 8) return o;
  Eigen::Vector2d lo(1e18, 1e18), hi(-1e18, -1e18);
  for (const auto& p : fp) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double half = 0.5 * max_side_px * gsd_m;
  lo = lo.cwiseMax(Eigen::Vector2d(-half, -half));
  hi = hi.cwiseMin(Eigen::Vector2d(half, half));
  const int w = int(std::floor((hi.x() - lo.x()) / gsd_m)) + 1, h = int(std::floor((hi.y() - lo.y()) / gsd_m)) + 1;
  if (w < 8 || h < 8) return o;
  o.gsd_m = gsd_m;
  o.origin_en_m = {lo.x(), hi.y()};

  // Pre-filter: when the output is much coarser than the frame, average first (no aliasing).
  const double scale = std::min(1.0, 1.25 * projector.nadir_gsd_m() / gsd_m);
  cv::Mat src = grey;
  if (scale < 0.8) cv::resize(grey, src, cv::Size(), scale, scale, cv::INTER_AREA);
  const double sx = double(src.cols) / grey.cols, sy = double(src.rows) / grey.rows;

  // Exact projection every 4 px, bilinear in between: the flat-ground mapping is smooth.
  constexpr int kStep = 4;
  const int gw = (w + kStep - 1) / kStep + 1, gh = (h + kStep - 1) / kStep + 1;
  cv::Mat grid(gh, gw, CV_32FC2);
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) {
      const auto px = projector.ground_en_to_pixel(o.pixel_to_en_m(i * kStep, j * kStep));
      const bool in = px && px->x > -2 && px->y > -2 && px->x < grey.cols + 1 && px->y < grey.rows + 1;
      grid.at<cv::Vec2f>(j, i) = in ? cv::Vec2f(float((px->x + 0.5) * sx - 0.5), float((px->y + 0.5) * sy - 0.5))
                                    : cv::Vec2f(-1e6f, -1e6f);
    }
  cv::Mat map_xy(h, w, CV_32FC2);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) map_xy.at<cv::Vec2f>(v, u) = grid_at(grid, kStep, u, v);
  cv::remap(src, o.image, map_xy, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::Mat ones(src.size(), CV_8UC1, cv::Scalar(255));
  cv::remap(ones, o.valid, map_xy, cv::noArray(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  return o;
}

cv::Mat render_camera_view(const cv::Mat& ground_bgr, double ground_gsd_m, const cv::Point2d& nadir_px,
                           const GroundProjector& projector) {
  if (!projector.valid() || ground_bgr.empty() || !(ground_gsd_m > 0)) return {};
  const auto& cam = projector.camera();
  constexpr int kStep = 4;
  const int gw = (cam.width_px + kStep - 1) / kStep + 1, gh = (cam.height_px + kStep - 1) / kStep + 1;
  std::vector<cv::Point2f> px;
  px.reserve(size_t(gw * gh));
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) px.emplace_back(float(i * kStep), float(j * kStep));
  std::vector<Eigen::Vector2d> en;
  std::vector<unsigned char> ok;
  projector.pixels_to_ground_en_m(px, en, ok);
  cv::Mat grid(gh, gw, CV_32FC2);
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) {
      const size_t k = size_t(j * gw + i);
      grid.at<cv::Vec2f>(j, i) = ok[k] ? cv::Vec2f(float(nadir_px.x + en[k].x() / ground_gsd_m),
                                                   float(nadir_px.y - en[k].y() / ground_gsd_m))
                                       : cv::Vec2f(-1e6f, -1e6f);
    }
  cv::Mat map_xy(cam.height_px, cam.width_px, CV_32FC2);
  for (int v = 0; v < cam.height_px; ++v)
    for (int u = 0; u < cam.width_px; ++u) map_xy.at<cv::Vec2f>(v, u) = grid_at(grid, kStep, u, v);
  cv::Mat out;
  cv::remap(ground_bgr, out, map_xy, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  return out;
}

}  // namespace orthonav::vision

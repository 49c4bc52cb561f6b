#include "sim/renderer.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "sim/sim_error.hpp"

namespace orthonav::sim {

namespace {
// Raster coordinate given to remap for rays that miss the ground: far outside, so the border
// value (black, invalid) is used.
constexpr float kOutside = -1.0e6f;
}  // namespace

Renderer::Renderer(const maps::GeoRaster& source, const geo::LocalFrame& frame, const geo::CameraModel& camera,
                   double ground_down_m, int grid_step_px)
    : Renderer(source, frame, camera, Terrain::flat(ground_down_m), Misregistration{}, grid_step_px) {}

Renderer::Renderer(const maps::GeoRaster& source, const geo::LocalFrame& frame, const geo::CameraModel& camera,
                   Terrain terrain, Misregistration misregistration, int grid_step_px)
    : source_(source),
      frame_(frame),
      camera_(camera),
      terrain_(std::move(terrain)),
      misregistration_(std::move(misregistration)),
      step_(grid_step_px) {
  if (step_ < 1 || step_ > 16) throw SimError("renderer grid step must be 1..16 pixels");
  if (source_.image().empty()) throw SimError("renderer: the source raster has no pixels");
  if (source_.image().cols >= SHRT_MAX || source_.image().rows >= SHRT_MAX) {
    throw SimError("renderer: raster " + source_.path() + " is wider than 32767 px; open it at a coarser resolution");
  }
  grid_w_ = (camera_.width_px - 1 + step_ - 1) / step_ + 1;
  grid_h_ = (camera_.height_px - 1 + step_ - 1) / step_ + 1;

  // Undistorted rays of the grid nodes, once: the camera model never changes during a flight.
  std::vector<cv::Point2d> px;
  px.reserve(static_cast<size_t>(grid_w_) * grid_h_);
  for (int j = 0; j < grid_h_; ++j)
    for (int i = 0; i < grid_w_; ++i) px.emplace_back(i * step_, j * step_);
  cv::Matx33d k(camera_.fx_px, 0, camera_.cx_px, 0, camera_.fy_px, camera_.cy_px, 0, 0, 1);
  std::vector<double> dist(camera_.distortion.begin(), camera_.distortion.end());
  std::vector<cv::Point2d> und;
  cv::undistortPoints(px, und, k, dist, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-14));
  grid_rays_cam_.resize(und.size());
  for (size_t n = 0; n < und.size(); ++n) {
    // Polish OpenCV's fixed-point iteration to full precision.
    const Eigen::Vector2d xy_d((px[n].x - camera_.cx_px) / camera_.fx_px, (px[n].y - camera_.cy_px) / camera_.fy_px);
    Eigen::Vector2d xy(und[n].x, und[n].y);
    for (int it = 0; it < 3; ++it) xy += xy_d - distort_normalized(camera_, xy);
    grid_rays_cam_[n] = Eigen::Vector3d(xy.x(), xy.y(), 1.0);
  }

  // Mip pyramid; pyrDown keeps pixel centres aligned (level-l coordinate = level-0 / 2^l).
  pyramid_.push_back(source_.image());
  while (pyramid_.size() < 8 && std::min(pyramid_.back().cols, pyramid_.back().rows) >= 128) {
    cv::Mat next;
    cv::pyrDown(pyramid_.back(), next);
    pyramid_.push_back(next);
  }
}

RenderedView Renderer::render(const CameraPose& pose) const {
  const int w = camera_.width_px, h = camera_.height_px;
  const size_t n_nodes = grid_rays_cam_.size();
  if (!(terrain_.down_m(pose.p_ned_m.x(), pose.p_ned_m.y()) > pose.p_ned_m.z()))
    throw SimError("renderer: the camera is not above the ground (raise the flight altitude)");

  // Exact rays at the grid nodes -> terrain -> (misregistered) map position -> lat/lon -> raster pixels.
  const Eigen::Matrix3d r_cam_to_ned = pose.q_cam_to_ned.toRotationMatrix();
  std::vector<geo::LatLon> latlons(n_nodes);
  std::vector<uint8_t> hit(n_nodes, 0);
  const bool misregistered = !misregistration_.none();
  for (size_t n = 0; n < n_nodes; ++n) {
    const Eigen::Vector3d ray = r_cam_to_ned * grid_rays_cam_[n];
    if (ray.z() < 1e-3) continue;  // at or above the horizon
    const auto ground = terrain_.intersect(pose.p_ned_m, ray);
    if (!ground) continue;
    Eigen::Vector3d g = *ground;
    if (misregistered) g.head<2>() += misregistration_.at(g.x(), g.y());
    const geo::LatLonAlt lla = frame_.from_ned(g);
    latlons[n] = {lla.lat_deg, lla.lon_deg};
    hit[n] = 1;
  }
  std::vector<cv::Point2d> raster_px;
  source_.pixels_at(latlons, raster_px);
  std::vector<float> node_x(n_nodes), node_y(n_nodes), node_lod(n_nodes, 0.0f);
  for (size_t n = 0; n < n_nodes; ++n) {
    const bool ok = hit[n] && std::isfinite(raster_px[n].x) && std::isfinite(raster_px[n].y);
    node_x[n] = ok ? static_cast<float>(raster_px[n].x) : kOutside;
    node_y[n] = ok ? static_cast<float>(raster_px[n].y) : kOutside;
    if (!ok) hit[n] = 0;
  }
  // Footprint of one camera pixel in raster pixels (largest axis, as mipmapping does).
  float lod_min = std::numeric_limits<float>::max(), lod_max = 0.0f;
  for (int j = 0; j < grid_h_; ++j) {
    for (int i = 0; i < grid_w_; ++i) {
      const size_t n = static_cast<size_t>(j) * grid_w_ + i;
      if (!hit[n]) continue;
      const size_t nx = static_cast<size_t>(j) * grid_w_ + (i + 1 < grid_w_ ? i + 1 : i - 1);
      const size_t ny = static_cast<size_t>(j + 1 < grid_h_ ? j + 1 : j - 1) * grid_w_ + i;
      double scale = 0.0;
      auto spacing = [&](size_t m) {
        return std::hypot(double(node_x[m]) - node_x[n], double(node_y[m]) - node_y[n]) / step_;
      };
      if (hit[nx]) scale = std::max(scale, spacing(nx));
      if (hit[ny]) scale = std::max(scale, spacing(ny));
      const float lod = scale > 1.0 ? static_cast<float>(std::log2(scale)) : 0.0f;
      node_lod[n] = lod;
      lod_min = std::min(lod_min, lod);
      lod_max = std::max(lod_max, lod);
    }
  }

  // Bilinear interpolation of the node values to every pixel (rows first, then columns).
  cv::Mat map_x(h, w, CV_32FC1), map_y(h, w, CV_32FC1), lod(h, w, CV_32FC1);
  std::vector<int> i0(w);
  std::vector<float> fx(w);
  for (int u = 0; u < w; ++u) {
    i0[u] = std::min(u / step_, grid_w_ - 2);
    fx[u] = static_cast<float>(u - i0[u] * step_) / static_cast<float>(step_);
  }
  std::vector<float> row_a(3 * static_cast<size_t>(w)), row_b(3 * static_cast<size_t>(w));
  auto interp_row = [&](int j, std::vector<float>& out) {
    for (int u = 0; u < w; ++u) {
      const size_t a = static_cast<size_t>(j) * grid_w_ + i0[u], b = a + 1;
      const float f = fx[u];
      const bool any_out = !hit[a] || !hit[b];
      out[3 * u + 0] = any_out ? kOutside : node_x[a] + f * (node_x[b] - node_x[a]);
      out[3 * u + 1] = any_out ? kOutside : node_y[a] + f * (node_y[b] - node_y[a]);
      out[3 * u + 2] = node_lod[a] + f * (node_lod[b] - node_lod[a]);
    }
  };
  int cached_j = -1;
  for (int v = 0; v < h; ++v) {
    const int j0 = std::min(v / step_, grid_h_ - 2);
    const float fy = static_cast<float>(v - j0 * step_) / static_cast<float>(step_);
    if (cached_j != j0) {
      interp_row(j0, row_a);
      interp_row(j0 + 1, row_b);
      cached_j = j0;
    }
    float* mx = map_x.ptr<float>(v);
    float* my = map_y.ptr<float>(v);
    float* ml = lod.ptr<float>(v);
    for (int u = 0; u < w; ++u) {
      const float xa = row_a[3 * u], xb = row_b[3 * u];
      const bool out = xa == kOutside || xb == kOutside;
      mx[u] = out ? kOutside : xa + fy * (xb - xa);
      my[u] = out ? kOutside : row_a[3 * u + 1] + fy * (row_b[3 * u + 1] - row_a[3 * u + 1]);
      ml[u] = row_a[3 * u + 2] + fy * (row_b[3 * u + 2] - row_a[3 * u + 2]);
    }
  }

  RenderedView view;
  const int max_level = static_cast<int>(pyramid_.size()) - 1;
  if (lod_min > lod_max) lod_min = lod_max = 0.0f;  // nothing hit the ground
  const int l0 = std::clamp(static_cast<int>(std::floor(lod_min)), 0, max_level);
  const int l1 = std::clamp(static_cast<int>(std::ceil(lod_max)), l0, std::min(max_level, l0 + 2));
  view.radiance_bgr.create(h, w, CV_32FC3);
  // Sample the (at most three) levels the frame spans, then blend them per pixel with tent
  // weights in level space; the finest and coarsest levels take everything beyond them.
  std::vector<cv::Mat> sampled;
  cv::Mat map_lx, map_ly;
  for (int l = l0; l <= l1; ++l) {
    const double s = 1.0 / static_cast<double>(1 << l);
    map_x.convertTo(map_lx, CV_32F, s);
    map_y.convertTo(map_ly, CV_32F, s);
    sampled.emplace_back();
    cv::remap(pyramid_[l], sampled.back(), map_lx, map_ly, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  }
  const int n_levels = l1 - l0 + 1;
  for (int v = 0; v < h; ++v) {
    float* out = view.radiance_bgr.ptr<float>(v);
    const float* ml = lod.ptr<float>(v);
    const uint8_t* src[3] = {nullptr, nullptr, nullptr};
    for (int k = 0; k < n_levels && k < 3; ++k) src[k] = sampled[k].ptr<uint8_t>(v);
    if (n_levels == 1) {
      for (int i = 0; i < 3 * w; ++i) out[i] = src[0][i];
      continue;
    }
    if (n_levels == 2) {  // the common case, branch-free
      for (int u = 0; u < w; ++u) {
        const float w1 = std::clamp(ml[u] - static_cast<float>(l0), 0.0f, 1.0f);
        for (int c = 0; c < 3; ++c) {
          const float a = src[0][3 * u + c], b = src[1][3 * u + c];
          out[3 * u + c] = a + w1 * (b - a);
        }
      }
      continue;
    }
    for (int u = 0; u < w; ++u) {
      const float level = std::clamp(ml[u], static_cast<float>(l0), static_cast<float>(l1)) - static_cast<float>(l0);
      float acc[3] = {0.0f, 0.0f, 0.0f};
      for (int k = 0; k < n_levels; ++k) {
        const float wk = std::max(0.0f, 1.0f - std::abs(level - static_cast<float>(k)));
        if (wk == 0.0f) continue;
        const uint8_t* p = src[k] + 3 * u;
        acc[0] += wk * p[0];
        acc[1] += wk * p[1];
        acc[2] += wk * p[2];
      }
      out[3 * u] = acc[0];
      out[3 * u + 1] = acc[1];
      out[3 * u + 2] = acc[2];
    }
  }

  cv::remap(source_.valid_mask(), view.valid, map_x, map_y, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  const int valid_px = cv::countNonZero(view.valid);
  view.missing_fraction = 1.0 - static_cast<double>(valid_px) / (static_cast<double>(w) * h);
  if (valid_px < w * h) {
    view.radiance_bgr.setTo(cv::Scalar::all(0), view.valid == 0);
  }
  return view;
}

}  // namespace orthonav::sim

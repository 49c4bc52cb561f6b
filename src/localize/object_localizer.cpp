#include "localize/object_localizer.hpp"

#include <opencv2/calib3d.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

namespace orthonav::localize {

namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

bool finite(const AircraftState& a) {
  return geo::is_valid(a.position) && std::isfinite(a.position.alt_m) && a.cov_ned_m2.allFinite() &&
         a.cov_attitude_rad2.allFinite() && std::isfinite(a.attitude.roll) && std::isfinite(a.attitude.pitch) &&
         std::isfinite(a.attitude.yaw);
}

}  // namespace

geo::CameraModel gimballed_camera(const geo::CameraModel& intrinsics, const Gimbal& g) {
  geo::CameraModel c = intrinsics;
  const double zoom = std::isfinite(g.zoom) && g.zoom > 0 ? g.zoom : 1.0;
  c.fx_px *= zoom;
  c.fy_px *= zoom;
  // From the nadir mounting (optical axis = body down, image up = nose), pan about body z, then
  // tilt up about the pan-rotated right axis by (90 - tilt).
  const double pan = geo::deg2rad(g.pan_deg), up = geo::deg2rad(90.0 - g.tilt_deg);
  const Eigen::Quaterniond q_pan(Eigen::AngleAxisd(pan, Eigen::Vector3d::UnitZ()));
  const Eigen::Quaterniond q_tilt(Eigen::AngleAxisd(up, Eigen::Vector3d::UnitY()));
  c.q_cam_to_body = (q_pan * q_tilt * geo::CameraModel::nadir_mount()).normalized();
  return c;
}

Eigen::Vector3d pixel_ray_ned(const geo::CameraModel& camera, const cv::Point2d& pixel, const Eigen::Matrix3d& r_body_to_ned) {
  const cv::Mat k = (cv::Mat_<double>(3, 3) << camera.fx_px, 0, camera.cx_px, 0, camera.fy_px, camera.cy_px, 0, 0, 1);
  const cv::Mat dist(1, 5, CV_64F, const_cast<double*>(camera.distortion.data()));
  std::vector<cv::Point2d> in{pixel}, out;
  cv::undistortPoints(in, out, k, dist);
  const Eigen::Vector3d ray_cam(out[0].x, out[0].y, 1.0);
  return r_body_to_ned * (camera.q_cam_to_body.toRotationMatrix() * ray_cam.normalized());
}

GroundPoint localize_pixel(const geo::CameraModel& camera, const cv::Point2d& pixel, const AircraftState& a,
                           const TerrainFn& terrain, double flat_ground_alt_m, const LocalizeOptions& o) {
  GroundPoint g;
  if (!finite(a) || !std::isfinite(pixel.x) || !std::isfinite(pixel.y) || !(camera.fx_px > 0) || !(camera.fy_px > 0)) {
    g.why = "non-finite input or camera";
    return g;
  }
  if (pixel.x < -0.5 || pixel.y < -0.5 || pixel.x > camera.width_px - 0.5 || pixel.y > camera.height_px - 0.5) {
    g.why = "pixel outside the image";
    return g;
  }
  const Eigen::Matrix3d r = geo::quat_from_euler(a.attitude).toRotationMatrix();
  const Eigen::Vector3d ray = pixel_ray_ned(camera, pixel, r);  // unit
  if (ray.z() < std::sin(geo::deg2rad(o.min_depression_deg))) {
    g.why = "the ray does not point below the horizon by the minimum depression";
    return g;
  }
  const geo::LocalFrame frame(a.position);
  // Intersect: flat ground analytically; terrain by marching along the ray, then bisection.
  double ground_alt = flat_ground_alt_m;
  double t = (a.position.alt_m - flat_ground_alt_m) / ray.z();
  if (terrain) {
    auto above = [&](double s) -> std::optional<double> {  // height of the ray point above the terrain
      const Eigen::Vector3d p = s * ray;
      const geo::LatLonAlt q = frame.from_ned(p);
      const auto h = terrain({q.lat_deg, q.lon_deg});
      if (!h) return std::nullopt;
      return (a.position.alt_m - p.z()) - *h;
    };
    const double step = 10.0;
    double s0 = 0.0;
    auto h0 = above(0.0);
    bool found = false;
    for (double s = step; h0 && s <= o.max_slant_range_m; s += step) {
      const auto h1 = above(s);
      if (!h1) break;
      if (*h1 <= 0.0) {
        double lo = s0, hi = s;
        for (int i = 0; i < 30; ++i) {
          const double mid = 0.5 * (lo + hi);
          const auto hm = above(mid);
          if (!hm) break;
          (*hm > 0.0 ? lo : hi) = mid;
        }
        t = 0.5 * (lo + hi);
        const geo::LatLonAlt q = frame.from_ned(t * ray);
        ground_alt = terrain({q.lat_deg, q.lon_deg}).value_or(flat_ground_alt_m);
        found = true;
        break;
      }
      s0 = s;
      h0 = h1;
    }
    g.terrain_from_dem = found;
    if (!found) {
      t = (a.position.alt_m - flat_ground_alt_m) / ray.z();  // no terrain under the ray: the flat assumption
      ground_alt = flat_ground_alt_m;
    }
  }
  if (!(t > 0.0)) {
    g.why = "the aircraft is not above the ground";
    return g;
  }
  if (t > o.max_slant_range_m) {
    g.why = "the ground point is beyond the maximum slant range";
    return g;
  }
  const Eigen::Vector3d p_ned = t * ray;
  g.position = frame.from_ned(p_ned);
  g.position.alt_m = ground_alt;
  g.slant_range_m = t;

  // First order (locally flat terrain at the hit): g_ne = p_ne + (H / r_d) r_ne with H the height
  // above ground. Partials: d/dp_ne = I; d/dp_d = -r_ne / r_d (H = ground_d - p_d); d/dground_alt =
  // -r_ne / r_d; d/dr = (H / r_d) [I2 | -r_ne / r_d]; an NED attitude error dth turns the ray by
  // dr = dth x r = -[r]x dth; a pixel error turns it by R dray_cam/du.
  const double h = a.position.alt_m - ground_alt;
  const Eigen::Vector2d r_ne = ray.head<2>();
  const double rd = ray.z();
  Eigen::Matrix<double, 2, 3> d_dr;
  d_dr << Eigen::Matrix2d::Identity(), -r_ne / rd;
  d_dr *= h / rd;
  Eigen::Matrix<double, 2, 3> j_p;
  j_p << Eigen::Matrix2d::Identity(), -r_ne / rd;
  const Eigen::Matrix<double, 2, 3> j_th = d_dr * (-skew(ray));
  const Eigen::Vector2d j_ground = -r_ne / rd;
  // Pixel: numeric (through the distortion model), one pixel each way.
  Eigen::Matrix2d j_px;
  for (int k = 0; k < 2; ++k) {
    const cv::Point2d d = k == 0 ? cv::Point2d(0.5, 0) : cv::Point2d(0, 0.5);
    const Eigen::Vector3d rp = pixel_ray_ned(camera, pixel + d, r), rm = pixel_ray_ned(camera, pixel - d, r);
    j_px.col(k) = d_dr * (rp / rp.norm() - rm / rm.norm());
  }
  g.cov_ne_m2 = j_p * a.cov_ned_m2 * j_p.transpose() + j_th * a.cov_attitude_rad2 * j_th.transpose() +
                j_ground * j_ground.transpose() * o.ground_sigma_m * o.ground_sigma_m +
                j_px * j_px.transpose() * o.pixel_sigma_px * o.pixel_sigma_px;
  g.sigma_h_m = std::sqrt(g.cov_ne_m2.trace());
  g.ok = g.cov_ne_m2.allFinite();
  if (!g.ok) g.why = "covariance not finite";
  return g;
}

RequestAge request_age(const std::optional<double>& t_unix_s, double unix_now_s, double max_age_s,
                       double max_future_s) {
  RequestAge r;
  if (!t_unix_s) return r;
  const double age = unix_now_s - *t_unix_s;
  char why[160];
  if (!std::isfinite(age)) {
    r.error = "t_unix_s is not a time";
  } else if (age > max_age_s) {
    std::snprintf(why, sizeof why, "t_unix_s is %.2f s old: only the last %.1f s of attitude are kept", age, max_age_s);
    r.error = why;
  } else if (age < -max_future_s) {
    std::snprintf(why, sizeof why, "t_unix_s is %.2f s in the future: is the AI computer's clock synchronised with this one?", -age);
    r.error = why;
  } else {
    r.age_s = std::max(age, 0.0);  // a few ms ahead: clock jitter, taken as now
  }
  return r;
}

}  // namespace orthonav::localize

#include "replay/vo_check.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "geo/attitude.hpp"
#include "geo/geo.hpp"
#include "score/trajectory_alignment.hpp"

namespace orthonav::replay {

namespace {
constexpr double kRadToDeg = 180.0 / 3.14159265358979323846;
}

VoCheckResult check_vo(const dataset::Dataset& ds, const std::vector<dataset::TruthRecord>& truth,
                       const VoCheckOptions& options) {
  if (ds.frames.size() < 3) throw dataset::DatasetError(ds.dir.string(), 0, 0, "VO check needs at least 3 frames");
  if (truth.empty()) throw dataset::DatasetError(ds.dir.string(), 0, 0, "VO check needs ground truth (GPS) per frame");
  VoCheckResult out;
  const bool have_attitude = ds.frames.front().yaw_deg.has_value();
  out.heading_chained = !have_attitude;
  vision::VoOptions vo_opt = options.vo;
  if (out.heading_chained) {
    // The heading is whatever VO measured last: the rotation between frames is the measurement
    // itself, not a residual to gate on, and the height is only approximately known.
    vo_opt.max_rotation_deg = 180.0;
    vo_opt.max_scale_dev = 0.5;
    // An unknown camera tilt bends the level-ground projection (perspective): looser fit.
    vo_opt.ransac_px = std::max(vo_opt.ransac_px, 4.0);
    vo_opt.min_inlier_ratio = std::min(vo_opt.min_inlier_ratio, 0.25);
  }
  vision::VisualOdometry vo(ds.flight.camera, vo_opt);

  const double alt0 = ds.frames.front().alt_m.value_or(0.0);
  const double h0 = options.first_height_agl_m.value_or(alt0 - ds.flight.ground_elevation_m);
  if (!(h0 > 1.0)) {
    throw dataset::DatasetError(ds.dir.string(), 0, 0,
                                "height above ground unknown or not positive (" + std::to_string(h0) +
                                    " m): give the first frame's height above ground");
  }
  out.note = out.heading_chained ? "no attitude in the dataset: camera level, heading chained from VO rotation, "
                                   "track aligned by a similarity (scale absorbs the unknown height)"
                                 : "autopilot attitude and height used; track aligned by a rigid transform";

  const geo::LocalFrame frame({truth.front().position.lat_deg, truth.front().position.lon_deg, 0.0});
  auto truth_at = [&](double t_s) -> std::optional<Eigen::Vector2d> {
    const dataset::TruthRecord* rec = dataset::truth_at(truth, t_s);
    if (!rec) return std::nullopt;
    const Eigen::Vector3d enu = frame.to_enu({rec->position.lat_deg, rec->position.lon_deg, 0.0});
    return Eigen::Vector2d(enu.x(), enu.y());
  };

  struct Segment {
    std::vector<Eigen::Vector2d> vo, truth;
  };
  std::vector<Segment> segments(1);
  Eigen::Vector2d p_en = Eigen::Vector2d::Zero(), v_en = Eigen::Vector2d::Zero();
  double yaw_rad = 0.0, t_prev = ds.frames.front().t_s, ms_total = 0.0;
  bool have_velocity = false;
  for (const auto& f : ds.frames) {
    cv::Mat image;
    try {
      image = ds.load_image(f);
    } catch (const dataset::DatasetError& e) {
      spdlog::warn("VO check: frame skipped: {}", e.what());
      continue;
    }
    vision::VoFrame vf;
    vf.t_s = f.t_s;
    vf.image = image;
    vf.height_agl_m = h0 + (f.alt_m.value_or(alt0) - alt0);
    if (have_attitude) {
      vf.attitude = {geo::deg2rad(f.roll_deg.value_or(0.0)), geo::deg2rad(f.pitch_deg.value_or(0.0)),
                     geo::deg2rad(*f.yaw_deg)};
    } else {
      // Every frame in its own heading (yaw 0): VO then measures the whole rotation between two
      // frames, and its displacement is in the previous frame's axes (turned by yaw_rad below).
      // (Giving VO the chained yaw instead makes each residual relative to a yaw the previous
      // frame was not projected with: the chain oscillates.)
      vf.attitude = {0.0, 0.0, 0.0};
    }
    const vision::VoResult r = vo.process(vf);
    if (spdlog::should_log(spdlog::level::debug)) {
      const auto t_now = truth_at(f.t_s), t_before = truth_at(t_prev);
      const double truth_step_m = t_now && t_before ? (*t_now - *t_before).norm() : 0.0;
      spdlog::debug("VO check t={:.2f} valid={}{} |d|={:.2f} m (truth {:.2f} m) rot={:.2f} scale={:.3f} tracked={} "
                  "inliers={} {}",
                  f.t_s, r.valid, r.reacquired ? " (re-acquired)" : "", r.displacement_ne_m.norm(), truth_step_m,
                  r.rotation_residual_deg, r.scale_residual, r.tracked, r.inliers, r.reason);
    }
    ++out.frames;
    ms_total += r.ms;
    out.vo_ms_max = std::max(out.vo_ms_max, r.ms);
    const double dt = f.t_s - t_prev;
    if (r.valid) {
      ++out.valid;
      out.reacquired += r.reacquired;
      Eigen::Vector2d d_en(r.displacement_ne_m.y(), r.displacement_ne_m.x());
      // Previous frame's axes -> the chained frame: turned by its heading (clockwise from north).
      if (out.heading_chained) d_en = Eigen::Rotation2Dd(-yaw_rad) * d_en;
      p_en += d_en;
      if (dt > 0) v_en = d_en / dt, have_velocity = true;
      // VO's rotation is the turn between the two frames (a counter-clockwise ground rotation is
      // a heading decrease).
      if (out.heading_chained) yaw_rad -= r.rotation_residual_deg / kRadToDeg;
    } else if (out.frames > 1) {
      ++out.lost;
      ++out.losses[vision::to_string(r.loss)];
      if (have_velocity) p_en += v_en * dt;
      if (!segments.back().vo.empty()) segments.emplace_back();
    }
    t_prev = f.t_s;
    const auto t = truth_at(f.t_s);
    if (!t) {
      if (!segments.back().vo.empty()) segments.emplace_back();
      continue;
    }
    out.vo_en_m.push_back(p_en);
    out.truth_en_m.push_back(*t);
    segments.back().vo.push_back(p_en);
    segments.back().truth.push_back(*t);
  }
  double end_errors = 0.0;
  for (const auto& seg : segments) {
    if (seg.vo.size() < 4) continue;
    const score::Alignment2d a = score::align_tracks(seg.vo, seg.truth, out.heading_chained);
    if (!a.ok) continue;
    const double len = score::path_length_m(seg.truth);
    out.segment_scale_min = out.segments == 0 ? a.scale : std::min(out.segment_scale_min, a.scale);
    out.segment_scale_max = out.segments == 0 ? a.scale : std::max(out.segment_scale_max, a.scale);
    ++out.segments;
    out.segment_length_m += len;
    end_errors += a.final_m;
  }
  if (out.segment_length_m > 0) out.segment_drift_percent = 100.0 * end_errors / out.segment_length_m;
  out.vo_ms_mean = out.frames > 0 ? ms_total / out.frames : 0.0;
  out.path_length_m = score::path_length_m(out.truth_en_m);
  if (!out.vo_en_m.empty()) {
    out.anchored_final_error_m = (out.vo_en_m.back() - (out.truth_en_m.back() - out.truth_en_m.front())).norm();
    out.anchored_drift_percent = out.path_length_m > 0 ? 100.0 * out.anchored_final_error_m / out.path_length_m : 0.0;
  }
  const score::Alignment2d a = score::align_tracks(out.vo_en_m, out.truth_en_m, out.heading_chained);
  if (a.ok) {
    out.fitted_scale = a.scale;
    out.fitted_rotation_deg = a.rotation_deg;
    out.ate_rms_m = a.rms_m;
    out.final_error_m = a.final_m;
    out.drift_percent = out.path_length_m > 0 ? 100.0 * a.final_m / out.path_length_m : 0.0;
  }
  return out;
}

}  // namespace orthonav::replay

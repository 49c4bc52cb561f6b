#include "vision/relocalization.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

namespace orthonav::vision {

namespace {

geo::LatLon offset(const geo::LatLon& base, const Eigen::Vector2d& ne_m) {
  const geo::LocalFrame f({base.lat_deg, base.lon_deg, 0.0});
  const geo::LatLonAlt p = f.from_ned({ne_m.x(), ne_m.y(), 0.0});
  return {p.lat_deg, p.lon_deg};
}

Eigen::Vector2d ne_between(const geo::LatLon& from, const geo::LatLon& to) {
  const geo::LocalFrame f({from.lat_deg, from.lon_deg, 0.0});
  const Eigen::Vector3d ned = f.to_ned({to.lat_deg, to.lon_deg, 0.0});
  return {ned.x(), ned.y()};
}

double three_sigma(const Eigen::Matrix2d& cov) {
  const Eigen::Matrix2d c = 0.5 * (cov + cov.transpose());
  if (!c.allFinite()) return 0.0;
  return 3.0 * std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(c, Eigen::EigenvaluesOnly).eigenvalues().maxCoeff()));
}

void sort_by_norm(std::vector<Eigen::Vector2d>& v) {
  std::stable_sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.squaredNorm() < b.squaredNorm(); });
}

}  // namespace

const char* to_string(RelocEvent::Kind k) {
  switch (k) {
    case RelocEvent::Kind::kSearchStarted: return "search_started";
    case RelocEvent::Kind::kRelocalizationRequest: return "relocalization_request";
    case RelocEvent::Kind::kReanchored: return "reanchored";
    case RelocEvent::Kind::kHintReceived: return "hint_received";
  }
  return "unknown";
}

Relocalizer::Relocalizer(RelocOptions options, const maps::MapSource* coverage) : o_(options), coverage_(coverage) {}

void Relocalizer::start_search(double t_s, const std::string& why) {
  searching_ = true;
  pass_ = Pass::kNone;
  candidates_ne_m_.clear();
  cursor_ = 0;
  ring_radius_m_ = 0.0;
  events_.push_back({RelocEvent::Kind::kSearchStarted, t_s, "orthonav: searching map (" + why + ")"});
}

void Relocalizer::on_vo(double t_s, bool tracking_lost) {
  if (tracking_lost && !searching_) start_search(t_s, "VO lost");
}

void Relocalizer::on_operator_hint(double t_s, const geo::LatLon& hint, const geo::LatLon& dr_at_hint) {
  if (!geo::is_valid(hint) || !geo::is_valid(dr_at_hint)) return;
  hint_ = Hint{hint, dr_at_hint};
  if (!searching_) start_search(t_s, "operator hint");
  pass_ = Pass::kNone;
  candidates_ne_m_.clear();
  cursor_ = 0;
  ring_radius_m_ = 0.0;
  events_.push_back({RelocEvent::Kind::kHintReceived, t_s, "orthonav: hint received, searching +-" +
                                                              std::to_string(int(o_.hint_half_width_m)) + " m"});
}

void Relocalizer::build_ring(double inner_m, double outer_m) {
  // Square grid whose discs (radius r, spacing r*sqrt2) cover the ring without gaps.
  const double s = std::max(10.0, o_.region_radius_m * std::sqrt(2.0));
  const int n = int(std::ceil(outer_m / s));
  candidates_ne_m_.clear();
  for (int i = -n; i <= n; ++i)
    for (int j = -n; j <= n; ++j) {
      const Eigen::Vector2d p(i * s, j * s);
      const double d = p.norm();
      if (d <= outer_m + 0.5 * s && (inner_m <= 0 || d > inner_m - 0.5 * s)) candidates_ne_m_.push_back(p);
    }
  sort_by_norm(candidates_ne_m_);
  cursor_ = 0;
  pass_ = Pass::kRing;
  ring_radius_m_ = outer_m;
}

void Relocalizer::build_hint_grid() {
  // Cells of the +-half square small enough that each region's disc covers its cell.
  const double half = std::max(1.0, o_.hint_half_width_m);
  const double s = std::max(10.0, o_.region_radius_m * std::sqrt(2.0));
  const int n = std::max(1, int(std::ceil(2 * half / s)));
  const double cell = 2 * half / n;
  candidates_ne_m_.clear();
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) candidates_ne_m_.emplace_back(-half + (i + 0.5) * cell, -half + (j + 0.5) * cell);
  sort_by_norm(candidates_ne_m_);
  cursor_ = 0;
  pass_ = Pass::kHintGrid;
  ring_radius_m_ = half;
}

KeyframePlan Relocalizer::plan_keyframe(double t_s, const geo::LatLon& dr, const Eigen::Matrix2d& dr_cov,
                                        int max_regions) {
  const int wanted = max_regions < 0 ? o_.regions_per_keyframe : std::min(max_regions, o_.regions_per_keyframe);
  KeyframePlan plan;
  plan.id = next_id_++;
  plan.searching = searching_;
  if (!geo::is_valid(dr) || wanted <= 0) {  // nothing to try: a failed keyframe
    keyframe_done(false, t_s);
    return plan;
  }
  if (!searching_) {
    plan.regions.push_back({dr, 0.0, 0.0});
    pending_[plan.id] = {1, false};
    return plan;
  }
  // The hint travels with the aircraft: hint + (DR now - DR when the hint came).
  geo::LatLon base = dr;
  if (hint_) {
    base = offset(hint_->position, ne_between(hint_->dr_at_hint, dr));
    plan.around_hint = true;
  }
  const double first_ring = std::max({o_.initial_search_radius_m, three_sigma(dr_cov), o_.region_radius_m});
  // The most probable region (the dead-reckoned or hinted position itself) is in every keyframe's
  // plan: each keyframe brings new ground, so a region that failed under a cloud may match now.
  if (!coverage_ || coverage_->has_imagery_at(base))
    plan.regions.push_back({base, std::max(o_.region_radius_m, std::min(three_sigma(dr_cov), first_ring)), 0.0});
  for (int guard = 0; guard < 64 && int(plan.regions.size()) < wanted; ++guard) {
    if (cursor_ >= candidates_ne_m_.size()) {
      if (hint_ && pass_ == Pass::kNone) {
        build_hint_grid();
      } else if (pass_ == Pass::kNone) {
        build_ring(0.0, first_ring);
      } else {
        double inner = ring_radius_m_, outer = ring_radius_m_ * std::max(1.2, o_.widen_factor);
        if (outer > o_.max_search_radius_m * 1.001) inner = 0.0, outer = first_ring;  // wrap: DR has moved on
        build_ring(inner, outer);
      }
      continue;
    }
    const Eigen::Vector2d off = candidates_ne_m_[cursor_++];
    if (off.norm() < 0.5 * o_.region_radius_m) continue;  // the centre region covers it
    const geo::LatLon c = offset(base, off);
    if (coverage_ && !coverage_->has_imagery_at(c)) continue;
    plan.regions.push_back({c, o_.region_radius_m, off.norm()});
  }
  if (plan.regions.empty()) {
    keyframe_done(false, t_s);
    return plan;
  }
  pending_[plan.id] = {int(plan.regions.size()), false};
  return plan;
}

void Relocalizer::on_result(std::uint64_t id, bool fix_ok, double t_s) {
  auto it = pending_.find(id);
  if (it == pending_.end()) return;  // already decided (an earlier region re-anchored)
  if (fix_ok) {
    pending_.erase(it);
    keyframe_done(true, t_s);
    return;
  }
  if (--it->second.first <= 0) {
    pending_.erase(it);
    keyframe_done(false, t_s);
  }
}

void Relocalizer::keyframe_done(bool ok, double t_s) {
  if (ok) {
    if (searching_)
      events_.push_back({RelocEvent::Kind::kReanchored, t_s,
                         "orthonav: re-anchored after " + std::to_string(failures_) + " failed keyframes"});
    searching_ = false;
    failures_ = 0;
    hint_.reset();
    pass_ = Pass::kNone;
    candidates_ne_m_.clear();
    cursor_ = 0;
    ring_radius_m_ = 0.0;
    return;
  }
  ++failures_;
  if (!searching_ && failures_ >= o_.rejected_streak_to_search) start_search(t_s, "rejected streak");
  const int k = std::max(1, o_.failures_to_request);
  if (failures_ >= k && (failures_ - k) % k == 0)
    events_.push_back({RelocEvent::Kind::kRelocalizationRequest, t_s,
                       "orthonav: position lost, send hint (" + std::to_string(failures_) + " failed keyframes)"});
}

std::vector<RelocEvent> Relocalizer::take_events() {
  std::vector<RelocEvent> out;
  out.swap(events_);
  return out;
}

}  // namespace orthonav::vision

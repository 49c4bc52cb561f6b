// Re-localization search (requirement V4): in normal flight each keyframe searches around the
// prediction; after VO loss or a streak of rejected keyframes it searches candidate regions ranked
// by distance to the dead-reckoned position, three per keyframe (the dead-reckoned position itself
// always first, then the next two candidates), widening ring by ring, and asks the
// operator for help after 3 failed keyframes; an operator hint focuses the search to +-500 m around it.
// Pure logic: times and positions are passed in; the caller runs the matches (MatchWorker).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "geo/geo.hpp"
#include "maps/map_source.hpp"

namespace orthonav::vision {

struct RelocOptions {
  int rejected_streak_to_search = 2;  // failed keyframes in a row (normal mode) that start a search
  int failures_to_request = 3;        // consecutive failed keyframes -> re-localization request event
  int regions_per_keyframe = 3;       // "try the best three"
  double region_radius_m = 250.0;     // each candidate's own search radius
  double initial_search_radius_m = 500.0;  // first disc of candidates (at least 3 sigma of the DR)
  double widen_factor = 2.0;
  double max_search_radius_m = 4000.0;     // then start again from the centre (DR has moved on)
  double hint_half_width_m = 500.0;        // operator hint: search +-this around it
};

struct SearchRegion {
  geo::LatLon center;
  double radius_m = 0.0;     // 0 = the matcher's own 3-sigma radius (normal mode)
  double offset_m = 0.0;     // distance from the dead-reckoned (or hinted) position
};

struct KeyframePlan {
  std::uint64_t id = 0;
  bool searching = false;
  bool around_hint = false;
  std::vector<SearchRegion> regions;  // best first
};

struct RelocEvent {
  enum class Kind { kSearchStarted, kRelocalizationRequest, kReanchored, kHintReceived };
  Kind kind = Kind::kSearchStarted;
  double t_s = 0.0;
  std::string text;  // short, STATUSTEXT-sized
};
const char* to_string(RelocEvent::Kind k);

class Relocalizer {
 public:
  // `coverage` (optional) lets the planner skip candidate regions without imagery; must outlive this.
  explicit Relocalizer(RelocOptions options = {}, const maps::MapSource* coverage = nullptr);

  void on_vo(double t_s, bool tracking_lost);
  // An operator's position hint; dr_at_hint = the dead-reckoned position at t_s, so the hint can be
  // carried along with the aircraft's motion until it is used.
  void on_operator_hint(double t_s, const geo::LatLon& hint, const geo::LatLon& dr_at_hint);
  // Regions to try for the keyframe at t_s, given the dead-reckoned position and its covariance;
  // at most max_regions (< 0: regions_per_keyframe) — the candidates not planned stay next in line;
  // 0 plans nothing and counts as a failed keyframe (a frame known to be hopeless).
  KeyframePlan plan_keyframe(double t_s, const geo::LatLon& dr_position, const Eigen::Matrix2d& dr_cov_ne_m2,
                             int max_regions = -1);
  // One region's outcome (a dropped or failed match counts as no fix). A keyframe fails when all
  // its regions failed; any fix re-anchors.
  void on_result(std::uint64_t keyframe_id, bool fix_ok, double t_s);

  bool searching() const { return searching_; }
  int consecutive_failures() const { return failures_; }
  double current_search_radius_m() const { return ring_radius_m_; }
  std::vector<RelocEvent> take_events();

 private:
  struct Hint {
    geo::LatLon position, dr_at_hint;
  };
  void start_search(double t_s, const std::string& why);
  void build_ring(double inner_m, double outer_m);
  void build_hint_grid();
  void keyframe_done(bool ok, double t_s);

  RelocOptions o_;
  const maps::MapSource* coverage_;
  bool searching_ = false;
  int failures_ = 0;
  std::uint64_t next_id_ = 1;
  std::map<std::uint64_t, std::pair<int, bool>> pending_;  // id -> (regions outstanding, any ok)
  std::optional<Hint> hint_;
  enum class Pass { kNone, kHintGrid, kRing };
  Pass pass_ = Pass::kNone;
  std::vector<Eigen::Vector2d> candidates_ne_m_;  // offsets from the search base, sorted by distance
  std::size_t cursor_ = 0;
  double ring_radius_m_ = 0.0;
  std::vector<RelocEvent> events_;
};

}  // namespace orthonav::vision

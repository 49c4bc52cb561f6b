// The navigation pipeline behind the Navigator interface: every frame goes through visual odometry
// into the error-state filter; keyframes chosen by the keyframe policy are matched against the map
// (with the re-localization search after losses) and fused as delayed fixes at their frame time.
// Replay runs matching in line but delivers each result `match_latency_s` after its frame, as the
// asynchronous worker would in flight, so a replay is deterministic and honest about latency.
#pragma once

#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "geo/camera_model.hpp"
#include "estimation/eskf_estimator.hpp"
#include "maps/dem.hpp"
#include "maps/map_source.hpp"
#include "pipeline/navigator.hpp"
#include "vision/cpu_matcher.hpp"
#include "vision/keyframe_policy.hpp"
#include "vision/match_budget.hpp"
#include "vision/match_worker.hpp"
#include "vision/relocalization.hpp"
#include "vision/visual_odometry.hpp"

namespace orthonav::pipeline {

// Weak-peak voting: a coarse peak too weak to trust alone is a fix when the same offset from the
// prediction comes back on consecutive keyframes (unrelated peaks land anywhere in the search disc;
// three agreeing within 10 m by chance is ~1e-4 for a 50 m disc). The voted fix still goes
// through the filter's gate, with a covariance of at least min_sigma_m per axis.
struct WeakVoteOptions {
  bool enabled = true;
  int votes = 3;
  double window_s = 12.0;
  double min_peak = 0.07;         // unrelated windows peak at <= 0.10: alone it proves nothing
  double min_peak_to_sidelobe = 3.0;
  double min_uniqueness = 0.3;    // repetitive ground (field grids) repeats a wrong offset too
  // A vote confirms a prediction, it does not re-localize: the agreed offset must be this close to
  // the prediction (measured: NAIP 2009 vs 2020, repetitive farmland gave three agreeing peaks 256 m
  // off truth during a wide search; every correct vote was within 66 m).
  double max_offset_m = 50.0;
  double tolerance_m = 10.0;      // candidates agree within this (and within 2 coarse pixels)
  double min_sigma_m = 6.0;
};

struct PipelineConfig {
  geo::CameraModel camera;
  double ground_elevation_m = 0.0;   // flat terrain under the flight (same reference as altitudes)
  // Terrain heights: when given, the height above ground is the altitude minus the DEM under the
  // predicted position (ground_elevation_m where the DEM has no height).
  std::shared_ptr<const maps::Dem> dem;
  double match_latency_s = 0.5;      // frame capture -> fix reaches the filter
  double attitude_sigma_rad = 0.005; // autopilot roll/pitch accuracy, enters the fix covariance (unless filter_tilt)
  // The map's own georeference error per axis, which a map-anchored estimate carries however many
  // fixes it has (EskfConfig output.reference_sigma_m, set from this when there is a map). 2.5 m:
  // a stated 5 m CE90 (NAIP's 6 m at 95 %, commercial orthos 3-5 m CE90) as a per-axis sigma; a
  // datasheet-style value, not fitted to a flight.
  double map_reference_sigma_m = 2.5;  // used when the map states no accuracy of its own
  estimation::eskf::EskfConfig eskf;
  vision::VoOptions vo;
  vision::CpuMatcherOptions matcher;
  vision::KeyframePolicyOptions keyframes;
  vision::RelocOptions reloc;
  vision::MatchBudgetOptions match_budget;
  // Early rejection: a keyframe whose frame has corners in fewer than this fraction of VO's grid
  // cells (cloud, water, snow: VO's absolute corner floor) is a failed keyframe without running the
  // matcher. Views into the simulator's cloud measure 0.00, rendered ground 0.98
  // (VisualOdometry.CellCoverageTellsCloudFromGround); 0.2 is a judgment value between them.
  double min_match_cell_coverage = 0.2;
  WeakVoteOptions vote;
  // The autopilot heading bias, a filter state observed by the true heading of fused fixes (the yaw
  // the request carried plus the rotation the matcher found), is removed from the yaw given to VO
  // and the matcher (false: autopilot yaw as reported, no heading fused).
  bool correct_heading = true;
  double matcher_yaw_sigma_rad = 0.0044;  // 0.25 deg: measured spread of the matcher's yaw error
  double ahrs_yaw_white_sigma_rad = 0.0175;  // 1 deg: the per-frame AHRS yaw noise the bias does not explain
  // Roll and pitch for VO and the matcher from the filter (the AHRS fused with the gyros: at 800 m
  // a 0.3 deg AHRS sample error shifts the ground 4 m, the filter's is several times smaller), when
  // it has the attitude sample's time; false: the AHRS sample as reported.
  bool filter_tilt = true;
  // A search that keeps failing may fail because the heading is further off than the filter
  // believes (compass-only heading after a start without GPS, magnetic interference: 5-10 deg is
  // common): once it has failed reloc.failures_to_request keyframes in a row, and no matcher
  // heading has been fused for heading_confirmed_s, its region at the dead-reckoned position sweeps
  // the heading as if it were uncertain by at least this (7.5 deg: the matcher's +-15 deg limit at
  // its 2 sigma). Judgment values.
  double search_yaw_sigma_rad = 0.131;
  double heading_confirmed_s = 60.0;  // ...unless a matcher heading was fused this recently (judgment value)
  // Optional yardstick: run this matcher too on every normal-mode keyframe (same request), record
  // its result beside the real one and never fuse it (replay --compare-naive).
  std::shared_ptr<vision::SatelliteMatcher> shadow_matcher;
  // Flight: matches run on a MatchWorker thread (bounded queue, oldest dropped) and each result is
  // fused, at its frame time, as soon as poll() or the next frame sees it. Replay keeps this false:
  // matching in line, results delivered match_latency_s after their frame, bit-deterministic.
  bool async_matching = false;
  std::size_t match_queue = 3;
};

// The filter's roll/pitch (and the 1-sigma VO takes them with) at an attitude sample's stamp.
struct TiltAt {
  double roll_rad = 0.0, pitch_rad = 0.0, sigma_rad = 0.0;
};
// An autopilot attitude sample and, when the filter had one, its tilt at the sample's stamp.
struct AttitudeSample {
  estimation::AttitudeInput att;
  std::optional<TiltAt> tilt;
};
// The attitude at t_s from samples in time order: interpolated between the two around it (each angle
// linearly, yaw the short way; the filter's tilt only when both have it), else the latest before it
// as it is (replay: the sample at the frame itself), else the earliest; nullopt without samples.
std::optional<AttitudeSample> attitude_at(const std::deque<AttitudeSample>& samples, double t_s);

// The map's georeference error per axis the filter's output carries: the map's stated CE90 as a
// per-axis sigma where it states one, else PipelineConfig::map_reference_sigma_m.
double map_reference_sigma_m(const PipelineConfig& c, const maps::MapSource& map);

struct PipelineStats {
  long frames = 0;
  long vo_valid = 0, vo_lost = 0;
  long vo_reacquired = 0;     // of vo_valid: found by feature matching after LK lost the pair
  long budget_deferred = 0;   // keyframes put off because the match budget was spent (cheap failure)
  long budget_capped = 0;     // search keyframes planned with fewer regions than usual for the same reason
  long texture_rejected = 0;  // keyframes failed without matching: the frame had too little texture
  long yaw_hypotheses = 0;    // coarse headings the matcher correlated, over all requests
  long vo_fused = 0, vo_rejected = 0;  // counted when the filter decides (a VO record waits for the IMU past its exposure)
  long keyframes = 0, matches_tried = 0, matches_ok = 0;
  long fixes_fused = 0, fixes_rejected = 0;
  long relocalization_requests = 0;
  long heading_updates = 0;
  long voted_fixes = 0;  // fixes from agreeing weak peaks (included in fixes_fused/rejected)
  long dem_misses = 0;  // frames where the DEM had no height under the prediction
  long matches_dropped = 0;  // async: pushed out of the worker's queue by newer keyframes
  long thermal_skipped = 0;  // frames not matched because of the thermal policy (critical)
  // Frames whose roll/pitch for VO and the matcher came from the filter, or (the filter was not at the
  // attitude sample's time, or not aligned yet) from the autopilot's sample as reported.
  long tilt_from_filter = 0, tilt_from_autopilot = 0;
  double vo_ms_total = 0.0, vo_ms_max = 0.0;
  double match_ms_total = 0.0, match_ms_max = 0.0;
};

// One re-localization search: when it started (VO loss, rejected streak, hint) and when a fix
// re-anchored the filter (NaN while still searching).
struct SearchSpan {
  double started_s = 0.0;
  double reanchored_s = std::numeric_limits<double>::quiet_NaN();
  std::string why;
};


// Every match the pipeline ran (one per search region), for matches.csv, fixes.csv and tuning; the
// fixes are the attempts that are ok or voted.
struct MatchAttempt {
  double t_frame_s = 0.0;
  geo::LatLon searched_around;  // the region's centre (the prediction in normal flight)
  double region_offset_m = 0.0; // centre's distance from the prediction (re-localization rings)
  double heading_offset_deg = 0.0;  // the heading correction applied to the autopilot yaw
  bool ok = false;
  bool fused = false;
  bool voted = false;  // no fix alone; its weak peak completed a vote (position/sigma: the voted fix)
  vision::NoFixReason reason = vision::NoFixReason::kBadInput;
  geo::LatLon position;
  double sigma_m = 0.0;
  vision::MatchDiagnostics diag;
  // The shadow matcher's answer to the same request (when configured and run).
  bool shadow_run = false, shadow_ok = false;
  geo::LatLon shadow_position;
  double shadow_ms = 0.0;
};

// What the pipeline tells the operator about: re-localization (its search, the request for a hint,
// re-anchoring, a hint taken) and satellite fixes the filter refused.
struct PipelineEvent {
  enum class Kind { kSearchStarted, kRelocalizationRequest, kReanchored, kHintReceived, kFixRejected };
  Kind kind = Kind::kSearchStarted;
  double t_s = 0.0;
  std::string text;  // short, STATUSTEXT-sized
};
const char* to_string(PipelineEvent::Kind k);

class NavPipeline final : public Navigator {
 public:
  // map may be null: the pipeline then runs IMU + VO only.
  NavPipeline(PipelineConfig config, std::shared_ptr<const maps::MapSource> map);

  std::string name() const override;
  void initialize(const estimation::InitialFix& fix) override;
  void on_imu(const estimation::ImuInput& imu) override;
  void on_attitude(const estimation::AttitudeInput& att) override;
  void on_altitude(const estimation::AltitudeInput& alt) override;
  void on_frame(const CameraFrame& frame) override;
  estimation::NavEstimate estimate_at(double t_s) const override;

  // Operator re-localization hint (MAV_CMD_USER_1), hint_sigma_m DRMS (E5 MANUAL: 200 m). Taken
  // (position override, search ±500 m around it) when the pipeline is re-localizing or its own
  // estimate is not clearly better (sigma >= half the hint's); otherwise kept (false, an event).
  bool on_hint(double t_s, const geo::LatLon& hint, double hint_sigma_m = 200.0);
  // Fuses the satellite fixes that are ready (async: finished on the worker; in line: due by t_s).
  // on_frame does this too; the live service also calls it between frames so fixes land early.
  void poll(double t_s);

  // Thermal policy (S4): warm and hot match fewer keyframes; critical matches none (VO + IMU only)
  // and caps the reported confidence at LOW.
  void set_thermal(vision::ThermalLevel level);
  vision::ThermalLevel thermal() const { return thermal_; }

  // Thread-safe: what GPS_INPUT says at t_s (the filter's output predictor).
  estimation::eskf::GpsOutputSnapshot gps_output(double t_s) const { return filter_.gps_output(t_s); }
  // L5 sat_match: 0 inactive (no map), 1 matching, 2 failed (re-localization search under way).
  int sat_match_state() const;
  // The autopilot-heading correction (the filter's AHRS heading bias) and its 1-sigma, rad. Restart
  // recovery passes a saved one in InitialFix.
  double heading_offset_rad() const { return filter_.filter().ahrs_yaw_bias_rad(); }
  double heading_offset_sigma_rad() const { return filter_.filter().ahrs_yaw_bias_sigma_rad(); }
  double vo_scale_sigma() const { return filter_.filter().vo_scale_sigma(); }
  Eigen::Vector2d camera_tilt_rad() const { return filter_.filter().camera_tilt_rad(); }
  Eigen::Vector2d camera_tilt_sigma_rad() const { return filter_.filter().camera_tilt_sigma_rad(); }
  Eigen::Vector2d ahrs_tilt_rad() const { return filter_.filter().ahrs_tilt_rad(); }
  Eigen::Vector2d ahrs_tilt_sigma_rad() const { return filter_.filter().ahrs_tilt_sigma_rad(); }
  double camera_time_offset_s() const { return filter_.filter().camera_time_offset_s(); }
  double camera_time_offset_sigma_s() const { return filter_.filter().camera_time_offset_sigma_s(); }
  const estimation::EskfEstimator& filter() const { return filter_; }
  // Matches submitted or running (async) / waiting for delivery (in line).
  std::size_t matches_in_flight() const;

  const PipelineStats& stats() const { return stats_; }
  const std::vector<MatchAttempt>& match_attempts() const { return attempts_; }
  const std::vector<SearchSpan>& searches() const { return searches_; }
  // Events (re-localization requests, re-anchoring, rejected fixes) since the last call.
  std::vector<PipelineEvent> take_events();

 private:
  // What a match request was for, kept until its result is fused.
  struct RequestMeta {
    double t_frame_s = 0.0;
    std::uint64_t keyframe_id = 0;
    geo::LatLon searched_around;
    double region_offset_m = 0.0;
    double heading_offset_rad = 0.0;  // the correction the request's yaw carried
    double yaw_given_rad = 0.0;       // the corrected yaw the request carried
    double height_agl_m = 0.0;        // the camera's height above the region's ground (camera-tilt lever)
    bool tilt_from_filter = false;    // the request's roll/pitch were the filter's
  };
  struct PendingFix {
    double deliver_at_s;
    RequestMeta meta;
    std::size_t attempt;  // index into attempts_
    vision::SatelliteFix fix;
  };
  void deliver_due_fixes(double t_s);
  // A fix the filter has decided on (fused, reset, rejected): counts, the matcher's heading, the
  // operator event, and the re-localization search's outcome.
  void finish_fix(const RequestMeta& m, std::size_t attempt, double rotation_deg,
                  estimation::eskf::FusionOutcome outcome, double t_s);
  // Settles the measurements the filter queued (camera records wait for the IMU past their
  // exposure) as the filter decides them.
  void settle_queued(double t_s);
  std::size_t record_attempt(const RequestMeta& m, const vision::SatelliteFix& fix);
  void handle_result(const RequestMeta& m, std::size_t attempt, vision::SatelliteFix fix, double t_s);
  void maybe_match(const CameraFrame& frame, bool vo_lost, double cell_coverage);
  // The autopilot attitude with the estimated heading offset removed.
  geo::EulerRad corrected_attitude() const;
  // 1-sigma of corrected_attitude()'s roll/pitch when they come from the filter; < 0: the AHRS's.
  double tilt_sigma_rad() const;
  // Height above ground over `where` (latest altitude minus the terrain there).
  double height_agl_m(const geo::LatLon& where);
  // The terrain around `nadir` as heights below the latest altitude (empty without a DEM).
  vision::HeightBelow terrain_below(const geo::LatLon& nadir) const;

  PipelineConfig config_;
  std::shared_ptr<const maps::MapSource> map_;
  estimation::EskfEstimator filter_;
  vision::VisualOdometry vo_;
  vision::CpuSatelliteMatcher matcher_;
  vision::KeyframePolicy keyframes_;
  vision::MatchBudget budget_;
  vision::ThermalLevel thermal_ = vision::ThermalLevel::kNormal;
  vision::Relocalizer reloc_;
  std::optional<estimation::AttitudeInput> attitude_;
  using FilterTilt = TiltAt;
  std::optional<FilterTilt> filter_tilt_;  // the filter's roll/pitch at attitude_'s time
  // The last second of attitude samples, each with the filter's tilt at its stamp: live a frame is
  // processed tens of ms after its exposure, when newer samples have arrived (attitude_at).
  std::deque<AttitudeSample> recent_attitudes_;
  std::optional<estimation::AltitudeInput> altitude_;
  std::deque<PendingFix> pending_;
  // Measurements the filter answered kQueued, by its ticket, until it decides them: a fix counts
  // as fused (and ends a search) only when the gate has taken it.
  struct Awaiting {
    enum class Kind { kVo, kFix, kHeading } kind = Kind::kVo;
    RequestMeta meta;           // kFix
    std::size_t attempt = 0;    // kFix
    double rotation_deg = 0.0;  // kFix: the matcher's rotation, for the heading once fused
  };
  std::map<std::uint64_t, Awaiting> awaiting_;
  std::vector<estimation::eskf::QueuedOutcome> decided_;  // scratch for settle_queued
  std::vector<MatchAttempt> attempts_;
  std::vector<SearchSpan> searches_;
  struct WeakCandidate {
    double t_s;
    Eigen::Vector2d offset_ne_m;  // candidate minus prediction at its frame
    double gsd_m;
  };
  std::deque<WeakCandidate> candidates_;
  // A weak candidate of a failed match; returns a voted fix when the last `votes` agree.
  std::optional<vision::SatelliteFix> vote(const MatchAttempt& a);
  std::vector<PipelineEvent> events_;
  PipelineStats stats_;
  std::int64_t frame_index_ = 0;
  std::map<std::uint64_t, RequestMeta> in_flight_;  // async jobs by id
  std::uint64_t next_job_id_ = 0;
  // Last: destroyed first, while the matcher and map it uses still exist.
  std::unique_ptr<vision::MatchWorker> worker_;
};

}  // namespace orthonav::pipeline

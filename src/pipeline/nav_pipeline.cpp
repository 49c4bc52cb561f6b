#include "pipeline/nav_pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

#include "geo/attitude.hpp"

namespace orthonav::pipeline {

namespace {
using estimation::eskf::FusionOutcome;

// The filter's configuration with the map's georeference error as its output's reference term: the
// map's own stated accuracy where it has one, else the configured default.
estimation::eskf::EskfConfig filter_config(const PipelineConfig& c, const maps::MapSource* map) {
  estimation::eskf::EskfConfig e = c.eskf;
  if (map) e.output.reference_sigma_m = std::max(e.output.reference_sigma_m, map_reference_sigma_m(c, *map));
  return e;
}

// kQueued is not accepted yet: the filter decides when the IMU has passed the record (settle_queued).
bool accepted(FusionOutcome o) { return o == FusionOutcome::kFused || o == FusionOutcome::kReset; }
}  // namespace

std::optional<AttitudeSample> attitude_at(const std::deque<AttitudeSample>& samples, double t_s) {
  if (samples.empty()) return std::nullopt;
  const auto after = std::find_if(samples.begin(), samples.end(),
                                  [t_s](const AttitudeSample& a) { return a.att.t_s > t_s; });
  if (after == samples.begin()) return *after;  // every sample is newer: the nearest
  const AttitudeSample& b = *std::prev(after);
  if (after == samples.end() || b.att.t_s == t_s || after->att.t_s - b.att.t_s > 0.2) return b;
  // Between two samples (ATTITUDE at 50 Hz: 20 ms apart).
  const AttitudeSample& a = *after;
  const double w = (t_s - b.att.t_s) / (a.att.t_s - b.att.t_s);
  AttitudeSample out;
  out.att = {t_s, b.att.roll_rad + w * (a.att.roll_rad - b.att.roll_rad),
             b.att.pitch_rad + w * (a.att.pitch_rad - b.att.pitch_rad),
             geo::wrap_pi(b.att.yaw_rad + w * geo::wrap_pi(a.att.yaw_rad - b.att.yaw_rad))};
  if (a.tilt && b.tilt)
    out.tilt = TiltAt{b.tilt->roll_rad + w * (a.tilt->roll_rad - b.tilt->roll_rad),
                      b.tilt->pitch_rad + w * (a.tilt->pitch_rad - b.tilt->pitch_rad),
                      std::max(a.tilt->sigma_rad, b.tilt->sigma_rad)};
  return out;
}

double map_reference_sigma_m(const PipelineConfig& c, const maps::MapSource& map) {
  const auto ce90 = map.stated_accuracy_ce90_m();
  return ce90 ? maps::ce90_to_sigma_per_axis_m(*ce90) : c.map_reference_sigma_m;
}

NavPipeline::NavPipeline(PipelineConfig config, std::shared_ptr<const maps::MapSource> map)
    : config_(std::move(config)),
      map_(std::move(map)),
      filter_(filter_config(config_, map_.get())),
      vo_(config_.camera, config_.vo),
      matcher_(config_.matcher),
      keyframes_(config_.keyframes),
      budget_(config_.match_budget),
      reloc_(config_.reloc, map_.get()) {
  if (config_.async_matching && map_) worker_ = std::make_unique<vision::MatchWorker>(matcher_, *map_, config_.match_queue);
}

void NavPipeline::poll(double t_s) { deliver_due_fixes(t_s); }

std::size_t NavPipeline::matches_in_flight() const { return worker_ ? in_flight_.size() : pending_.size(); }

int NavPipeline::sat_match_state() const {
  if (!map_) return 0;
  return reloc_.searching() ? 2 : 1;
}

double NavPipeline::height_agl_m(const geo::LatLon& where) {
  double ground_m = config_.ground_elevation_m;
  if (config_.dem) {
    if (const auto h = config_.dem->elevation_m(where)) ground_m = *h;
    else ++stats_.dem_misses;
  }
  return altitude_->alt_m - ground_m;
}

vision::HeightBelow NavPipeline::terrain_below(const geo::LatLon& nadir) const {
  if (!config_.dem || !altitude_ || !geo::is_valid(nadir)) return {};
  // A local tangent frame at the nadir is exact enough over a frame's footprint (a few km).
  return [dem = config_.dem, alt_m = altitude_->alt_m, frame = geo::LocalFrame({nadir.lat_deg, nadir.lon_deg, 0.0})](
             const Eigen::Vector2d& offset_en_m) {
    const geo::LatLonAlt p = frame.from_ned({offset_en_m.y(), offset_en_m.x(), 0.0});
    const auto ground_m = dem->elevation_m({p.lat_deg, p.lon_deg});
    return ground_m ? alt_m - *ground_m : std::numeric_limits<double>::quiet_NaN();
  };
}

geo::EulerRad NavPipeline::corrected_attitude() const {
  const double off = config_.correct_heading ? heading_offset_rad() : 0.0;
  if (tilt_sigma_rad() >= 0.0) return {filter_tilt_->roll_rad, filter_tilt_->pitch_rad, attitude_->yaw_rad - off};
  return {attitude_->roll_rad, attitude_->pitch_rad, attitude_->yaw_rad - off};
}

double NavPipeline::tilt_sigma_rad() const {
  return filter_tilt_ ? filter_tilt_->sigma_rad : -1.0;  // reset with every new attitude_
}

std::string NavPipeline::name() const {
  return map_ ? "eskf + visual odometry + satellite matching (" + matcher_.name() + ")" : "eskf + visual odometry";
}

void NavPipeline::initialize(const estimation::InitialFix& fix) {
  filter_.initialize(fix);
  // The filter dropped what it had queued: those fixes were never fused.
  for (const auto& [seq, a] : awaiting_)
    if (a.kind == Awaiting::Kind::kFix) finish_fix(a.meta, a.attempt, a.rotation_deg, FusionOutcome::kRejectedInvalid, fix.t_s);
  awaiting_.clear();
}

void NavPipeline::on_imu(const estimation::ImuInput& imu) {
  filter_.on_imu(imu);
  settle_queued(imu.t_s);
  // In line (replay): a result lands match_latency_s after its frame, as the worker's would in
  // flight, not at the next frame.
  if (!pending_.empty() && pending_.front().deliver_at_s <= imu.t_s) deliver_due_fixes(imu.t_s);
}

void NavPipeline::settle_queued(double t_s) {
  if (awaiting_.empty()) return;
  decided_.clear();
  filter_.take_queued_outcomes(decided_);
  for (const auto& d : decided_) {
    const auto it = awaiting_.find(d.seq);
    if (it == awaiting_.end()) continue;  // a clone, or a record the pipeline does not follow
    const Awaiting a = it->second;
    awaiting_.erase(it);
    switch (a.kind) {
      case Awaiting::Kind::kVo: accepted(d.outcome) ? ++stats_.vo_fused : ++stats_.vo_rejected; break;
      case Awaiting::Kind::kHeading: stats_.heading_updates += accepted(d.outcome); break;
      case Awaiting::Kind::kFix: finish_fix(a.meta, a.attempt, a.rotation_deg, d.outcome, t_s); break;
    }
  }
}

void NavPipeline::on_attitude(const estimation::AttitudeInput& att) {
  filter_.on_attitude(att);
  if (!(std::isfinite(att.roll_rad) && std::isfinite(att.pitch_rad) && std::isfinite(att.yaw_rad))) return;
  attitude_ = att;
  // The filter's tilt stands for this sample only while the filter is at its time (IMU-rate epochs);
  // otherwise the sample is used as reported.
  const estimation::eskf::Eskf& f = filter_.filter();
  filter_tilt_.reset();
  if (config_.filter_tilt && f.initialized() && f.aligned() && std::abs(f.time_s() - att.t_s) <= 0.02) {
    // At the sample's own stamp: live the filter's epoch is up to an IMU period from it (RAW_IMU
    // at 100 Hz is stamped at its window's start), which in a turn is a lag the camera's time
    // offset would absorb.
    const geo::EulerRad e = geo::euler_from_quat(f.q_body_to_ned_at(att.t_s));
    // What differs from frame to frame (VO): the part the AHRS tilt error, common to a VO pair,
    // does not explain. A fix carries the whole tilt error in its model (position_ne_model).
    const double sigma = f.tilt_sigma_given_ahrs_rad();
    if (std::isfinite(e.roll) && std::isfinite(e.pitch) && std::isfinite(sigma))
      filter_tilt_ = FilterTilt{e.roll, e.pitch, sigma};
  }
  recent_attitudes_.push_back({att, filter_tilt_});
  while (recent_attitudes_.size() > 256 || att.t_s - recent_attitudes_.front().att.t_s > 1.0) recent_attitudes_.pop_front();
}

void NavPipeline::on_altitude(const estimation::AltitudeInput& alt) {
  filter_.on_altitude(alt);
  if (std::isfinite(alt.alt_m)) altitude_ = alt;
}

estimation::NavEstimate NavPipeline::estimate_at(double t_s) const { return filter_.estimate_at(t_s); }

bool NavPipeline::on_hint(double t_s, const geo::LatLon& hint, double hint_sigma_m) {
  const auto now = filter_.gps_output(t_s);
  // Clearly better (under half the hint's sigma) and not asking for help: the hint is not used.
  if (now.valid && now.sigma_h_m < 0.5 * hint_sigma_m && !reloc_.searching()) {
    char text[120];
    std::snprintf(text, sizeof text, "hint not applied: the estimate (sigma %.0f m) is better than a %.0f m hint",
                  now.sigma_h_m, hint_sigma_m);
    events_.push_back({PipelineEvent::Kind::kHintReceived, t_s, text});
    return false;
  }
  const auto dr = filter_.estimate_at(t_s);
  filter_.on_hint({t_s, hint, hint_sigma_m});
  reloc_.on_operator_hint(t_s, hint, {dr.position.lat_deg, dr.position.lon_deg});
  return true;
}

void NavPipeline::on_frame(const CameraFrame& frame) {
  ++stats_.frames;
  if (const auto at = attitude_at(recent_attitudes_, frame.t_s)) {
    attitude_ = at->att;
    filter_tilt_ = at->tilt;
  }
  // Fixes "in flight" on the worker land first: they belong to earlier frames.
  deliver_due_fixes(frame.t_s);
  // The camera's height above the ground here: the lever of its tilt and its pointing rate in VO's
  // model (0: unknown).
  const auto nadir = filter_.estimate_at(frame.t_s).position;
  const double height_m = attitude_ && altitude_ ? height_agl_m(geo::LatLon{nadir.lat_deg, nadir.lon_deg}) : 0.0;
  const double lever_m = std::isfinite(height_m) && height_m > 0.0 ? height_m : 0.0;
  filter_.on_camera_frame(frame.t_s, lever_m);

  bool vo_lost = true;
  double cell_coverage = 1.0;  // unknown without VO: the matcher decides
  if (attitude_ && altitude_) {
    vision::VoFrame vf;
    vf.t_s = frame.t_s;
    vf.image = frame.image;
    vf.attitude = corrected_attitude();
    // The heading bias left after the correction is a filter state in VO's measurement model (it
    // turns a whole VO chain, so it is not frame-to-frame noise); VO carries only the white part.
    vf.heading_sigma_rad = config_.ahrs_yaw_white_sigma_rad;
    vf.attitude_sigma_rad = tilt_sigma_rad();
    ++(vf.attitude_sigma_rad >= 0.0 ? stats_.tilt_from_filter : stats_.tilt_from_autopilot);
    vf.height_agl_m = height_m;
    vf.height_below = terrain_below({nadir.lat_deg, nadir.lon_deg});
    const vision::VoResult vo = vo_.process(vf);
    stats_.vo_ms_total += vo.ms;
    stats_.vo_ms_max = std::max(stats_.vo_ms_max, vo.ms);
    vo_lost = vo.tracking_lost;
    if (vo.loss != vision::VoLoss::kBadInput) cell_coverage = vo.cell_coverage;
    if (vo.tracking_lost) ++stats_.vo_lost;
    if (vo.valid) {
      ++stats_.vo_valid;
      stats_.vo_reacquired += vo.reacquired;
      // The bias used at t1 stands for the pair's: it changes by far less than its sigma per frame.
      const double offset = config_.correct_heading ? heading_offset_rad() : 0.0;
      const auto outcome = filter_.on_vo({vo.t0_s, vo.t1_s, vo.displacement_ne_m, vo.cov_ne_m2, offset, lever_m});
      if (outcome == FusionOutcome::kQueued) awaiting_[filter_.filter().last_submitted_seq()] = {};
      else accepted(outcome) ? ++stats_.vo_fused : ++stats_.vo_rejected;
    }
    reloc_.on_vo(frame.t_s, vo.tracking_lost);
  }
  if (map_) maybe_match(frame, vo_lost, cell_coverage);
}

void NavPipeline::set_thermal(vision::ThermalLevel level) {
  thermal_ = level;
  filter_.set_matching_throttled(level == vision::ThermalLevel::kCritical);
}

void NavPipeline::maybe_match(const CameraFrame& frame, bool vo_lost, double cell_coverage) {
  if (!attitude_ || !altitude_) return;
  const auto drift = filter_.drift();
  vision::KeyframeInputs in;
  in.frame_index = frame_index_++;
  in.horiz_sigma_m = drift.sigma_h_m;
  in.vo_lost = vo_lost;
  in.relocalizing = reloc_.searching();
  in.thermal = thermal_;
  const auto decision = keyframes_.decide(in);
  if (!decision.match) {
    if (thermal_ == vision::ThermalLevel::kCritical) ++stats_.thermal_skipped;
    return;
  }
  const auto prediction = filter_.estimate_at(frame.t_s);
  const Eigen::Matrix2d cov_ne = filter_.filter().p_ne_cov();
  const geo::LatLon predicted{prediction.position.lat_deg, prediction.position.lon_deg};
  if (cell_coverage < config_.min_match_cell_coverage) {
    // Nothing a match could hold on to (cloud, water): a failed keyframe for the search, at no
    // matching cost.
    ++stats_.keyframes;
    ++stats_.texture_rejected;
    reloc_.plan_keyframe(frame.t_s, predicted, cov_ne, 0);
    return;
  }
  // Cheap failure: the matcher's work is bounded; a spent budget puts the keyframe off to a later
  // frame (the policy lets the next frame try again) and caps a search keyframe's regions.
  const int allowed = budget_.available(frame.t_s);
  if (allowed < 1) {
    keyframes_.cancel_last();
    ++stats_.budget_deferred;
    return;
  }
  ++stats_.keyframes;
  const auto plan = reloc_.plan_keyframe(frame.t_s, predicted, cov_ne, allowed);
  if (plan.searching && allowed < config_.reloc.regions_per_keyframe) ++stats_.budget_capped;
  budget_.spend(double(plan.regions.size()));
  const double heading_off = config_.correct_heading ? heading_offset_rad() : 0.0;
  const geo::EulerRad attitude = corrected_attitude();
  // The heading the requests carry is uncertain by the filter's bias sigma and the AHRS's own noise.
  const double yaw_sigma_rad = std::hypot(config_.correct_heading ? heading_offset_sigma_rad() : 0.0,
                                          config_.ahrs_yaw_white_sigma_rad);
  // A search that has failed as many keyframes as it takes to ask the operator, while no matcher
  // heading has confirmed the filter's for heading_confirmed_s, sweeps the heading wide too, at the
  // dead-reckoned position only (the likeliest region; the budget is charged the sweep's estimated
  // work, about twice a normal request's). A confirmed heading drifts 0.1 deg/sqrt(s): the search failing then is
  // not the heading's, and the budget is better spent on regions.
  const double since_heading_s =
      frame.t_s - filter_.filter().aid(estimation::eskf::AidKind::kHeading).time_last_fused_s;
  const bool sweep_wide = plan.searching && reloc_.consecutive_failures() >= config_.reloc.failures_to_request &&
                          !(since_heading_s <= config_.heading_confirmed_s);
  for (const auto& region : plan.regions) {
    vision::MatchRequest req;
    req.t_frame_s = frame.t_s;
    req.image = frame.image;
    req.camera = config_.camera;
    req.attitude = attitude;
    req.height_agl_m = height_agl_m(region.center);  // the terrain under this hypothesis
    req.height_below = terrain_below(region.center);
    // The tilt's error moves the fix by height x error: in the filter's fix model when the tilt is
    // the filter's (so not noise of the fix as well), the autopilot sample's noise otherwise.
    const bool tilt_from_filter = tilt_sigma_rad() >= 0.0;
    req.attitude_sigma_rad = tilt_from_filter ? 0.0 : config_.attitude_sigma_rad;
    req.yaw_sigma_rad = sweep_wide && region.offset_m == 0.0 ? std::max(yaw_sigma_rad, config_.search_yaw_sigma_rad)
                                                              : yaw_sigma_rad;
    req.predicted = region.center;
    req.predicted_cov_ne_m2 = cov_ne;
    req.search_radius_override_m = region.radius_m;
    ++stats_.matches_tried;
    const RequestMeta meta{frame.t_s, plan.id, region.center, region.offset_m, heading_off, attitude.yaw,
                           req.height_agl_m, tilt_from_filter};
    if (worker_) {
      const std::uint64_t id = next_job_id_++;
      in_flight_[id] = meta;
      worker_->submit({id, std::move(req)});  // a job it drops comes back from poll() as dropped
      continue;
    }
    vision::SatelliteFix fix = matcher_.match(req, *map_);
    const std::size_t idx = record_attempt(meta, fix);
    if (config_.shadow_matcher && !plan.searching) {
      const vision::SatelliteFix shadow = config_.shadow_matcher->match(req, *map_);
      MatchAttempt& a = attempts_[idx];
      a.shadow_run = true;
      a.shadow_ok = shadow.ok;
      a.shadow_position = shadow.position;
      a.shadow_ms = shadow.diag.ms_total;
    }
    pending_.push_back({frame.t_s + config_.match_latency_s, meta, idx, std::move(fix)});
  }
  if (plan.regions.empty()) reloc_.on_result(plan.id, false, frame.t_s);
}

std::optional<vision::SatelliteFix> NavPipeline::vote(const MatchAttempt& a) {
  const WeakVoteOptions& o = config_.vote;
  const auto& d = a.diag;
  if (!o.enabled || a.region_offset_m != 0.0 || !d.has_candidate || d.peak_score < o.min_peak ||
      d.peak_to_sidelobe < o.min_peak_to_sidelobe || d.uniqueness < o.min_uniqueness ||
      !geo::is_valid(a.searched_around))
    return std::nullopt;
  const geo::LocalFrame f({a.searched_around.lat_deg, a.searched_around.lon_deg, 0.0});
  const Eigen::Vector3d ned = f.to_ned({d.candidate.lat_deg, d.candidate.lon_deg, 0.0});
  candidates_.push_back({a.t_frame_s, {ned.x(), ned.y()}, d.coarse_gsd_m});
  while (!candidates_.empty() && candidates_.front().t_s < a.t_frame_s - o.window_s) candidates_.pop_front();
  const int n = o.votes;
  if (int(candidates_.size()) < n) return std::nullopt;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  double gsd = 0.0;
  for (int i = 0; i < n; ++i) {
    const auto& c = candidates_[candidates_.size() - 1 - i];
    mean += c.offset_ne_m / n;
    gsd = std::max(gsd, c.gsd_m);
  }
  if (mean.norm() > o.max_offset_m) return std::nullopt;
  const double tol = std::max(o.tolerance_m, 2.0 * gsd);
  double spread2 = 0.0;
  for (int i = 0; i < n; ++i) {
    const auto& c = candidates_[candidates_.size() - 1 - i];
    if ((c.offset_ne_m - mean).norm() > 0.5 * tol) return std::nullopt;
    spread2 += (c.offset_ne_m - mean).squaredNorm() / n;
  }
  candidates_.clear();  // used: the next vote needs fresh evidence
  vision::SatelliteFix fix;
  fix.t_frame_s = a.t_frame_s;
  fix.ok = true;
  fix.reason = vision::NoFixReason::kNone;
  fix.detail = "voted: " + std::to_string(n) + " agreeing weak peaks";
  const geo::LatLonAlt p = f.from_ned({mean.x(), mean.y(), 0.0});
  fix.position = {p.lat_deg, p.lon_deg};
  const double sigma = std::max({o.min_sigma_m, gsd, std::sqrt(spread2)});
  fix.cov_ne_m2 = Eigen::Matrix2d::Identity() * sigma * sigma;
  fix.diag = d;
  return fix;
}

std::size_t NavPipeline::record_attempt(const RequestMeta& m, const vision::SatelliteFix& fix) {
  stats_.match_ms_total += fix.diag.ms_total;
  stats_.match_ms_max = std::max(stats_.match_ms_max, fix.diag.ms_total);
  // The request was paid for as one reference request; its estimated work settles the difference.
  stats_.yaw_hypotheses += fix.diag.yaw_hypotheses;
  budget_.settle(fix.diag);
  MatchAttempt a;
  a.t_frame_s = m.t_frame_s;
  a.searched_around = m.searched_around;
  a.region_offset_m = m.region_offset_m;
  a.heading_offset_deg = m.heading_offset_rad * 180.0 / std::numbers::pi;
  a.ok = fix.ok;
  a.reason = fix.reason;
  a.position = fix.position;
  a.sigma_m = fix.ok ? std::sqrt(fix.cov_ne_m2.trace()) : 0.0;
  a.diag = fix.diag;
  attempts_.push_back(a);
  return attempts_.size() - 1;
}

void NavPipeline::handle_result(const RequestMeta& m, std::size_t attempt, vision::SatelliteFix fix, double t_s) {
  if (!fix.ok) {
    if (auto voted = vote(attempts_[attempt])) {
      ++stats_.voted_fixes;
      MatchAttempt& a = attempts_[attempt];
      a.voted = true;
      a.position = voted->position;
      a.sigma_m = std::sqrt(voted->cov_ne_m2.trace());
      fix = std::move(*voted);  // fused below like any fix (gate included); no heading update
      fix.diag.rotation_deg = std::nan("");
    }
  } else {
    candidates_.clear();
  }
  if (!fix.ok) {
    reloc_.on_result(m.keyframe_id, false, t_s);
    return;
  }
  ++stats_.matches_ok;
  const auto outcome =
      filter_.on_sat_fix({fix.t_frame_s, fix.position, fix.cov_ne_m2, m.height_agl_m, m.tilt_from_filter});
  if (outcome == FusionOutcome::kQueued) {
    // Here before the IMU has passed its exposure (a fast match): the gate decides later.
    awaiting_[filter_.filter().last_submitted_seq()] = {Awaiting::Kind::kFix, m, attempt, fix.diag.rotation_deg};
    return;
  }
  finish_fix(m, attempt, fix.diag.rotation_deg, outcome, t_s);
}

void NavPipeline::finish_fix(const RequestMeta& m, std::size_t attempt, double rotation_deg, FusionOutcome outcome,
                             double t_s) {
  const bool fused = accepted(outcome);
  fused ? ++stats_.fixes_fused : ++stats_.fixes_rejected;
  attempts_[attempt].fused = fused;
  // A fused fix measured the true heading: the yaw the request carried plus the rotation the
  // matcher found left between the orthorectified frame and the map.
  if (fused && config_.correct_heading && std::isfinite(rotation_deg)) {
    const double yaw = geo::wrap_pi(m.yaw_given_rad + rotation_deg * std::numbers::pi / 180.0);
    const auto heading = filter_.on_heading({m.t_frame_s, yaw, config_.matcher_yaw_sigma_rad});
    if (heading == FusionOutcome::kQueued)
      awaiting_[filter_.filter().last_submitted_seq()] = {Awaiting::Kind::kHeading, {}, 0, 0.0};
    else
      stats_.heading_updates += accepted(heading);
  }
  if (!fused) {
    char text[96];
    std::snprintf(text, sizeof text, "fix at t=%.1f s rejected: %s", m.t_frame_s, to_string(outcome));
    events_.push_back({PipelineEvent::Kind::kFixRejected, t_s, text});
  }
  reloc_.on_result(m.keyframe_id, fused, t_s);
}

void NavPipeline::deliver_due_fixes(double t_s) {
  settle_queued(t_s);
  if (worker_) {
    for (vision::MatchOutcome& o : worker_->poll()) {
      const auto it = in_flight_.find(o.id);
      if (it == in_flight_.end()) continue;
      const RequestMeta meta = it->second;
      in_flight_.erase(it);
      if (o.dropped) {
        ++stats_.matches_dropped;
        reloc_.on_result(meta.keyframe_id, false, t_s);
        continue;
      }
      const std::size_t idx = record_attempt(meta, o.fix);
      handle_result(meta, idx, std::move(o.fix), t_s);
    }
  }
  while (!pending_.empty() && pending_.front().deliver_at_s <= t_s) {
    PendingFix p = std::move(pending_.front());
    pending_.pop_front();
    handle_result(p.meta, p.attempt, std::move(p.fix), t_s);
  }
  for (const auto& e : reloc_.take_events()) {
    if (e.kind == vision::RelocEvent::Kind::kRelocalizationRequest) ++stats_.relocalization_requests;
    if (e.kind == vision::RelocEvent::Kind::kSearchStarted) searches_.push_back({e.t_s, std::nan(""), e.text});
    if (e.kind == vision::RelocEvent::Kind::kReanchored && !searches_.empty() && std::isnan(searches_.back().reanchored_s))
      searches_.back().reanchored_s = e.t_s;
    using K = vision::RelocEvent::Kind;
    const PipelineEvent::Kind kind = e.kind == K::kSearchStarted           ? PipelineEvent::Kind::kSearchStarted
                                     : e.kind == K::kRelocalizationRequest ? PipelineEvent::Kind::kRelocalizationRequest
                                     : e.kind == K::kReanchored            ? PipelineEvent::Kind::kReanchored
                                                                           : PipelineEvent::Kind::kHintReceived;
    events_.push_back({kind, e.t_s, e.text});
  }
}

const char* to_string(PipelineEvent::Kind k) {
  switch (k) {
    case PipelineEvent::Kind::kSearchStarted: return "search_started";
    case PipelineEvent::Kind::kRelocalizationRequest: return "relocalization_request";
    case PipelineEvent::Kind::kReanchored: return "reanchored";
    case PipelineEvent::Kind::kHintReceived: return "hint_received";
    case PipelineEvent::Kind::kFixRejected: return "fix_rejected";
  }
  return "?";
}

std::vector<PipelineEvent> NavPipeline::take_events() {
  std::vector<PipelineEvent> out;
  out.swap(events_);
  return out;
}

}  // namespace orthonav::pipeline

// orthonav's error-state Kalman filter (E1-E5): strapdown prediction at IMU rate, aid sources
// (autopilot attitude, altitude, VO displacement, delayed satellite fixes and their heading,
// operator hint, start-up fix) with identical bookkeeping, chi-square gating, bounded adaptive noise, Joseph-form updates,
// re-anchoring, exact delayed fusion over a history buffer, and the calibrated GPS output.
// Single-threaded core (time always passed in); outputs for other threads via predictor().
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "estimation/aid_source.hpp"
#include "estimation/eskf_history.hpp"
#include "estimation/eskf_measurements.hpp"
#include "estimation/eskf_output.hpp"
#include "estimation/eskf_propagation.hpp"
#include "estimation/eskf_state.hpp"
#include "estimation/estimator.hpp"
#include "estimation/output_predictor.hpp"
#include "geo/attitude.hpp"
#include "geo/geo.hpp"

namespace orthonav::estimation::eskf {

inline constexpr double kDegToRad = 0.017453292519943295;

struct AttitudeAidConfig {
  AidSourceConfig aid{true, 0.9999, 2.0, 1};
  double sigma_roll_pitch_rad = 0.5 * kDegToRad;  // sim AHRS: 0.3 deg white
  // The white part of the AHRS yaw error (sim AHRS: 1 deg white); its offset, which does not
  // average out, is the heading-bias state (HeadingBiasNoise).
  double sigma_yaw_rad = 2.0 * kDegToRad;
  // Innovations above this (that the gate still accepts) re-align the attitude instead of a
  // small-angle update (0 disables).
  double realign_innovation_rad = 10.0 * kDegToRad;
};

struct AltitudeAidConfig {
  AidSourceConfig aid{true, 0.9999, 5.0, 1};
  double sigma_m = 1.0;        // sim baro: 0.5 m white + slow drift
  double floor_sigma_m = 1.0;  // baro drift does not average out: deweighted likewise (0 disables)
};

struct PositionAidConfig {
  AidSourceConfig aid{true, 0.999, 30.0, 1};
  double min_sigma_m = 0.5;    // per axis; smaller stated covariances are raised to this
  // Per axis. Fixes against one map share its georeference error and the matcher's slowly varying
  // registration error, which do not average out: the fix is deweighted so the filter's position
  // variance never drops below floor^2 (0 disables).
  double floor_sigma_m = 0.0;
};

struct HintAidConfig {
  AidSourceConfig aid{true, 0.99999, 600.0, 1, false};
  double default_sigma_m = 200.0;  // E5 MANUAL: 200 m (DRMS, as horiz_accuracy)
  // A hint the gate rejects replaces the position (operator override) when no satellite fix has
  // been fused for this long; otherwise the confident, satellite-anchored filter keeps its own.
  double override_after_s = 30.0;
};

// The satellite matcher's measured true heading at a keyframe (the rotation it found between the
// orthorectified frame and the map, added to the yaw it was given).
struct HeadingAidConfig {
  AidSourceConfig aid{true, 0.9999, 120.0, 1};
  // Per measurement, at least: the matcher's own spread is 0.25 deg (measured on the evaluation
  // flights); camera-mount misalignment and orthorectification with a 0.5 deg roll/pitch error add
  // about as much again (a judgment value, not fitted).
  double min_sigma_rad = 0.5 * kDegToRad;
  // Two gated-out headings within this window that agree with each other (within 3 sigma of their
  // noise) say the split between true heading and AHRS bias is wrong by more than the covariance
  // allows (a compass further off than its datasheet): that split's variance grows by the
  // innovation squared and the heading is fused. Only fixes the position gate accepted (or
  // re-anchored on) carry a heading, so a false match does not get here.
  double reanchor_window_s = 60.0;
};

struct IntegrityConfig {
  double reset_event_m = 30.0;         // accepted horizontal corrections larger than this: reset event
  // Bounded re-anchoring when a confident filter keeps rejecting mutually consistent fixes.
  int reanchor_consistent_fixes = 3;   // this many consecutive gated-out fixes...
  double reanchor_window_s = 30.0;     // ...within this window...
  double reanchor_consistency_probability = 0.99;  // ...whose innovations agree (chi-square)...
  double reanchor_max_fix_sigma_m = 25.0;          // ...each with sigma per axis below this...
  double reanchor_min_interval_s = 60.0;           // ...at most once per interval...
  int reanchor_max_count = 20;                     // ...and this many times per flight
  double reanchor_velocity_sigma_mps = 2.0;        // velocity variance raised to at least this
  double min_variance = 1e-12;                     // diagonal floor (PD repair)
};

struct EskfConfig {
  ImuNoise imu;
  HeadingBiasNoise heading_bias;
  VoScaleNoise vo_scale;
  CameraTiltNoise camera_tilt;
  AhrsTiltNoise ahrs_tilt;
  CameraTimeNoise camera_time;
  // VO's model carries the camera tilt's shift through turns (eskf_measurements.hpp, VoCameraGeometry).
  // Off by default: on the simulated held-out flights, where the camera is 0-80 ms after its
  // timestamp, VO through turns pulled the camera-pitch estimate by about 0.009 deg per ms of that
  // offset at 800 m while the filter had no time-offset state, and the NAIP flights lost accuracy
  // (docs/vision.md, session 15).
  bool vo_camera_tilt = false;
  GapNoise gap;
  double max_imu_step_s = 0.05;      // longer IMU gaps are bridged at constant velocity (GapNoise)
  double imu_wait_s = 0.5;           // a measurement this far ahead of the IMU drives the clock itself
  double history_s = 1.5;            // how late a measurement may arrive and still be fused exactly
  double max_imu_rate_hz = 400.0;    // sizes the history buffers
  int checkpoint_every = 8;          // epochs between core checkpoints
  int max_log_records = 384;
  int max_pending_records = 64;
  double init_sigma_alt_m = 10.0;
  double init_sigma_roll_pitch_rad = 10.0 * kDegToRad;  // before the first ATTITUDE
  AttitudeAidConfig attitude;
  AltitudeAidConfig altitude;
  PositionAidConfig vo{{true, 0.999, 2.0, 2}, 0.02};
  // Floor 2 m per axis: on the simulator flights of scripts/vision_flights.sh it brings the reported
  // accuracy to 61 % (1x) / 97 % (2x) of frames, the DRMS expectation being 63 / 98 % (docs/estimation.md).
  PositionAidConfig sat{{true, 0.999, 30.0, 1}, 0.5, 2.0};
  HintAidConfig hint;
  HeadingAidConfig heading;
  IntegrityConfig integrity;
  OutputConfig output;
};

enum class EventType : uint8_t {
  kAligned,              // first attitude: IMU mechanisation starts
  kFixRejected,          // satellite fix gated out (value: test ratio)
  kPositionReset,        // accepted correction > reset_event_m (value: metres; delta_ne)
  kReanchor,             // consistent rejected fixes forced a position reset (value: metres)
  kHintOverride,         // operator hint replaced the position
  kDriftApproaching,     // sigma_h crossed drift_warn_fraction * budget: force matching
  kDriftExceeded,        // sigma_h crossed the budget
  kDriftRecovered,       // back under drift_clear_fraction * budget
  kSourceTimeout,        // an aid source timed out
  kEstimateInvalid,      // output turned invalid (value: InvalidReason)
  kEstimateValid,
  kMeasurementTooLate,   // older than the history buffer
  kCovarianceRepaired,   // non-finite or non-positive variance fixed
  kAttitudeRealigned,    // a large, covariance-consistent AHRS innovation reset the attitude (value: rad)
  kHeadingReanchor,      // two agreeing rejected matcher headings widened the heading/bias split (value: rad)
};
const char* to_string(EventType e);

struct FilterEvent {
  double t_s = 0.0;
  EventType type = EventType::kAligned;
  AidKind source = AidKind::kCount;
  double value = 0.0;
  Eigen::Vector2d delta_ne_m = Eigen::Vector2d::Zero();
};

// Live counters (not rewound by replays).
struct FilterCounters {
  uint64_t imu_samples = 0;
  uint64_t imu_dropped = 0;          // non-finite or not after the previous sample
  uint64_t imu_gaps = 0;             // steps bridged with the gap model
  uint64_t inputs_dropped = 0;       // non-finite / out-of-range measurements
  uint64_t too_late = 0;
  uint64_t queue_overflow = 0;
  uint64_t replays = 0;
  uint64_t replay_steps = 0;
  uint64_t max_replay_steps = 0;
  uint64_t events_dropped = 0;
  uint64_t queued_outcomes_dropped = 0;  // not taken before the next 2 * max_pending_records
};

// What became of a measurement that submit answered kQueued (seq: last_submitted_seq() then): the
// outcome of its first fusion, or kRejectedTooLate when the history no longer reached it.
struct QueuedOutcome {
  uint64_t seq = 0;
  FusionOutcome outcome = FusionOutcome::kNone;
};

struct DriftStatus {
  double sigma_h_m = 0.0;
  double budget_m = 0.0;
  double fraction = 0.0;
  bool force_matching = false;  // with hysteresis
  bool exceeded = false;
};

class Eskf {
 public:
  explicit Eskf(EskfConfig config = {});

  // Anchors the local frame at the fix and resets everything; attitude follows the first
  // fuse_attitude (until then the position runs at constant velocity). Safe to call again
  // (reboot recovery S3: pass a fix with a large sigma).
  void initialize(const InitialFix& fix);
  bool initialized() const { return frame_.has_value(); }
  bool aligned() const { return core_.aligned; }

  // IMU sample at t_s (held over the interval that follows it). False when dropped.
  bool on_imu(double t_s, const Eigen::Vector3d& gyro_radps, const Eigen::Vector3d& accel_mps2);

  // Measurements, each time-stamped when it was taken; up to history_s late is fused exactly.
  FusionOutcome fuse_attitude(double t_s, const geo::EulerRad& rpy);
  FusionOutcome fuse_altitude(double t_s, double alt_m);
  // pointing: the camera's height above the ground it matched, the lever of the camera-tilt state
  // (0: the fix does not observe it, e.g. a position from elsewhere), and whether the frame was placed
  // with the filter's roll/pitch (eskf_measurements.hpp, position_ne_model).
  FusionOutcome fuse_satellite(double t_s, const geo::LatLon& position, const Eigen::Matrix2d& cov_ne_m2,
                               const CameraPointing& pointing = {});
  FusionOutcome fuse_position_ne(double t_s, const Eigen::Vector2d& p_ne_m, const Eigen::Matrix2d& cov_ne_m2);
  // VO: ground-plane displacement p_ne(t1) - p_ne(t0), rotated into NED with the AHRS yaw minus
  // heading_offset_rad (the heading bias the caller corrected; the model is eskf_measurements.hpp's).
  // t0 should be a time given to mark_frame (or fuse_vo creates the clone while t0 is in the history).
  // camera_lever1_m: the camera's height above the ground at t1, the lever of its pointing rate (the
  // time offset's term) and, with the clone's and vo_camera_tilt, of the camera tilt's shift between
  // the two frames (0: both left out).
  FusionOutcome fuse_vo(double t0_s, double t1_s, const Eigen::Vector2d& d_ne_m, const Eigen::Matrix2d& cov_ne_m2,
                        double heading_offset_rad = 0.0, double camera_lever1_m = 0.0);
  FusionOutcome fuse_hint(double t_s, const geo::LatLon& position, double sigma_h_m);
  // The true heading (yaw, rad) at a keyframe time, measured by the satellite matcher.
  FusionOutcome fuse_heading(double t_s, double yaw_rad, double sigma_rad);
  // Clones the position at a camera-frame time (start of a later VO interval), with the nominal yaw
  // and camera_lever_m (the camera's height above the ground; 0: VO from this frame has no tilt term
  // and no pointing rate).
  FusionOutcome mark_frame(double t_s, double camera_lever_m = 0.0);
  void set_matching_throttled(bool throttled);

  // --- outputs (filter thread) ---
  double time_s() const { return core_.t_s; }
  const NominalState& state() const { return core_.x; }
  // The attitude at t_s, a moment from the current epoch (an AHRS sample's stamp between two IMU
  // samples): the nominal one turned by the held IMU sample's rate less the gyro bias over
  // t_s - time_s(), clamped to max_imu_step_s, as the next step would turn it.
  Eigen::Quaterniond q_body_to_ned_at(double t_s) const;
  // The AHRS heading bias (autopilot yaw minus true yaw) and its 1-sigma, rad.
  double ahrs_yaw_bias_rad() const { return core_.x.b_ahrs_yaw_rad; }
  double ahrs_yaw_bias_sigma_rad() const;
  // VO's scale (its measured ground displacement over the true one) and its 1-sigma.
  double vo_scale() const { return core_.x.k_vo; }
  double vo_scale_sigma() const;
  // The camera's tilt beyond the filter's attitude and the nominal mount (about body x, y) and its
  // 1-sigma per axis, rad.
  Eigen::Vector2d camera_tilt_rad() const { return core_.x.b_cam_tilt_rad; }
  Eigen::Vector2d camera_tilt_sigma_rad() const;
  // The autopilot's slow roll/pitch error (reported minus true) and its 1-sigma per axis, rad.
  Eigen::Vector2d ahrs_tilt_rad() const { return core_.x.b_ahrs_tilt_rad; }
  Eigen::Vector2d ahrs_tilt_sigma_rad() const;
  // The camera's exposure time minus its frame timestamp and its 1-sigma, s.
  double camera_time_offset_s() const { return core_.x.t_cam_s; }
  double camera_time_offset_sigma_s() const;
  // The 1-sigma of the filter's roll/pitch error that the AHRS tilt error does not explain (the
  // larger axis), rad: the part that differs from frame to frame, where the common part cancels
  // in a VO displacement (the conditional covariance of dtheta_{n,e} given db_ahrs_tilt).
  double tilt_sigma_given_ahrs_rad() const;
  ErrCov covariance() const { return core_.p.topLeftCorner<err::kSize, err::kSize>(); }
  const AugCov& augmented_covariance() const { return core_.p; }
  // Horizontal position covariance (north, east), m^2.
  Eigen::Matrix2d p_ne_cov() const { return core_.p.block<2, 2>(err::kP.offset, err::kP.offset); }
  const Clones& clones() const { return core_.clones; }
  const AidSourceStatus& aid(AidKind k) const { return core_.aid[static_cast<int>(k)]; }
  const FilterCounters& counters() const { return counters_; }
  int position_resets() const { return core_.n_position_resets; }
  int reanchors() const { return core_.n_reanchors; }
  int covariance_repairs() const { return core_.n_cov_repairs; }
  DriftStatus drift() const { return drift_; }
  GpsOutputSnapshot output() const { return predictor_.predict(core_.t_s); }
  std::optional<geo::LocalFrame> frame() const { return frame_; }
  const EskfConfig& config() const { return config_; }
  // Moves the events since the last call into `out` (appends); returns how many.
  size_t poll_events(std::vector<FilterEvent>& out);
  // The sequence number the last measurement submitted got: a kQueued answer's ticket.
  uint64_t last_submitted_seq() const { return next_seq_ - 1; }
  // Moves the outcomes of queued measurements decided since the last call into `out` (appends, in
  // the order decided); returns how many. A caller that acts on a measurement's acceptance (the
  // pipeline's re-localization) waits for this instead of taking kQueued as accepted.
  size_t take_queued_outcomes(std::vector<QueuedOutcome>& out);
  // Thread-safe: the GPS_INPUT loop's view.
  const OutputPredictor& predictor() const { return predictor_; }
  size_t history_memory_bytes() const;

 private:
  // Everything a replay must rewind: checkpointed whole.
  struct RejectedFix {
    double t_s = 0.0;
    Eigen::Vector2d y = Eigen::Vector2d::Zero();
    Eigen::Matrix2d c = Eigen::Matrix2d::Zero();  // R + P_ne at the time
  };
  struct Core {
    double t_s = 0.0;
    int64_t epoch = -1;
    ImuRecord imu;  // the sample at this epoch, held until the next
    // The gyro averaged over the last CameraTimeNoise::rate_smoothing_s (the camera pointing rate's
    // body rate: one sample's noise would bias the time offset toward 0); has_smoothed_gyro: begun.
    Vector3d smoothed_gyro_radps = Vector3d::Zero();
    bool has_smoothed_gyro = false;
    bool aligned = false;
    bool numerical_ok = true;
    NominalState x;
    AugCov p = AugCov::Zero();
    Clones clones{};
    AidSources aid = make_aid_sources();
    std::array<RejectedFix, 8> rejected{};
    int n_rejected = 0;
    double time_last_reanchor_s = kNever;
    int n_reanchors = 0;
    // The last gated-out matcher heading (innovation, its noise variance), for the heading re-anchor.
    double heading_rejected_t_s = kNever, heading_rejected_y_rad = 0.0, heading_rejected_r_rad2 = 0.0;
    int n_position_resets = 0;
    int n_cov_repairs = 0;
  };

  const AidSourceConfig& aid_config(AidKind k) const;
  const AidThresholds& thresholds(AidKind k) const { return thresholds_[static_cast<int>(k)]; }

  FusionOutcome submit(MeasurementRecord r);
  void advance(const ImuRecord& rec);
  void step(Core& c, const ImuRecord& next) const;
  void apply(Core& c, MeasurementRecord& r);
  void replay_from(int64_t epoch);
  void flush_pending(double t_limit_s, bool inclusive);
  // Puts a record ahead of the IMU (pending_) or waiting for it (held_) into its queue: kQueued.
  FusionOutcome queue(MeasurementLog& q, MeasurementRecord& r);
  // The epoch a record stamped t_s is fused at, or -1 when no checkpoint and IMU reach back that far.
  int64_t replayable_epoch(double t_s) const;
  void count_too_late(double t_s);
  void record_queued_outcome(uint64_t seq, FusionOutcome outcome);
  void prune();

  FusionOutcome apply_attitude(Core& c, const MeasurementRecord& r, bool first);
  FusionOutcome apply_altitude(Core& c, const MeasurementRecord& r);
  FusionOutcome apply_heading(Core& c, const MeasurementRecord& r, bool first);
  FusionOutcome apply_position(Core& c, const MeasurementRecord& r, AidKind kind, bool first);
  FusionOutcome on_position_rejected(Core& c, const MeasurementRecord& r, AidKind kind, const Eigen::Vector2d& z,
                                     const Eigen::Vector2d& y, double tau, bool first);
  FusionOutcome apply_vo(Core& c, const MeasurementRecord& r);
  // The body rate for the camera's pointing rate: the smoothed gyro less its bias (zero before any).
  static Vector3d smoothed_body_rate_radps(const Core& c);
  // The same for a camera measurement stamped t_s: the gyro's mean over its exposure's window
  // (CameraTimeNoise::rate_window_s) less the bias; the smoothed rate when the wait is off.
  Vector3d camera_body_rate_radps(const Core& c, double t_s) const;
  // Camera measurements wait for the IMU to cover their exposure's window (held_, then release_held).
  bool waits_for_rate(const MeasurementRecord& r) const;
  void release_held();
  void apply_clone(Core& c, const MeasurementRecord& r) const;
  template <int M>
  FusionOutcome kalman_update(Core& c, AidKind kind, const Eigen::Matrix<double, M, 1>& y,
                              const Eigen::Matrix<double, M, kAugSize>& h, const Eigen::Matrix<double, M, M>& r,
                              const Eigen::Matrix<double, M, 1>& z_record, double t_s, bool gate,
                              Eigen::Vector2d* correction_ne = nullptr);
  void repair_covariance(Core& c) const;
  void reset_position(Core& c, const Eigen::Vector2d& z_ne, const Eigen::Matrix2d& r_ne, double tau_s) const;
  bool reanchor_check(Core& c, const Eigen::Vector2d& y, const Eigen::Matrix2d& r_ne, double t_s) const;
  Eigen::Vector2d to_ne(const Core& c, double lat_deg, double lon_deg) const;

  void after_live_change();
  void publish();
  void emit(double t_s, EventType type, AidKind source = AidKind::kCount, double value = 0.0,
            const Eigen::Vector2d& delta = Eigen::Vector2d::Zero());

  EskfConfig config_;
  std::array<AidThresholds, kAidCount> thresholds_{};
  double reanchor_threshold_ = 0.0;  // chi-square quantile for the re-anchoring consistency test
  size_t imu_capacity_ = 0, checkpoint_slots_ = 0;
  std::optional<geo::LocalFrame> frame_;
  double alt_origin_m_ = 0.0;
  Core core_;
  ImuRing imu_;
  CheckpointRing<Core> checkpoints_;
  MeasurementLog log_;
  MeasurementLog pending_;
  MeasurementLog held_;  // camera measurements until the IMU passes t + rate_window_s (sorted by time)
  uint64_t next_seq_ = 0;
  bool in_replay_ = false;
  bool throttled_ = false;
  double t_last_input_s_ = kNever;
  FilterCounters counters_;
  DriftStatus drift_;
  bool last_valid_ = false;
  DropOldestRing<FilterEvent> events_;           // capacity kEventCapacity
  DropOldestRing<QueuedOutcome> queued_outcomes_;  // capacity 2 * max_pending_records
  OutputPredictor predictor_;
};

}  // namespace orthonav::estimation::eskf

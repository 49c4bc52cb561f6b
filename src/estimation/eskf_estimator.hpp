// The ESKF behind the Estimator interface (replay, demo, service), plus the inputs the interface
// does not carry: VO displacements and delayed satellite fixes from the vision side, operator
// hints (MAV_CMD_USER_1), thermal throttling, and the thread-safe GPS_INPUT snapshot.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "estimation/eskf.hpp"
#include "estimation/estimator.hpp"

namespace orthonav::estimation {

// Ground-plane displacement p_ne(t1) - p_ne(t0) in local NED metres, with its 2x2 covariance.
// t0 and t1 are camera-frame times as passed to on_frame (t0 may be any time still in the
// filter's history: the clone is then made retroactively). heading_offset_rad: the AHRS heading
// bias the displacement was rotated into NED with (the filter's estimate then; 0 for the raw
// AHRS yaw), so the filter can model the heading error left in it.
struct VoDisplacement {
  double t0_s = 0.0;
  double t1_s = 0.0;
  Eigen::Vector2d d_ne_m = Eigen::Vector2d::Zero();
  Eigen::Matrix2d cov_ne_m2 = Eigen::Matrix2d::Identity();
  double heading_offset_rad = 0.0;
  // The camera's height above the ground at t1 (with on_camera_frame's at t0, the lever of the camera
  // tilt's shift in a turn); 0: unknown, the tilt term is left out.
  double camera_height_m = 0.0;
};

// A satellite-match position measured at frame time t_s (may arrive up to history_s late).
// cov_ne_m2: 2x2 covariance of the (north, east) error in metres^2.
struct SatFix {
  double t_s = 0.0;
  geo::LatLon position;
  Eigen::Matrix2d cov_ne_m2 = Eigen::Matrix2d::Identity() * 25.0;
  // The camera's height above the ground it matched (the lever of the camera-tilt state); 0: unknown.
  double camera_height_m = 0.0;
  // The frame was placed with the filter's own roll/pitch (then its tilt error moves the fix too).
  bool tilt_from_filter = false;
};

// The true heading at a keyframe time, from the satellite matcher (eskf::Eskf::fuse_heading).
struct HeadingMeasurement {
  double t_s = 0.0;
  double yaw_rad = 0.0;
  double sigma_rad = 0.01;
};

struct OperatorHint {
  double t_s = 0.0;
  geo::LatLon position;
  double sigma_h_m = 200.0;  // DRMS, as horiz_accuracy
};

class EskfEstimator final : public Estimator {
 public:
  explicit EskfEstimator(eskf::EskfConfig config = {});

  std::string name() const override { return "eskf"; }
  void initialize(const InitialFix& fix) override;
  void on_imu(const ImuInput& imu) override;
  void on_attitude(const AttitudeInput& att) override;
  void on_altitude(const AltitudeInput& alt) override;
  // Clones the position at the frame time, the start of the next VO interval.
  void on_camera_frame(double t_s) override;
  // ...with the camera's height above the ground then (the start of a VO interval whose camera-tilt
  // shift the filter models).
  void on_camera_frame(double t_s, double camera_height_m);
  // Thread-safe (reads the output predictor). horiz_sigma_m carries horiz_accuracy_m.
  NavEstimate estimate_at(double t_s) const override;

  eskf::FusionOutcome on_vo(const VoDisplacement& vo);
  eskf::FusionOutcome on_sat_fix(const SatFix& fix);
  eskf::FusionOutcome on_hint(const OperatorHint& hint);
  eskf::FusionOutcome on_heading(const HeadingMeasurement& heading);
  void set_matching_throttled(bool throttled) { filter_.set_matching_throttled(throttled); }

  // Thread-safe: what the GPS_INPUT loop sends at t_s.
  eskf::GpsOutputSnapshot gps_output(double t_s) const { return filter_.predictor().predict(t_s); }
  const eskf::OutputPredictor& predictor() const { return filter_.predictor(); }
  // Filter thread only.
  const eskf::Eskf& filter() const { return filter_; }
  eskf::DriftStatus drift() const { return filter_.drift(); }
  size_t poll_events(std::vector<eskf::FilterEvent>& out) { return filter_.poll_events(out); }
  // What became of measurements the on_* calls answered kQueued (eskf::Eskf::take_queued_outcomes).
  size_t take_queued_outcomes(std::vector<eskf::QueuedOutcome>& out) { return filter_.take_queued_outcomes(out); }

 private:
  eskf::Eskf filter_;
};

}  // namespace orthonav::estimation

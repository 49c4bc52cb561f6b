// The walking-skeleton baseline: strapdown IMU dead reckoning from the start-up fix, attitude
// re-seeded from the autopilot's AHRS and height held by the barometer. No vision. It exists so the
// whole chain runs and is scored honestly until the error-state filter replaces it.
#pragma once

#include <optional>

#include "estimation/estimator.hpp"
#include "estimation/strapdown.hpp"

namespace orthonav::estimation {

struct DeadReckoningConfig {
  // Horizontal acceleration error the uncertainty model assumes: accelerometer bias plus tilt
  // error times g (0.3 deg of AHRS tilt error is 0.05 m/s^2), 1 sigma per axis.
  double accel_error_mps2 = 0.08;
  double max_imu_gap_s = 0.5;       // longer gaps are bridged at constant velocity and widen sigma
  double invalid_sigma_m = 2000.0;  // beyond this the estimate is reported as not valid
};

class DeadReckoningEstimator final : public Estimator {
 public:
  explicit DeadReckoningEstimator(DeadReckoningConfig config = {});

  std::string name() const override { return "dead-reckoning baseline"; }
  void initialize(const InitialFix& fix) override;
  void on_imu(const ImuInput& imu) override;
  void on_attitude(const AttitudeInput& att) override;
  void on_altitude(const AltitudeInput& alt) override;
  void on_camera_frame(double) override {}
  NavEstimate estimate_at(double t_s) const override;

  long dropped_inputs() const { return dropped_; }

 private:
  double sigma_h_at(double t_s) const;

  DeadReckoningConfig config_;
  std::optional<geo::LocalFrame> frame_;
  InitialFix fix_;
  NavState state_;
  double t_state_s_ = 0.0;
  std::optional<ImuInput> last_imu_;
  double gap_sigma_m_ = 0.0;  // extra uncertainty from bridged IMU gaps
  long dropped_ = 0;
};

}  // namespace orthonav::estimation

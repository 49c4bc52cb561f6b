// The navigation interface replay, the demo and the service drive: sensor inputs and camera frames
// in time order, the estimate valid at a requested time out. The full pipeline (nav_pipeline.hpp)
// implements it; FilterNavigator runs a filter-level estimator alone (the dead-reckoning baseline),
// so the images stay on this side of the seam and estimation never sees an image type.
#pragma once

#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "estimation/estimator.hpp"

namespace orthonav::pipeline {

// A camera frame as it reaches the navigator (the image is not owned).
struct CameraFrame {
  double t_s = 0.0;
  cv::Mat image;
};

class Navigator {
 public:
  virtual ~Navigator() = default;
  virtual std::string name() const = 0;
  virtual void initialize(const estimation::InitialFix& fix) = 0;
  virtual void on_imu(const estimation::ImuInput& imu) = 0;
  virtual void on_attitude(const estimation::AttitudeInput& att) = 0;
  virtual void on_altitude(const estimation::AltitudeInput& alt) = 0;
  virtual void on_frame(const CameraFrame& frame) = 0;
  // The state extrapolated to t_s (>= the last input time).
  virtual estimation::NavEstimate estimate_at(double t_s) const = 0;
};

// A filter without vision: frames only mark their time.
class FilterNavigator final : public Navigator {
 public:
  explicit FilterNavigator(std::unique_ptr<estimation::Estimator> estimator);
  std::string name() const override { return estimator_->name(); }
  void initialize(const estimation::InitialFix& fix) override { estimator_->initialize(fix); }
  void on_imu(const estimation::ImuInput& imu) override { estimator_->on_imu(imu); }
  void on_attitude(const estimation::AttitudeInput& att) override { estimator_->on_attitude(att); }
  void on_altitude(const estimation::AltitudeInput& alt) override { estimator_->on_altitude(alt); }
  void on_frame(const CameraFrame& frame) override { estimator_->on_camera_frame(frame.t_s); }
  estimation::NavEstimate estimate_at(double t_s) const override { return estimator_->estimate_at(t_s); }

 private:
  std::unique_ptr<estimation::Estimator> estimator_;
};

}  // namespace orthonav::pipeline

// Aid-source bookkeeping, identical for every measurement the ESKF fuses (attitude, altitude, VO,
// satellite fix, operator hint, start-up fix, the matcher's heading): last observation, noise, innovation, innovation
// variance, test ratio, fused/rejected, times and counts, the bounded adaptive noise scale, and a
// small start/active/timeout state machine. No filter maths here: the filter reports outcomes.
#pragma once

#include <array>
#include <cstdint>
#include <limits>

#include <Eigen/Core>

namespace orthonav::estimation::eskf {

enum class AidKind : uint8_t { kStartupFix, kAttitude, kAltitude, kVisualOdometry, kSatellite, kHint, kHeading, kCount };
inline constexpr int kAidCount = static_cast<int>(AidKind::kCount);
const char* to_string(AidKind kind);

enum class AidState : uint8_t {
  kInactive,  // nothing received yet
  kStarting,  // receiving, fewer than start_count consecutive fusions
  kActive,    // fusing
  kTimedOut,  // no fusion for timeout_s (what confidence and the failsafe look at)
};
const char* to_string(AidState state);

enum class FusionOutcome : uint8_t {
  kNone,
  kFused,
  kQueued,             // time-stamped ahead of the IMU: fused when the IMU reaches it
  kRejectedGate,       // chi-square innovation gate
  kRejectedInvalid,    // NaN/inf, out of range, not initialised
  kRejectedTooLate,    // older than the history buffer
  kRejectedNoClone,    // VO interval start not found among the position clones
  kRejectedModel,      // model not evaluable (gimbal lock) or innovation variance not positive definite
  kReset,              // not fused but applied as a position reset (re-anchoring, operator override)
};
const char* to_string(FusionOutcome outcome);

struct AidSourceConfig {
  bool gate_enabled = true;
  double gate_probability = 0.999;   // chi-square gate: P(consistent measurement passes)
  double timeout_s = 5.0;            // Starting/Active -> TimedOut without a fusion for this long
  int start_count = 1;               // consecutive fusions for Starting -> Active
  // Adaptive measurement noise: R_used = noise_scale * R. After each block of accepted
  // measurements the sum of their NIS (chi-square with block * dim dof when consistent) is
  // tested: above the inflate quantile the scale grows by `adaptive_step`, below the deflate
  // quantile it shrinks; bounded to [1, adaptive_max_scale] (the stated noise is a floor).
  bool adaptive = true;
  int adaptive_block = 10;
  double adaptive_step = 1.5;
  double adaptive_max_scale = 9.0;   // 3x in sigma
  double adaptive_inflate_probability = 0.99;
  double adaptive_deflate_probability = 0.5;
};

// Thresholds derived once from a config and the measurement dimension.
struct AidThresholds {
  int dim = 1;
  double gate = std::numeric_limits<double>::infinity();  // chi2_quantile(dim, gate_probability)
  double inflate = std::numeric_limits<double>::infinity();
  double deflate = 0.0;
};
AidThresholds make_thresholds(const AidSourceConfig& config, int dim);

inline constexpr double kNever = -std::numeric_limits<double>::infinity();

struct AidSourceStatus {
  AidKind kind = AidKind::kCount;
  AidState state = AidState::kInactive;
  // The last measurement processed (first `dim` entries used).
  int dim = 0;
  Eigen::Vector3d observation = Eigen::Vector3d::Zero();
  Eigen::Vector3d observation_variance = Eigen::Vector3d::Zero();  // diag of the R used (scaled)
  Eigen::Vector3d innovation = Eigen::Vector3d::Zero();
  Eigen::Vector3d innovation_variance = Eigen::Vector3d::Zero();   // diag of S = H P H^T + R
  double nis = 0.0;         // y^T S^-1 y
  double test_ratio = 0.0;  // nis / gate threshold: > 1 rejected
  bool fused = false;
  FusionOutcome last_outcome = FusionOutcome::kNone;
  double time_last_measurement_s = kNever;
  double time_last_fused_s = kNever;
  double time_state_change_s = kNever;
  uint32_t n_received = 0, n_fused = 0, n_rejected_gate = 0, n_rejected_other = 0, n_timeouts = 0;
  uint32_t consecutive_fused = 0, consecutive_rejected = 0;
  // Adaptive noise.
  double noise_scale = 1.0;
  double nis_block_sum = 0.0;
  int nis_block_count = 0;
};

using AidSources = std::array<AidSourceStatus, kAidCount>;
AidSources make_aid_sources();

// --- state machine -----------------------------------------------------------------------------
void aid_on_received(AidSourceStatus& s, double t_s);
void aid_on_outcome(AidSourceStatus& s, const AidSourceConfig& config, double t_s, FusionOutcome outcome);
// Returns true when the source just timed out.
bool aid_check_timeout(AidSourceStatus& s, const AidSourceConfig& config, double t_now_s);

// --- numbers -----------------------------------------------------------------------------------
// Records what the filter computed for one measurement of dimension dim (1..3).
void aid_record(AidSourceStatus& s, int dim, const double* z, const double* r_diag, const double* y,
                const double* s_diag, double nis, double gate_threshold);
// Feeds the NIS of an accepted measurement to the bounded adaptive noise scale.
void aid_adapt_noise(AidSourceStatus& s, const AidSourceConfig& config, const AidThresholds& thresholds, double nis);

}  // namespace orthonav::estimation::eskf

#include "estimation/aid_source.hpp"

#include <algorithm>
#include <cmath>

#include "estimation/chi_square.hpp"

namespace orthonav::estimation::eskf {

const char* to_string(AidKind kind) {
  switch (kind) {
    case AidKind::kStartupFix: return "startup";
    case AidKind::kAttitude: return "attitude";
    case AidKind::kAltitude: return "altitude";
    case AidKind::kVisualOdometry: return "vo";
    case AidKind::kSatellite: return "sat";
    case AidKind::kHint: return "hint";
    case AidKind::kHeading: return "heading";
    case AidKind::kCount: break;
  }
  return "?";
}

const char* to_string(AidState state) {
  switch (state) {
    case AidState::kInactive: return "inactive";
    case AidState::kStarting: return "starting";
    case AidState::kActive: return "active";
    case AidState::kTimedOut: return "timed_out";
  }
  return "?";
}

const char* to_string(FusionOutcome outcome) {
  switch (outcome) {
    case FusionOutcome::kNone: return "none";
    case FusionOutcome::kFused: return "fused";
    case FusionOutcome::kQueued: return "queued";
    case FusionOutcome::kRejectedGate: return "rejected_gate";
    case FusionOutcome::kRejectedInvalid: return "rejected_invalid";
    case FusionOutcome::kRejectedTooLate: return "rejected_too_late";
    case FusionOutcome::kRejectedNoClone: return "rejected_no_clone";
    case FusionOutcome::kRejectedModel: return "rejected_model";
    case FusionOutcome::kReset: return "reset";
  }
  return "?";
}

AidThresholds make_thresholds(const AidSourceConfig& c, int dim) {
  AidThresholds t;
  t.dim = dim;
  if (c.gate_enabled && c.gate_probability > 0.0 && c.gate_probability < 1.0) {
    t.gate = chi2_quantile(dim, c.gate_probability);
  }
  const int block_dof = std::max(1, c.adaptive_block) * dim;
  t.inflate = chi2_quantile(block_dof, std::clamp(c.adaptive_inflate_probability, 1e-9, 1.0 - 1e-9));
  t.deflate = chi2_quantile(block_dof, std::clamp(c.adaptive_deflate_probability, 1e-9, 1.0 - 1e-9));
  return t;
}

AidSources make_aid_sources() {
  AidSources s{};
  for (int i = 0; i < kAidCount; ++i) s[i].kind = static_cast<AidKind>(i);
  return s;
}

namespace {
void set_state(AidSourceStatus& s, AidState state, double t_s) {
  if (s.state == state) return;
  s.state = state;
  s.time_state_change_s = t_s;
}
}  // namespace

void aid_on_received(AidSourceStatus& s, double t_s) {
  ++s.n_received;
  s.time_last_measurement_s = std::max(s.time_last_measurement_s, t_s);
  if (s.state == AidState::kInactive || s.state == AidState::kTimedOut) {
    set_state(s, AidState::kStarting, t_s);
    s.consecutive_fused = 0;
  }
}

void aid_on_outcome(AidSourceStatus& s, const AidSourceConfig& config, double t_s, FusionOutcome outcome) {
  s.last_outcome = outcome;
  s.fused = outcome == FusionOutcome::kFused || outcome == FusionOutcome::kReset;
  if (s.fused) {
    ++s.n_fused;
    ++s.consecutive_fused;
    s.consecutive_rejected = 0;
    s.time_last_fused_s = std::max(s.time_last_fused_s, t_s);
    if (s.state != AidState::kActive && s.consecutive_fused >= static_cast<uint32_t>(std::max(1, config.start_count))) {
      set_state(s, AidState::kActive, t_s);
    }
    return;
  }
  s.consecutive_fused = 0;
  ++s.consecutive_rejected;
  if (outcome == FusionOutcome::kRejectedGate) {
    ++s.n_rejected_gate;
  } else {
    ++s.n_rejected_other;
  }
}

bool aid_check_timeout(AidSourceStatus& s, const AidSourceConfig& config, double t_now_s) {
  if (s.state != AidState::kActive && s.state != AidState::kStarting) return false;
  // A starting source times out from its first measurement, an active one from its last fusion.
  const double since = s.state == AidState::kActive ? s.time_last_fused_s : std::max(s.time_last_fused_s, s.time_state_change_s);
  if (t_now_s - since <= config.timeout_s) return false;
  set_state(s, AidState::kTimedOut, t_now_s);
  ++s.n_timeouts;
  return true;
}

void aid_record(AidSourceStatus& s, int dim, const double* z, const double* r_diag, const double* y,
                const double* s_diag, double nis, double gate_threshold) {
  s.dim = dim;
  s.observation.setZero();
  s.observation_variance.setZero();
  s.innovation.setZero();
  s.innovation_variance.setZero();
  for (int i = 0; i < dim && i < 3; ++i) {
    s.observation(i) = z[i];
    s.observation_variance(i) = r_diag[i];
    s.innovation(i) = y[i];
    s.innovation_variance(i) = s_diag[i];
  }
  s.nis = nis;
  s.test_ratio = std::isfinite(gate_threshold) && gate_threshold > 0.0 ? nis / gate_threshold : 0.0;
}

void aid_adapt_noise(AidSourceStatus& s, const AidSourceConfig& config, const AidThresholds& t, double nis) {
  if (!config.adaptive || !std::isfinite(nis)) return;
  s.nis_block_sum += nis;
  if (++s.nis_block_count < std::max(1, config.adaptive_block)) return;
  // A consistent source gives sum ~ chi2(block * dim): inflate only on strong evidence (1 % false
  // alarms), deflate back toward the stated noise once the evidence is gone.
  if (s.nis_block_sum > t.inflate) {
    s.noise_scale = std::min(config.adaptive_max_scale, s.noise_scale * config.adaptive_step);
  } else if (s.nis_block_sum < t.deflate) {
    s.noise_scale = std::max(1.0, s.noise_scale / config.adaptive_step);
  }
  s.nis_block_sum = 0.0;
  s.nis_block_count = 0;
}

}  // namespace orthonav::estimation::eskf

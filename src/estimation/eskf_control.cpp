// Control: what the filter does when the measurements disagree with it — re-anchoring on a run of
// mutually consistent fixes it keeps rejecting (bounded in rate and count), the operator hint's
// override, and the position reset both use. Policy only; the maths is in eskf_fusion.cpp.
#include <algorithm>
#include <cmath>

#include "estimation/eskf.hpp"
#include "estimation/eskf_internal.hpp"

namespace orthonav::estimation::eskf {

using namespace detail;

void Eskf::reset_position(Core& c, const Eigen::Vector2d& z_ne, const Eigen::Matrix2d& r_ne, double tau_s) const {
  // PX4-style reset: the horizontal position becomes the measurement, its covariance the
  // measurement's, correlations are dropped; clones described the old position and go too.
  c.x.p_ned_m.head<2>() = z_ne - tau_s * c.x.v_ned_mps.head<2>();
  zero_rows_cols(c.p, err::kP.offset, 2);
  c.p.block<2, 2>(err::kP.offset, err::kP.offset) = r_ne;
  for (int k = 0; k < kMaxClones; ++k) {
    c.clones[k].active = false;
    zero_rows_cols(c.p, clone_slice(k).offset, kCloneDim);
  }
  const double vv = config_.integrity.reanchor_velocity_sigma_mps * config_.integrity.reanchor_velocity_sigma_mps;
  for (int i = err::kV.offset; i < err::kV.offset + 2; ++i) c.p(i, i) = std::max(c.p(i, i), vv);
  repair_covariance(c);
}

bool Eskf::reanchor_check(Core& c, const Eigen::Vector2d& y, const Eigen::Matrix2d& r_ne, double t_s) const {
  const IntegrityConfig& ic = config_.integrity;
  const double max_var = ic.reanchor_max_fix_sigma_m * ic.reanchor_max_fix_sigma_m;
  if (std::max(r_ne(0, 0), r_ne(1, 1)) > max_var) return false;  // only precise fixes may re-anchor
  // Remember this rejection (newest last), forget those outside the window.
  const int cap = static_cast<int>(c.rejected.size());
  if (c.n_rejected == cap) {
    std::rotate(c.rejected.begin(), c.rejected.begin() + 1, c.rejected.end());
    --c.n_rejected;
  }
  RejectedFix& f = c.rejected[c.n_rejected++];
  f.t_s = t_s;
  f.y = y;
  f.c = r_ne + c.p.block<2, 2>(err::kP.offset, err::kP.offset);
  int first = 0;
  while (first < c.n_rejected && c.rejected[first].t_s < t_s - ic.reanchor_window_s) ++first;
  const int n = std::max(2, ic.reanchor_consistent_fixes);
  if (c.n_rejected - first < n) return false;
  if (c.n_reanchors >= ic.reanchor_max_count || t_s - c.time_last_reanchor_s < ic.reanchor_min_interval_s) {
    return false;
  }
  // Do the last n innovations agree on one offset? Information-weighted mean, then chi-square
  // of the residuals with 2 (n - 1) dof. Random false matches do not; a filter that is off does.
  Eigen::Matrix2d info = Eigen::Matrix2d::Zero();
  Eigen::Vector2d info_y = Eigen::Vector2d::Zero();
  for (int i = c.n_rejected - n; i < c.n_rejected; ++i) {
    const Eigen::Matrix2d ci = c.rejected[i].c.inverse();
    info += ci;
    info_y += ci * c.rejected[i].y;
  }
  const Eigen::Vector2d mean = info.ldlt().solve(info_y);
  double chi2 = 0.0;
  for (int i = c.n_rejected - n; i < c.n_rejected; ++i) {
    const Eigen::Vector2d d = c.rejected[i].y - mean;
    chi2 += d.dot(c.rejected[i].c.ldlt().solve(d));
  }
  if (!(chi2 <= reanchor_threshold_)) return false;
  c.n_rejected = 0;
  return true;
}

// A position measurement the gate refused: re-anchor on a run of consistent precise fixes, let an
// operator hint override a filter without recent fixes, else record the rejection.
FusionOutcome Eskf::on_position_rejected(Core& c, const MeasurementRecord& r, AidKind kind, const Eigen::Vector2d& z,
                                         const Eigen::Vector2d& y, double tau, bool first) {
  const AidSourceConfig& cfg = aid_config(kind);
  AidSourceStatus& s = c.aid[static_cast<int>(kind)];
  const Eigen::Vector2d before = c.x.p_ned_m.head<2>();
  if (kind == AidKind::kSatellite) {
    if (first) emit(r.t_s, EventType::kFixRejected, kind, s.test_ratio);
    if (reanchor_check(c, y, r.r * s.noise_scale, r.t_s)) {
      reset_position(c, z, r.r * s.noise_scale, tau);
      ++c.n_reanchors;
      c.time_last_reanchor_s = r.t_s;
      aid_on_outcome(s, cfg, r.t_s, FusionOutcome::kReset);
      const Eigen::Vector2d delta = c.x.p_ned_m.head<2>() - before;
      if (first) emit(r.t_s, EventType::kReanchor, kind, delta.norm(), delta);
      return FusionOutcome::kReset;
    }
  } else if (kind == AidKind::kHint &&
             r.t_s - c.aid[static_cast<int>(AidKind::kSatellite)].time_last_fused_s > config_.hint.override_after_s) {
    // The operator knows better than a filter that has had no satellite fix for a while.
    reset_position(c, z, r.r, tau);
    aid_on_outcome(s, cfg, r.t_s, FusionOutcome::kReset);
    const Eigen::Vector2d delta = c.x.p_ned_m.head<2>() - before;
    if (first) emit(r.t_s, EventType::kHintOverride, kind, delta.norm(), delta);
    return FusionOutcome::kReset;
  }
  aid_on_outcome(s, cfg, r.t_s, FusionOutcome::kRejectedGate);
  return FusionOutcome::kRejectedGate;
}

}  // namespace orthonav::estimation::eskf

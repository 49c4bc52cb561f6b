#include "vision/match_budget.hpp"

#include <algorithm>
#include <cmath>

namespace orthonav::vision {

namespace {
constexpr int kUnbounded = 1 << 20;

double mpx(double side_px) { return side_px * side_px / 1e6; }
}  // namespace

double estimated_match_ms(const MatchBudgetOptions& o, const MatchDiagnostics& d) {
  if (d.coarse_window_px <= 0) return 0.0;
  return o.coarse_ms_per_mpx * std::max(1, d.yaw_hypotheses) * mpx(d.coarse_window_px) +
         o.fine_ms_per_mpx * mpx(std::max(0, d.fine_window_px)) +
         o.source_ms_per_mpx * double(std::max<std::int64_t>(0, d.source_px_read)) / 1e6;
}

MatchBudget::MatchBudget(MatchBudgetOptions o) : o_(o), tokens_(std::max(0.0, o.burst)), last_t_s_(0.0) {}

int MatchBudget::available(double t_s) {
  if (!(o_.requests_per_s > 0.0)) return kUnbounded;
  if (std::isfinite(t_s)) {
    if (started_ && t_s > last_t_s_) add((t_s - last_t_s_) * o_.requests_per_s);
    if (!started_ || t_s > last_t_s_) last_t_s_ = t_s;
    started_ = true;
  }
  return int(std::floor(tokens_ + 1e-9));
}

void MatchBudget::add(double tokens) {
  const double cap = std::max(1.0, o_.burst);
  tokens_ = std::clamp(tokens_ + tokens, -cap, cap);
}

void MatchBudget::spend(double requests) {
  if (o_.requests_per_s > 0.0 && requests > 0.0) add(-requests);
}

void MatchBudget::settle(const MatchDiagnostics& d) {
  if (!(o_.requests_per_s > 0.0) || !(o_.reference_request_ms > 0.0)) return;
  const double work = estimated_match_ms(o_, d) / o_.reference_request_ms;
  if (std::isfinite(work)) add(1.0 - work);
}

}  // namespace orthonav::vision

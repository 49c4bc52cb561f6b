#include "vision/match_budget.hpp"

#include <algorithm>
#include <cmath>

namespace orthonav::vision {

namespace {
constexpr int kUnbounded = 1 << 20;
}

MatchBudget::MatchBudget(MatchBudgetOptions o) : o_(o), tokens_(std::max(0.0, o.burst)), last_t_s_(0.0) {}

int MatchBudget::available(double t_s) {
  if (!(o_.requests_per_s > 0.0)) return kUnbounded;
  if (std::isfinite(t_s)) {
    if (started_ && t_s > last_t_s_) tokens_ = std::min(std::max(1.0, o_.burst), tokens_ + (t_s - last_t_s_) * o_.requests_per_s);
    if (!started_ || t_s > last_t_s_) last_t_s_ = t_s;
    started_ = true;
  }
  return int(std::floor(tokens_ + 1e-9));
}

void MatchBudget::spend(double tokens) {
  if (o_.requests_per_s > 0.0 && tokens > 0.0) tokens_ = std::max(-std::max(1.0, o_.burst), tokens_ - tokens);
}

}  // namespace orthonav::vision

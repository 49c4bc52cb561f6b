// A bound on the satellite matcher's work: a token bucket over flight time, one token per match
// request of up to three coarse headings (a wider heading sweep is charged for when its result
// comes back, and may leave the bucket in debt). Over ground where matching keeps failing, the re-localization search would otherwise
// match every frame in several regions and fall behind real time (issue #11, "cheap failure").
// Pure and deterministic: the caller passes the frame time.
#pragma once

namespace orthonav::vision {

struct MatchBudgetOptions {
  // Sustained requests per second of flight (<= 0: unbounded). 2.4/s = 0.8 per frame at 3 fps:
  // one request costs 50-90 ms on one core of the x86 development machine (the seven evaluation
  // flights' matches.csv), so the matcher stays under ~20 % of a core and the pipeline above 3x
  // real time on the hardest flight. Judgment value, not fitted to a figure.
  double requests_per_s = 2.4;
  // Saved up in normal flight (one request per 5 frames) and spent at once when a search starts:
  // three full three-region keyframes at the full rate before the sustained rate applies.
  double burst = 9.0;
};

class MatchBudget {
 public:
  explicit MatchBudget(MatchBudgetOptions o = {});
  // Whole requests the budget allows at t_s (refilled since the previous call; a time that does
  // not advance refills nothing). Unbounded: a large number.
  int available(double t_s);
  // Takes `tokens` (requests, or the extra headings a result reports, 1 per 3); the bucket may go
  // into debt, down to -burst, and then allows nothing until it has refilled.
  void spend(double tokens);
  const MatchBudgetOptions& options() const { return o_; }

 private:
  MatchBudgetOptions o_;
  double tokens_;
  double last_t_s_;
  bool started_ = false;
};

}  // namespace orthonav::vision

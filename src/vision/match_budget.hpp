// A bound on the satellite matcher's work: a token bucket over flight time whose token is one
// reference request (reference_request_ms of estimated work). A keyframe pays one token per region
// when it is planned; when the result comes back, the difference to the match's estimated work is
// settled (a wide heading sweep or a large window pays more, a small window is refunded), so the
// bound is on work, not on a count of requests. Over ground where matching keeps failing, the
// re-localization search would otherwise match every frame in several regions and fall behind real
// time (issue #11, "cheap failure"). Pure and deterministic: the caller passes the frame time, and
// the work is estimated from the sizes the match reports, never from a clock.
#pragma once

#include "vision/satellite_matcher.hpp"

namespace orthonav::vision {

struct MatchBudgetOptions {
  // Sustained reference requests per second of flight (<= 0: unbounded). 2.4/s x 70 ms = 170 ms of
  // matching per second of flight, ~17 % of one core of the x86 development machine, so the
  // pipeline stays above 3x real time with VO and the filter beside it. Judgment value, not fitted.
  double requests_per_s = 2.4;
  // Saved up in normal flight (one request per 5 frames) and spent at once when a search starts:
  // three full three-region keyframes at the full rate before the sustained rate applies.
  double burst = 9.0;
  // One token: the 50-90 ms a typical request took on the development machine when the rate was set.
  double reference_request_ms = 70.0;
  // The work model, ms on one core of the development machine: coarse x headings x (coarse window
  // side)^2 + fine x (fine window side)^2 + source x stored pixels read, windows in Mpx. Least squares
  // (no constant) over the seven development flights' matches.csv (1959 matches, session 9): per
  // flight the mean is predicted within -10 % (Banepa) .. +11 % (NAIP 2016); single matches scatter
  // (R^2 0.03-0.93) with the machine's load. A timing model, not fitted to any accuracy figure.
  // The frame's own orthorectification is not in it: every flight had the same camera.
  double coarse_ms_per_mpx = 135.5;
  double fine_ms_per_mpx = 111.3;
  double source_ms_per_mpx = 13.4;
};

// The estimated work (ms) of a match from the sizes its diagnostics report; 0 for a match that
// stopped before any map window was cut.
double estimated_match_ms(const MatchBudgetOptions& o, const MatchDiagnostics& d);

class MatchBudget {
 public:
  explicit MatchBudget(MatchBudgetOptions o = {});
  // Whole reference requests the budget allows at t_s (refilled since the previous call; a time
  // that does not advance refills nothing). Unbounded: a large number.
  int available(double t_s);
  // Takes `requests` reference requests (a keyframe's regions, when it is planned).
  void spend(double requests);
  // A result came back: its estimated work minus the one request paid for it. The bucket stays
  // within [-burst, burst]; in debt it allows nothing until it has refilled.
  void settle(const MatchDiagnostics& d);
  const MatchBudgetOptions& options() const { return o_; }

 private:
  void add(double tokens);
  MatchBudgetOptions o_;
  double tokens_;
  double last_t_s_;
  bool started_ = false;
};

}  // namespace orthonav::vision

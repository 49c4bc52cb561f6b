#include <algorithm>
#include <cmath>

#include "autopilot_sim/autopilot_sim.hpp"

namespace orthonav::autopilot_sim {

namespace {
double pct(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto i = static_cast<std::size_t>(pos);
  const double f = pos - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}
bool in_any(const std::vector<Outage>& o, double t, double margin_s) {
  return std::any_of(o.begin(), o.end(), [&](const Outage& x) { return t >= x.start_s && t < x.end_s + margin_s; });
}
}  // namespace

nlohmann::json score_gps_input(const std::vector<ReceivedFix>& fixes, const std::vector<Outage>& outages, double from_s,
                               double to_s) {
  std::vector<double> err, gaps, ages;
  int w10 = 0, w20 = 0, w50 = 0, c1 = 0, c2 = 0;
  double sq = 0.0;
  const ReceivedFix* prev = nullptr;
  for (const auto& f : fixes) {
    if (f.t_s < from_s || f.t_s > to_s) continue;
    // Scored outside outages (and the 5 s after one, while the filter re-converges, is still scored:
    // only the time without inputs is excluded).
    if (!in_any(outages, f.t_s, 0.0)) {
      err.push_back(f.error_m);
      w10 += f.error_m <= 10.0;
      w20 += f.error_m <= 20.0;
      w50 += f.error_m <= 50.0;
      c1 += f.error_m <= f.horiz_accuracy_m;
      c2 += f.error_m <= 2.0 * f.horiz_accuracy_m;
      sq += f.error_m * f.error_m;
      if (std::isfinite(f.age_ms)) ages.push_back(f.age_ms);
    }
    // Gaps: between consecutive messages when neither side of the gap touches an outage.
    if (prev && !in_any(outages, prev->t_s, 1.5) && !in_any(outages, f.t_s, 1.5) &&
        !std::any_of(outages.begin(), outages.end(), [&](const Outage& o) { return prev->t_s < o.start_s && f.t_s > o.start_s; }))
      gaps.push_back(1e3 * (f.t_s - prev->t_s));
    prev = &f;
  }
  const double n = static_cast<double>(err.size());
  double outage_s = 0.0;
  for (const auto& o : outages) outage_s += std::max(0.0, std::min(o.end_s, to_s) - std::max(o.start_s, from_s));
  const double active_s = std::max(1e-9, to_s - from_s - outage_s);
  nlohmann::json j;
  j["frames"] = err.size();
  // Coverage: the share of 100 ms slots of the active time that got a message (10 Hz is 100 %).
  j["coverage"] = std::min(1.0, n / (active_s * 10.0));
  j["within_10m"] = n ? w10 / n : 0.0;
  j["within_20m"] = n ? w20 / n : 0.0;
  j["within_50m"] = n ? w50 / n : 0.0;
  j["median_m"] = pct(err, 0.5);
  j["p95_m"] = pct(err, 0.95);
  j["rmse_m"] = n ? std::sqrt(sq / n) : 0.0;
  j["max_m"] = err.empty() ? 0.0 : *std::max_element(err.begin(), err.end());
  j["calib_1x"] = n ? c1 / n : 0.0;
  j["calib_2x"] = n ? c2 / n : 0.0;
  j["rate_hz"] = n / active_s;
  j["gap_p50_ms"] = pct(gaps, 0.5);
  j["gap_p99_ms"] = pct(gaps, 0.99);
  j["gap_max_ms"] = gaps.empty() ? 0.0 : *std::max_element(gaps.begin(), gaps.end());
  j["age_p50_ms"] = pct(ages, 0.5);
  j["age_p99_ms"] = pct(ages, 0.99);
  j["scored_from_s"] = from_s;
  j["scored_to_s"] = to_s;
  nlohmann::json outs = nlohmann::json::array();
  for (const auto& o : outages) {
    double last_after_start = -1.0, first_after_end = -1.0;
    for (const auto& f : fixes) {
      if (f.t_s >= o.start_s && f.t_s < o.end_s) last_after_start = f.t_s - o.start_s;
      if (f.t_s >= o.end_s && first_after_end < 0) first_after_end = f.t_s - o.end_s;
    }
    outs.push_back({{"start_s", o.start_s}, {"end_s", o.end_s},
                    {"sent_for_s_after_start", last_after_start < 0 ? 0.0 : last_after_start},
                    {"resumed_after_s", first_after_end}});
  }
  j["outages"] = outs;
  return j;
}

}  // namespace orthonav::autopilot_sim

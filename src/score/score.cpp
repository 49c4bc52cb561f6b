#include "score/score.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numeric>
#include <sstream>

#include <nlohmann/json.hpp>

#include "dataset/csv.hpp"

namespace orthonav::score {

namespace fs = std::filesystem;
using dataset::DatasetError;

namespace {

constexpr double kNearestMaxS = 0.5;     // an estimate further from the frame time is no estimate of it
constexpr double kMinDriftRunM = 100.0;  // shorter dead-reckoned runs say more about noise than drift

bool is_dead_reckoned(const std::string& source) { return source == "dr" || source == "vo" || source == "imu"; }

// Index of the estimate matching t_s, or -1. The nearest in time wins, so an estimate stamped with
// the frame's own time (within 1 ms: CSV rounding) is always preferred over a neighbour.
int match_estimate(const std::vector<Estimate>& estimates, const std::vector<size_t>& by_time, double t_s) {
  const size_t after = static_cast<size_t>(
      std::lower_bound(by_time.begin(), by_time.end(), t_s, [&](size_t i, double t) { return estimates[i].t_s < t; }) -
      by_time.begin());
  int best = -1;
  double best_dt_s = kNearestMaxS;
  for (size_t k = after == 0 ? 0 : after - 1; k <= after && k < by_time.size(); ++k) {
    const double dt_s = std::abs(estimates[by_time[k]].t_s - t_s);
    if (dt_s <= best_dt_s && (best < 0 || dt_s < best_dt_s)) {
      best = static_cast<int>(by_time[k]);
      best_dt_s = dt_s;
    }
  }
  return best;
}

double median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  if (values.size() % 2) return values[mid];
  return (values[mid] + *std::max_element(values.begin(), values.begin() + mid)) / 2.0;
}

// Error growth per km over maximal runs of consecutive dead-reckoned frames of at least kMinDriftRunM.
std::optional<double> drift_m_per_km(const std::vector<geo::LatLon>& truth, const std::vector<FrameError>& frames) {
  double growth_m = 0.0, flown_m = 0.0;
  size_t i = 0;
  while (i < frames.size()) {
    if (!frames[i].has_estimate || !is_dead_reckoned(frames[i].source)) {
      ++i;
      continue;
    }
    size_t end = i;  // last frame of the run
    double run_m = 0.0;
    while (end + 1 < frames.size() && frames[end + 1].has_estimate && is_dead_reckoned(frames[end + 1].source)) {
      run_m += geo::distance_m(truth[end], truth[end + 1]);
      ++end;
    }
    if (run_m >= kMinDriftRunM) {
      growth_m += frames[end].error_m - frames[i].error_m;
      flown_m += run_m;
    }
    i = end + 1;
  }
  if (flown_m <= 0.0) return std::nullopt;
  return growth_m / (flown_m / 1000.0);
}

}  // namespace

Score compute_score(const std::vector<Estimate>& estimates, const std::vector<dataset::TruthRecord>& truth,
                    const RunTimings& timings) {
  std::vector<size_t> by_time(estimates.size());
  std::iota(by_time.begin(), by_time.end(), size_t{0});
  std::stable_sort(by_time.begin(), by_time.end(),
                   [&](size_t a, size_t b) { return estimates[a].t_s < estimates[b].t_s; });

  Score score;
  score.timings = timings;
  score.frames = static_cast<int>(truth.size());
  score.realtime_factor = timings.wall_s > 0.0 ? timings.flight_duration_s / timings.wall_s : 0.0;
  std::vector<geo::LatLon> truth_path;
  std::vector<double> errors_m;
  int within_10 = 0, within_20 = 0, within_50 = 0, calibrated_1x = 0, calibrated_2x = 0;
  double squared_sum = 0.0;
  for (const dataset::TruthRecord& t : truth) {
    FrameError f;
    f.t_s = t.t_s;
    f.truth = {t.position.lat_deg, t.position.lon_deg};
    if (const int match = match_estimate(estimates, by_time, t.t_s); match >= 0) {
      const Estimate& e = estimates[static_cast<size_t>(match)];
      f.source = e.source;
      f.horiz_accuracy_m = e.horiz_accuracy_m;
      // An invalid estimate is what the autopilot would get at that moment: nothing.
      f.has_estimate = e.valid;
      f.estimate = {e.position.lat_deg, e.position.lon_deg};
    }
    if (f.has_estimate) {
      f.error_m = geo::horizontal_error_m(f.truth, f.estimate);
      errors_m.push_back(f.error_m);
      squared_sum += f.error_m * f.error_m;
      score.max_m = std::max(score.max_m, f.error_m);
      within_10 += f.error_m <= 10.0;
      within_20 += f.error_m <= 20.0;
      within_50 += f.error_m <= 50.0;
      calibrated_1x += f.error_m <= f.horiz_accuracy_m;
      calibrated_2x += f.error_m <= 2.0 * f.horiz_accuracy_m;
    }
    if (!truth_path.empty()) score.distance_km += geo::distance_m(truth_path.back(), f.truth) / 1000.0;
    truth_path.push_back(f.truth);
    score.per_frame.push_back(std::move(f));
  }
  if (score.frames > 0) {
    const double n = score.frames;
    score.coverage = static_cast<double>(errors_m.size()) / n;
    score.within_10m = within_10 / n;
    score.within_20m = within_20 / n;
    score.within_50m = within_50 / n;
  }
  if (!errors_m.empty()) {
    const double n = static_cast<double>(errors_m.size());
    score.rmse_m = std::sqrt(squared_sum / n);
    score.calib_1x = calibrated_1x / n;
    score.calib_2x = calibrated_2x / n;
    score.median_m = median(std::move(errors_m));
  }
  score.drift_m_per_km = drift_m_per_km(truth_path, score.per_frame);
  return score;
}

void write_estimates_csv(const fs::path& file, const std::vector<Estimate>& estimates) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw DatasetError(file.string(), 0, 0, "cannot write file (does its folder exist and is it writable?)");
  out << "t_s,valid,lat_deg,lon_deg,alt_m,horiz_accuracy_m,source\n";
  for (const Estimate& e : estimates) {
    if (!std::isfinite(e.t_s))
      throw DatasetError(file.string(), 0, 0, "cannot write an estimate with a non-finite t_s");
    // An invalid estimate carries no position worth keeping; empty fields say so plainly.
    const bool finite = std::isfinite(e.position.lat_deg) && std::isfinite(e.position.lon_deg) &&
                        std::isfinite(e.position.alt_m) && std::isfinite(e.horiz_accuracy_m);
    if (e.valid && !finite)
      throw DatasetError(file.string(), 0, 0,
                         "valid estimate at t_s " + dataset::csv::exact(e.t_s) +
                             " has a non-finite position or accuracy; mark it invalid");
    // Exact values, so that re-scoring this file reproduces the run's score bit for bit.
    out << dataset::csv::exact(e.t_s) << "," << (e.valid ? 1 : 0) << ",";
    if (finite)
      out << dataset::csv::exact(e.position.lat_deg) << "," << dataset::csv::exact(e.position.lon_deg) << ","
          << dataset::csv::exact(e.position.alt_m) << "," << dataset::csv::exact(e.horiz_accuracy_m);
    else
      out << ",,,";
    out << "," << dataset::csv::checked_text(file, "source", e.source) << "\n";
  }
  out.flush();
  if (!out) throw DatasetError(file.string(), 0, 0, "writing failed (disk full?)");
}

std::vector<Estimate> read_estimates_csv(const fs::path& file) {
  dataset::csv::Reader in(file);
  const int t = in.required_column("t_s"), valid = in.required_column("valid"), lat = in.required_column("lat_deg"),
            lon = in.required_column("lon_deg"), alt = in.column("alt_m"),
            accuracy = in.required_column("horiz_accuracy_m"), source = in.column("source");
  std::vector<Estimate> estimates;
  while (in.next_row()) {
    Estimate e;
    e.t_s = in.number(t);
    const std::string_view flag = in.text(valid);
    if (flag != "0" && flag != "1") in.fail(valid, "valid must be 0 or 1, not '" + std::string(flag) + "'");
    e.valid = flag == "1";
    if (source >= 0) e.source = std::string(in.text(source));
    // Invalid rows may leave the position empty; valid ones must give it in full.
    auto value = [&](int column) { return e.valid ? in.number(column) : in.optional_number(column).value_or(0.0); };
    e.position = {value(lat), value(lon), alt >= 0 ? in.optional_number(alt).value_or(0.0) : 0.0};
    e.horiz_accuracy_m = value(accuracy);
    if (std::abs(e.position.lat_deg) > 90.0) in.fail(lat, "lat_deg is outside [-90, 90]");
    if (std::abs(e.position.lon_deg) > 180.0) in.fail(lon, "lon_deg is outside [-180, 180]");
    if (e.horiz_accuracy_m < 0.0) in.fail(accuracy, "horiz_accuracy_m must not be negative");
    estimates.push_back(std::move(e));
  }
  return estimates;
}

void write_timings_json(const fs::path& file, const RunTimings& timings) {
  nlohmann::ordered_json json;
  json["flight_duration_s"] = timings.flight_duration_s;
  json["wall_s"] = timings.wall_s;
  json["stages"] = nlohmann::ordered_json::array();
  for (const StageTiming& s : timings.stages)
    json["stages"].push_back({{"stage", s.stage}, {"total_ms", s.total_ms}, {"calls", s.calls}, {"max_ms", s.max_ms}});
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw DatasetError(file.string(), 0, 0, "cannot write file (does its folder exist and is it writable?)");
  out << json.dump(2) << "\n";
  out.flush();
  if (!out) throw DatasetError(file.string(), 0, 0, "writing failed (disk full?)");
}

namespace {

// 1-based line and column of a byte offset, for parse errors.
std::pair<int, int> line_column(const std::string& text, size_t offset) {
  int line = 1, column = 1;
  for (size_t i = 0; i < std::min(offset, text.size()); ++i) {
    if (text[i] == '\n') {
      ++line;
      column = 1;
    } else {
      ++column;
    }
  }
  return {line, column};
}

double json_number(const fs::path& file, const nlohmann::json& object, const std::string& key,
                   const std::string& where) {
  const auto it = object.find(key);
  if (it == object.end()) throw DatasetError(file.string(), 0, 0, where + "missing key '" + key + "'");
  if (!it->is_number() || !std::isfinite(it->get<double>()) || it->get<double>() < 0.0)
    throw DatasetError(file.string(), 0, 0, where + "'" + key + "' must be a non-negative number");
  return it->get<double>();
}

}  // namespace

RunTimings read_timings_json(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw DatasetError(file.string(), 0, 0, "cannot open file (does it exist and is it readable?)");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  const std::string text = buffer.str();
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    // e.byte is 1-based and points just past the offending character.
    const auto [line, column] = line_column(text, e.byte > 0 ? e.byte - 1 : 0);
    throw DatasetError(file.string(), line, column, "not valid JSON");
  }
  if (!json.is_object()) throw DatasetError(file.string(), 0, 0, "must hold a JSON object");
  RunTimings timings;
  timings.flight_duration_s = json_number(file, json, "flight_duration_s", "");
  timings.wall_s = json_number(file, json, "wall_s", "");
  if (json.contains("stages")) {
    if (!json["stages"].is_array()) throw DatasetError(file.string(), 0, 0, "'stages' must be an array");
    for (size_t i = 0; i < json["stages"].size(); ++i) {
      const nlohmann::json& s = json["stages"][i];
      const std::string where = "stages[" + std::to_string(i) + "]: ";
      if (!s.is_object() || !s.contains("stage") || !s["stage"].is_string())
        throw DatasetError(file.string(), 0, 0, where + "must be an object with a text 'stage'");
      timings.stages.push_back({s["stage"].get<std::string>(), json_number(file, s, "total_ms", where),
                                static_cast<long>(json_number(file, s, "calls", where)),
                                json_number(file, s, "max_ms", where)});
    }
  }
  return timings;
}

}  // namespace orthonav::score

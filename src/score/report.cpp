// The run report: score.json (the figures), per_frame.csv (every frame), track.png and error.png.
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "dataset/csv.hpp"
#include "score/plots.hpp"
#include "score/score.hpp"

namespace orthonav::score {

namespace fs = std::filesystem;
using dataset::DatasetError;
namespace csv = dataset::csv;

namespace {

void write_text(const fs::path& file, const std::string& text) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw DatasetError(file.string(), 0, 0, "cannot write file (is the report folder writable?)");
  out << text;
  out.flush();
  if (!out) throw DatasetError(file.string(), 0, 0, "writing failed (disk full?)");
}

void write_png(const fs::path& file, const cv::Mat& image) {
  bool written = false;
  try {
    written = cv::imwrite(file.string(), image);
  } catch (const cv::Exception&) {
    written = false;
  }
  if (!written) throw DatasetError(file.string(), 0, 0, "cannot write PNG (is the report folder writable?)");
}

// Full precision: the figures must equal what compute_score returned, and re-scoring the written
// estimates.csv (exact) reproduces them bit for bit.
nlohmann::ordered_json score_json(const Score& score, const std::string& title) {
  nlohmann::ordered_json j;
  j["title"] = title;
  j["frames"] = score.frames;
  j["coverage"] = score.coverage;
  j["within_10m"] = score.within_10m;
  j["within_20m"] = score.within_20m;
  j["within_50m"] = score.within_50m;
  j["median_m"] = score.median_m;
  j["rmse_m"] = score.rmse_m;
  j["max_m"] = score.max_m;
  j["calib_1x"] = score.calib_1x;
  j["calib_2x"] = score.calib_2x;
  j["drift_m_per_km"] = score.drift_m_per_km ? nlohmann::ordered_json(*score.drift_m_per_km) : nullptr;
  j["distance_km"] = score.distance_km;
  j["realtime_factor"] = score.realtime_factor;
  j["flight_duration_s"] = score.timings.flight_duration_s;
  j["wall_s"] = score.timings.wall_s;
  nlohmann::ordered_json stages = nlohmann::ordered_json::object();
  for (const StageTiming& s : score.timings.stages) {
    stages[s.stage] = {{"total_ms", s.total_ms},
                       {"mean_ms", s.calls > 0 ? s.total_ms / static_cast<double>(s.calls) : 0.0},
                       {"max_ms", s.max_ms},
                       {"calls", s.calls}};
  }
  j["timings"] = stages;
  return j;
}

std::string per_frame_csv(const fs::path& file, const Score& score) {
  std::string out = "t_s,has_estimate,error_m,horiz_accuracy_m,source,truth_lat,truth_lon,est_lat,est_lon\n";
  for (const FrameError& f : score.per_frame) {
    out += csv::fixed(f.t_s, 9) + "," + (f.has_estimate ? "1" : "0") + ",";
    out +=
        (f.has_estimate ? csv::fixed(f.error_m, 3) + "," + csv::fixed(f.horiz_accuracy_m, 3) : std::string(",")) + ",";
    out += csv::checked_text(file, "source", f.source) + ",";
    out += csv::fixed(f.truth.lat_deg, 9) + "," + csv::fixed(f.truth.lon_deg, 9) + ",";
    out +=
        f.has_estimate ? csv::fixed(f.estimate.lat_deg, 9) + "," + csv::fixed(f.estimate.lon_deg, 9) : std::string(",");
    out += "\n";
  }
  return out;
}

std::string percent(double fraction) { return detail::format_value(100.0 * fraction, 1) + " %"; }

}  // namespace

void write_report(const fs::path& dir, const Score& score, const maps::GeoRaster* map, const std::string& title) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) throw DatasetError(dir.string(), 0, 0, "cannot create the report folder: " + error.message());
  // Replace, not throw, on invalid UTF-8 (a title made from a folder name, say).
  write_text(dir / "score.json",
             score_json(score, title).dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
  write_text(dir / "per_frame.csv", per_frame_csv(dir / "per_frame.csv", score));
  write_png(dir / "track.png", detail::draw_track(score, map, title));
  write_png(dir / "error.png", detail::draw_error_plot(score, title));
}

std::string summary_text(const Score& score) {
  using detail::format_value;
  std::string text = "frames " + std::to_string(score.frames) + ", coverage " + percent(score.coverage) +
                     ", within 10/20/50 m " + format_value(100.0 * score.within_10m, 1) + " / " +
                     format_value(100.0 * score.within_20m, 1) + " / " + format_value(100.0 * score.within_50m, 1) +
                     " %\n";
  text += "error median " + format_value(score.median_m, 1) + " m, rmse " + format_value(score.rmse_m, 1) + " m, max " +
          format_value(score.max_m, 1) + " m; reported accuracy holds " + percent(score.calib_1x) + " (1x), " +
          percent(score.calib_2x) + " (2x)\n";
  text += "distance " + format_value(score.distance_km, 2) + " km, dead-reckoning drift " +
          (score.drift_m_per_km ? format_value(*score.drift_m_per_km, 1) + " m/km" : std::string("n/a")) +
          ", realtime factor " + (score.realtime_factor > 0 ? format_value(score.realtime_factor, 1) + "x" : "n/a") +
          "\n";
  if (!score.timings.stages.empty()) {
    text += "stages (mean/max ms):";
    for (const StageTiming& s : score.timings.stages)
      text += " " + s.stage + " " + format_value(s.calls > 0 ? s.total_ms / static_cast<double>(s.calls) : 0.0, 1) +
              "/" + format_value(s.max_ms, 1);
    text += "\n";
  }
  return text;
}

}  // namespace orthonav::score

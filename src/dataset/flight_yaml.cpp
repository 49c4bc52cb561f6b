// flight.yaml: the flight description (schema in docs/replay_format.md). Every problem is reported
// at the offending key or value with its dotted name and what it must be.
#include <cmath>
#include <fstream>
#include <set>

#include <yaml-cpp/yaml.h>

#include "dataset/csv.hpp"
#include "dataset/internal.hpp"

namespace orthonav::dataset {

namespace fs = std::filesystem;

namespace {

class YamlReader {
 public:
  explicit YamlReader(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const YAML::Node& at, const std::string& problem) const {
    const YAML::Mark mark = at.Mark();
    throw DatasetError(file_, mark.line + 1, mark.column + 1, problem);
  }

  // A mapping with exactly the known keys: a misspelt optional key would otherwise be silently ignored.
  void check_mapping(const YAML::Node& node, const std::string& name, const std::set<std::string>& known) const {
    if (!node.IsMap()) fail(node, (name.empty() ? "the document" : name) + " must be a mapping of keys to values");
    for (const auto& entry : node) {
      const std::string key = entry.first.Scalar();
      if (known.count(key)) continue;
      std::string expected;
      for (const std::string& k : known) expected += (expected.empty() ? "" : ", ") + k;
      fail(entry.first, "unknown key '" + dotted(name, key) + "' (expected one of: " + expected + ")");
    }
  }

  YAML::Node required(const YAML::Node& map, const std::string& name, const std::string& key) const {
    const YAML::Node value = map[key];
    if (!value) fail(map, "missing required key '" + dotted(name, key) + "'");
    if (value.IsNull()) fail(value, dotted(name, key) + " has no value");
    return value;
  }

  double number(const YAML::Node& node, const std::string& name, const char* must_be = "a number") const {
    double value = 0.0;
    if (!node.IsScalar() || !YAML::convert<double>::decode(node, value) || !std::isfinite(value))
      fail(node, name + " must be " + must_be);
    return value;
  }

  double positive(const YAML::Node& node, const std::string& name) const {
    const double value = number(node, name, "a positive number");
    if (!(value > 0.0)) fail(node, name + " must be a positive number");
    return value;
  }

  int positive_integer(const YAML::Node& node, const std::string& name) const {
    int value = 0;
    if (!node.IsScalar() || !YAML::convert<int>::decode(node, value) || value <= 0)
      fail(node, name + " must be a positive integer");
    return value;
  }

  std::vector<double> numbers(const YAML::Node& node, const std::string& name, size_t count) const {
    const std::string must_be = "a list of " + std::to_string(count) + " numbers";
    if (!node.IsSequence() || node.size() != count) fail(node, name + " must be " + must_be);
    std::vector<double> values;
    for (const YAML::Node& item : node) values.push_back(number(item, name, must_be.c_str()));
    return values;
  }

  std::string text(const YAML::Node& node, const std::string& name) const {
    if (node.IsNull()) return {};
    if (!node.IsScalar()) fail(node, name + " must be a text");
    return node.Scalar();
  }

  static std::string dotted(const std::string& parent, const std::string& key) {
    return parent.empty() ? key : parent + "." + key;
  }

 private:
  std::string file_;
};

geo::CameraModel read_camera(const YamlReader& in, const YAML::Node& node) {
  in.check_mapping(node, "camera",
                   {"width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "distortion", "q_cam_to_body"});
  geo::CameraModel camera;
  camera.width_px = in.positive_integer(in.required(node, "camera", "width_px"), "camera.width_px");
  camera.height_px = in.positive_integer(in.required(node, "camera", "height_px"), "camera.height_px");
  camera.fx_px = in.positive(in.required(node, "camera", "fx_px"), "camera.fx_px");
  camera.fy_px = in.positive(in.required(node, "camera", "fy_px"), "camera.fy_px");
  camera.cx_px = in.number(in.required(node, "camera", "cx_px"), "camera.cx_px");
  camera.cy_px = in.number(in.required(node, "camera", "cy_px"), "camera.cy_px");
  if (node["distortion"] && !node["distortion"].IsNull()) {
    const std::vector<double> k = in.numbers(node["distortion"], "camera.distortion [k1, k2, p1, p2, k3]", 5);
    std::copy(k.begin(), k.end(), camera.distortion.begin());
  }
  camera.q_cam_to_body = geo::CameraModel::nadir_mount();
  if (const YAML::Node q_node = node["q_cam_to_body"]; q_node && !q_node.IsNull()) {
    const std::vector<double> q = in.numbers(q_node, "camera.q_cam_to_body [w, x, y, z]", 4);
    camera.q_cam_to_body = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    // Hand-typed quaternions carry a few digits; anything further off is a mistake, not rounding.
    if (std::abs(camera.q_cam_to_body.norm() - 1.0) > 1e-3)
      in.fail(q_node, "camera.q_cam_to_body must be a unit quaternion [w, x, y, z] (its norm is " +
                          std::to_string(camera.q_cam_to_body.norm()) + ")");
    // Written files already hold a unit quaternion; leave its bits alone so files round-trip exactly.
    if (std::abs(camera.q_cam_to_body.norm() - 1.0) > 1e-12) camera.q_cam_to_body.normalize();
  }
  return camera;
}

void read_initial_fix(const YamlReader& in, const YAML::Node& node, FlightInfo& flight) {
  in.check_mapping(node, "initial_fix", {"lat_deg", "lon_deg", "alt_m", "sigma_m"});
  const YAML::Node lat = in.required(node, "initial_fix", "lat_deg"), lon = in.required(node, "initial_fix", "lon_deg");
  flight.initial_fix.lat_deg = in.number(lat, "initial_fix.lat_deg");
  flight.initial_fix.lon_deg = in.number(lon, "initial_fix.lon_deg");
  if (std::abs(flight.initial_fix.lat_deg) > 90.0) in.fail(lat, "initial_fix.lat_deg must be within [-90, 90]");
  if (std::abs(flight.initial_fix.lon_deg) > 180.0) in.fail(lon, "initial_fix.lon_deg must be within [-180, 180]");
  flight.initial_fix.alt_m = in.number(in.required(node, "initial_fix", "alt_m"), "initial_fix.alt_m");
  if (node["sigma_m"]) flight.initial_fix_sigma_m = in.positive(node["sigma_m"], "initial_fix.sigma_m");
}

// YAML double-quoted scalar, so that any name or note survives the round trip.
std::string quoted(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\x%02x", static_cast<unsigned>(static_cast<unsigned char>(c)));
      out += escape;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

std::string number_text(const fs::path& file, const char* what, double value) {
  if (!std::isfinite(value))
    throw DatasetError(file.string(), 0, 0, std::string("cannot write ") + what + ": it is not a finite number");
  return csv::exact(value);
}

template <typename Vector>
std::string list(const fs::path& file, const char* what, const Vector& values) {
  std::string out = "[";
  for (const double v : values) out += (out.size() > 1 ? ", " : "") + number_text(file, what, v);
  return out + "]";
}

YAML::Node load_yaml(const fs::path& file) {
  try {
    return YAML::LoadFile(file.string());
  } catch (const YAML::BadFile&) {
    throw DatasetError(file.string(), 0, 0, "cannot open file (does it exist and is it readable?)");
  } catch (const YAML::Exception& e) {
    throw DatasetError(file.string(), e.mark.line + 1, e.mark.column + 1, "not valid YAML: " + e.msg);
  }
}

}  // namespace

namespace detail {

FlightInfo read_flight_yaml(const fs::path& file) {
  const YamlReader in(file.string());
  // const: yaml-cpp's non-const operator[] would add every key we merely look up.
  const YAML::Node root = load_yaml(file);
  in.check_mapping(
      root, "",
      {"name", "camera", "map", "dem", "initial_fix", "initial_v_ned_mps", "ground_elevation_m", "frame_rate_hz", "notes"});
  FlightInfo flight;
  flight.name = root["name"] ? in.text(root["name"], "name") : file.parent_path().filename().string();
  flight.camera = read_camera(in, in.required(root, "", "camera"));
  if (root["map"]) flight.map = in.text(root["map"], "map");
  if (root["dem"]) flight.dem = in.text(root["dem"], "dem");
  read_initial_fix(in, in.required(root, "", "initial_fix"), flight);
  if (const YAML::Node v = root["initial_v_ned_mps"]; v && !v.IsNull()) {
    const std::vector<double> v_ned = in.numbers(v, "initial_v_ned_mps [vn, ve, vd]", 3);
    flight.initial_v_ned_mps = {v_ned[0], v_ned[1], v_ned[2]};
  }
  if (root["ground_elevation_m"])
    flight.ground_elevation_m = in.number(root["ground_elevation_m"], "ground_elevation_m");
  if (root["frame_rate_hz"]) flight.frame_rate_hz = in.positive(root["frame_rate_hz"], "frame_rate_hz");
  if (root["notes"]) flight.notes = in.text(root["notes"], "notes");
  return flight;
}

}  // namespace detail

void write_flight_yaml(const fs::path& file, const FlightInfo& flight) {
  const geo::CameraModel& c = flight.camera;
  const Eigen::Quaterniond& q = c.q_cam_to_body;
  std::string yaml = "# orthonav flight description (docs/replay_format.md)\n";
  yaml += "name: " + quoted(flight.name) + "\n";
  yaml += "camera:\n";
  yaml += "  width_px: " + std::to_string(c.width_px) + "\n";
  yaml += "  height_px: " + std::to_string(c.height_px) + "\n";
  yaml += "  fx_px: " + number_text(file, "camera.fx_px", c.fx_px) + "\n";
  yaml += "  fy_px: " + number_text(file, "camera.fy_px", c.fy_px) + "\n";
  yaml += "  cx_px: " + number_text(file, "camera.cx_px", c.cx_px) + "\n";
  yaml += "  cy_px: " + number_text(file, "camera.cy_px", c.cy_px) + "\n";
  yaml += "  distortion: " + list(file, "camera.distortion", c.distortion) + "\n";
  yaml += "  q_cam_to_body: " + list(file, "camera.q_cam_to_body", std::array{q.w(), q.x(), q.y(), q.z()}) + "\n";
  yaml += "map: " + quoted(flight.map) + "\n";
  if (!flight.dem.empty()) yaml += "dem: " + quoted(flight.dem) + "\n";
  yaml += "initial_fix:\n";
  yaml += "  lat_deg: " + number_text(file, "initial_fix.lat_deg", flight.initial_fix.lat_deg) + "\n";
  yaml += "  lon_deg: " + number_text(file, "initial_fix.lon_deg", flight.initial_fix.lon_deg) + "\n";
  yaml += "  alt_m: " + number_text(file, "initial_fix.alt_m", flight.initial_fix.alt_m) + "\n";
  yaml += "  sigma_m: " + number_text(file, "initial_fix.sigma_m", flight.initial_fix_sigma_m) + "\n";
  yaml += "initial_v_ned_mps: " + list(file, "initial_v_ned_mps", flight.initial_v_ned_mps) + "\n";
  yaml += "ground_elevation_m: " + number_text(file, "ground_elevation_m", flight.ground_elevation_m) + "\n";
  yaml += "frame_rate_hz: " + number_text(file, "frame_rate_hz", flight.frame_rate_hz) + "\n";
  yaml += "notes: " + quoted(flight.notes) + "\n";

  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw DatasetError(file.string(), 0, 0, "cannot write file (does its folder exist and is it writable?)");
  out << yaml;
  if (!out.flush()) throw DatasetError(file.string(), 0, 0, "writing failed (disk full?)");
}

}  // namespace orthonav::dataset

#include "tilefetch/tile_source.hpp"

#include <yaml-cpp/yaml.h>

namespace orthonav::tilefetch {

namespace {

void replace_all(std::string& s, const std::string& from, const std::string& to) {
  for (size_t pos = s.find(from); pos != std::string::npos; pos = s.find(from, pos + to.size())) s.replace(pos, from.size(), to);
}

YAML::Node load(const std::string& path) {
  try {
    return YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    throw FetchError("tile source profiles '" + path + "': " + e.what());
  }
}

}  // namespace

std::vector<std::string> profile_names(const std::string& profiles_path) {
  std::vector<std::string> out;
  for (const auto& kv : load(profiles_path)) out.push_back(kv.first.as<std::string>());
  return out;
}

TileSource resolve_source(const std::string& spec, const std::string& profiles_path) {
  TileSource s;
  if (spec.find("{z}") != std::string::npos || spec.find("{q}") != std::string::npos) {
    s.name = "custom";
    s.url_template = spec;
    s.needs_key = spec.find("{key}") != std::string::npos;
    if (spec.find("{s}") != std::string::npos) s.subdomains = {"a", "b", "c"};
    s.attribution = spec;
    return s;
  }
  const YAML::Node all = load(profiles_path);
  const YAML::Node p = all[spec];
  if (!p) {
    std::string names;
    for (const auto& n : profile_names(profiles_path)) names += (names.empty() ? "" : ", ") + n;
    throw FetchError("unknown tile source '" + spec + "': give a URL template with {z}/{x}/{y} or {q}, or one of: " + names +
                     " (" + profiles_path + ")");
  }
  try {
    s.name = spec;
    s.url_template = p["url"].as<std::string>();
    if (p["subdomains"]) s.subdomains = p["subdomains"].as<std::vector<std::string>>();
    if (p["headers"]) s.headers = p["headers"].as<std::map<std::string, std::string>>();
    s.needs_key = p["needs_key"].as<bool>(s.url_template.find("{key}") != std::string::npos);
    s.attribution = p["attribution"].as<std::string>("");
    s.capture_date_header = p["capture_date_header"].as<std::string>("");
    s.max_zoom = p["max_zoom"].as<int>(19);
    s.requests_per_s = p["requests_per_s"].as<double>(8.0);
    s.max_connections = p["max_connections"].as<int>(4);
    if (const YAML::Node q = p["session"]) {
      s.has_session = true;
      s.session.url = q["url"].as<std::string>();
      s.session.method = q["method"].as<std::string>("POST");
      s.session.body = q["body"].as<std::string>("");
      s.session.content_type = q["content_type"].as<std::string>("application/json");
      s.session.token_field = q["token_field"].as<std::string>("session");
    }
  } catch (const YAML::Exception& e) {
    throw FetchError("tile source profile '" + spec + "' in " + profiles_path + ": " + e.what());
  }
  if (!(s.requests_per_s > 0) || s.max_connections < 1)
    throw FetchError("tile source profile '" + spec + "': requests_per_s and max_connections must be positive");
  return s;
}

std::string expand(const std::string& tmpl, const TileSource& src, const geo::TileXY& t, const std::string& key,
                   const std::string& session) {
  std::string u = tmpl;
  replace_all(u, "{z}", std::to_string(t.zoom));
  replace_all(u, "{x}", std::to_string(t.x));
  replace_all(u, "{y}", std::to_string(t.y));
  replace_all(u, "{q}", geo::quadkey(t));
  if (!src.subdomains.empty())
    replace_all(u, "{s}", src.subdomains[static_cast<size_t>(t.x + t.y) % src.subdomains.size()]);
  replace_all(u, "{key}", key);
  replace_all(u, "{session}", session);
  return u;
}

}  // namespace orthonav::tilefetch

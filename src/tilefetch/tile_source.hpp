// Where imagery tiles come from: a URL template ({z} {x} {y}, {q} quadkey, {s} subdomain, {key},
// {session}) and how a service wants to be asked (key in a header or the query, a session made by
// a POST first, its rate and connection limits, its attribution). Profiles are configuration
// (data/tile_sources.yaml), not code.
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "geo/web_mercator.hpp"

namespace orthonav::tilefetch {

class FetchError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SessionRequest {
  std::string url;  // may contain {key}
  std::string method = "POST";
  std::string body;  // may contain {key}
  std::string content_type = "application/json";
  std::string token_field = "session";  // JSON field of the reply that holds the token
};

struct TileSource {
  std::string name;
  std::string url_template;
  std::vector<std::string> subdomains;
  std::map<std::string, std::string> headers;  // values may contain {key} / {session}
  bool needs_key = false;
  bool has_session = false;
  SessionRequest session;
  std::string attribution;
  std::string capture_date_header;  // response header with the imagery date, where a service sends one
  int max_zoom = 19;
  double requests_per_s = 8.0;
  int max_connections = 4;
};

// A profile by name from a YAML file, or an ad-hoc source when `spec` contains "{z}" or "{q}".
// Throws FetchError listing the known profiles when the name is unknown.
TileSource resolve_source(const std::string& spec, const std::string& profiles_path);
std::vector<std::string> profile_names(const std::string& profiles_path);

// The URL of one tile; {s} rotates through the subdomains by tile.
std::string expand(const std::string& tmpl, const TileSource& src, const geo::TileXY& t, const std::string& key,
                   const std::string& session);

}  // namespace orthonav::tilefetch

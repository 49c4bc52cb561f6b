#include "api/api.hpp"

#include <cmath>
#include <set>
#include <sstream>

namespace orthonav::api {

namespace {

ApiResponse error(int status, const std::string& message) {
  return {status, "application/json", nlohmann::json{{"error", message}}.dump()};
}

ApiResponse json_response(int status, const nlohmann::json& j) { return {status, "application/json", j.dump()}; }

// A strict JSON object: every field known, numbers finite, required fields present.
ApiResponse parse_hint(const std::string& body, HintRequest& out) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(body);
  } catch (const nlohmann::json::exception& e) {  // syntax, or a number out of double's range
    return error(400, std::string("body is not valid JSON: ") + e.what());
  }
  if (!j.is_object()) return error(400, "body must be a JSON object {\"lat_deg\": .., \"lon_deg\": .., \"sigma_m\": ..}");
  static const std::set<std::string> known{"lat_deg", "lon_deg", "sigma_m"};
  for (const auto& [k, v] : j.items())
    if (!known.count(k)) return error(400, "unknown field '" + k + "' (fields: lat_deg, lon_deg, sigma_m)");
  auto number = [&](const char* name, double& dst, bool required) -> std::string {
    if (!j.contains(name)) return required ? std::string("missing field '") + name + "'" : "";
    if (!j[name].is_number()) return std::string("field '") + name + "' must be a number";
    dst = j[name].get<double>();
    if (!std::isfinite(dst)) return std::string("field '") + name + "' must be finite";
    return "";
  };
  for (const auto& why : {number("lat_deg", out.lat_deg, true), number("lon_deg", out.lon_deg, true),
                          number("sigma_m", out.sigma_m, false)})
    if (!why.empty()) return error(400, why);
  if (std::abs(out.lat_deg) > 90.0 || std::abs(out.lon_deg) > 180.0) return error(400, "lat_deg/lon_deg out of range");
  if (std::abs(out.lat_deg) < 1e-9 && std::abs(out.lon_deg) < 1e-9) return error(400, "0, 0 is not a position");
  if (!(out.sigma_m >= 5.0 && out.sigma_m <= 5000.0)) return error(400, "sigma_m must be within 5..5000");
  return {};
}

ApiResponse parse_localize(const std::string& body, LocalizeRequest& out) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(body);
  } catch (const nlohmann::json::exception& e) {
    return error(400, std::string("body is not valid JSON: ") + e.what());
  }
  if (!j.is_object()) return error(400, "body must be a JSON object {\"u_px\": .., \"v_px\": .., \"camera\": \"nav\"|\"ai\", \"gimbal\": {..}, \"t_unix_s\": ..}");
  static const std::set<std::string> known{"u_px", "v_px", "camera", "gimbal", "t_unix_s"};
  for (const auto& [k, v] : j.items())
    if (!known.count(k)) return error(400, "unknown field '" + k + "' (fields: u_px, v_px, camera, gimbal, t_unix_s)");
  auto number = [](const nlohmann::json& o, const char* name, double& dst, bool required) -> std::string {
    if (!o.contains(name)) return required ? std::string("missing field '") + name + "'" : "";
    if (!o[name].is_number()) return std::string("field '") + name + "' must be a number";
    dst = o[name].get<double>();
    return std::isfinite(dst) ? "" : std::string("field '") + name + "' must be finite";
  };
  for (const auto& why : {number(j, "u_px", out.u_px, true), number(j, "v_px", out.v_px, true)})
    if (!why.empty()) return error(400, why);
  if (j.contains("t_unix_s")) {
    double t = 0.0;
    if (const auto why = number(j, "t_unix_s", t, true); !why.empty()) return error(400, why);
    if (t < 1e9) return error(400, "field 't_unix_s' must be Unix time in seconds (the detection frame's exposure)");
    out.t_unix_s = t;
  }
  if (j.contains("camera")) {
    if (!j["camera"].is_string() || (j["camera"] != "nav" && j["camera"] != "ai"))
      return error(400, "field 'camera' must be \"nav\" or \"ai\"");
    out.camera = j["camera"].get<std::string>();
  }
  if (j.contains("gimbal")) {
    const auto& g = j["gimbal"];
    if (!g.is_object()) return error(400, "field 'gimbal' must be an object {pan_deg, tilt_deg, zoom}");
    static const std::set<std::string> gk{"pan_deg", "tilt_deg", "zoom"};
    for (const auto& [k, v] : g.items())
      if (!gk.count(k)) return error(400, "unknown gimbal field '" + k + "' (pan_deg, tilt_deg, zoom)");
    for (const auto& why : {number(g, "pan_deg", out.pan_deg, false), number(g, "tilt_deg", out.tilt_deg, false),
                            number(g, "zoom", out.zoom, false)})
      if (!why.empty()) return error(400, why);
    if (std::abs(out.pan_deg) > 360.0 || out.tilt_deg < -90.0 || out.tilt_deg > 90.0 || !(out.zoom >= 1.0 && out.zoom <= 100.0))
      return error(400, "gimbal out of range (|pan_deg| <= 360, tilt_deg -90..90, zoom 1..100)");
    if (out.camera != "ai") return error(400, "a gimbal belongs to camera \"ai\"");
  }
  return {};
}

void flatten(const nlohmann::json& j, const std::string& name, std::ostringstream& out) {
  if (j.is_object()) {
    for (const auto& [k, v] : j.items()) {
      std::string part;
      for (char c : k) part += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
      flatten(v, name + "_" + part, out);
    }
  } else if (j.is_boolean()) {
    out << name << " " << (j.get<bool>() ? 1 : 0) << "\n";
  } else if (j.is_number()) {
    const double v = j.get<double>();
    if (std::isfinite(v)) out << name << " " << v << "\n";
  }
}

}  // namespace

bool is_loopback(const std::string& a) { return a == "127.0.0.1" || a == "::1" || a == "localhost"; }

std::string prometheus_text(const nlohmann::json& status) {
  std::ostringstream out;
  out.precision(10);
  if (status.contains("lifecycle") && status["lifecycle"].contains("state") && status["lifecycle"]["state"].is_string()) {
    const std::string st = status["lifecycle"]["state"].get<std::string>();
    out << "# TYPE orthonav_lifecycle_state gauge\n";
    for (const char* s : {"BOOT", "WAIT_FC", "INIT", "RUNNING", "DEGRADED", "FAILSAFE"})
      out << "orthonav_lifecycle_state{state=\"" << s << "\"} " << (st == s ? 1 : 0) << "\n";
  }
  flatten(status, "orthonav", out);
  return out.str();
}

const nlohmann::json& openapi_document() {
  static const nlohmann::json doc = nlohmann::json::parse(R"json({
  "openapi": "3.0.3",
  "info": {"title": "orthonav local API", "version": "1"},
  "components": {"securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}}},
  "security": [{"bearer": []}],
  "paths": {
    "/status": {"get": {"summary": "the service's status: lifecycle, estimator, camera, map, autopilot link",
                        "responses": {"200": {"description": "status JSON"}}}},
    "/metrics": {"get": {"summary": "the status as Prometheus gauges",
                         "responses": {"200": {"description": "text/plain; version=0.0.4"}}}},
    "/hint": {"post": {"summary": "a re-localization hint (as MAV_CMD_USER_1): search around this position",
      "requestBody": {"required": true, "content": {"application/json": {"schema": {
        "type": "object", "additionalProperties": false, "required": ["lat_deg", "lon_deg"],
        "properties": {"lat_deg": {"type": "number", "minimum": -90, "maximum": 90},
                       "lon_deg": {"type": "number", "minimum": -180, "maximum": 180},
                       "sigma_m": {"type": "number", "minimum": 5, "maximum": 5000, "default": 200}}}}}},
      "responses": {"202": {"description": "queued for the navigation thread"},
                    "400": {"description": "invalid request, with the reason"}}}},
    "/localize": {"post": {"summary": "the ground point a camera pixel sees, with its accuracy (S6)",
      "requestBody": {"required": true, "content": {"application/json": {"schema": {
        "type": "object", "additionalProperties": false, "required": ["u_px", "v_px"],
        "properties": {"u_px": {"type": "number"}, "v_px": {"type": "number"},
                       "camera": {"type": "string", "enum": ["nav", "ai"], "default": "nav"},
                       "gimbal": {"type": "object", "additionalProperties": false,
                                  "properties": {"pan_deg": {"type": "number", "default": 0},
                                                 "tilt_deg": {"type": "number", "default": 90, "description": "below the horizontal"},
                                                 "zoom": {"type": "number", "minimum": 1, "default": 1}}},
                       "t_unix_s": {"type": "number", "description": "when the pixel was seen (its frame's exposure, Unix s; within the last 1.5 s); default now"}}}}}},
      "responses": {"200": {"description": "lat_deg, lon_deg, alt_m, sigma_h_m (DRMS), cov_ne_m2, slant_range_m, terrain, t_unix_s (the time of the pose used: the request's, else now)"},
                    "400": {"description": "invalid request"},
                    "422": {"description": "cannot be located now (no estimate, above the horizon, ...)"}}}},
    "/openapi.json": {"get": {"summary": "this document", "responses": {"200": {"description": "OpenAPI 3"}}}}
  }})json");
  return doc;
}

ApiResponse handle_request(const ApiRequest& req, const ApiHandlers& h, const ApiConfig& c) {
  try {
    if (!c.token.empty()) {
      const auto it = req.headers.find("authorization");
      if (it == req.headers.end() || it->second != "Bearer " + c.token)
        return error(401, "missing or wrong bearer token (Authorization: Bearer <token>)");
    }
    if (req.body.size() > c.max_body_bytes) return error(413, "body larger than " + std::to_string(c.max_body_bytes) + " bytes");
    struct Route {
      const char* path;
      const char* method;
    };
    static const Route routes[] = {{"/status", "GET"}, {"/metrics", "GET"}, {"/hint", "POST"}, {"/localize", "POST"},
                                   {"/openapi.json", "GET"}};
    bool path_known = false;
    for (const auto& r : routes) {
      if (req.path != r.path) continue;
      path_known = true;
      if (req.method != r.method) return error(405, req.path + " takes " + r.method);
    }
    if (!path_known) return error(404, "no such endpoint: " + req.path + " (see /openapi.json)");
    if (req.path == "/status") return json_response(200, h.status ? h.status() : nlohmann::json::object());
    if (req.path == "/metrics")
      return {200, "text/plain; version=0.0.4", prometheus_text(h.status ? h.status() : nlohmann::json::object())};
    if (req.path == "/openapi.json") return json_response(200, openapi_document());
    if (req.path == "/localize") {
      LocalizeRequest lr;
      if (ApiResponse bad = parse_localize(req.body, lr); bad.status != 200) return bad;
      if (!h.localize) return error(503, "object localization is not available");
      try {
        return json_response(200, h.localize(lr));
      } catch (const std::invalid_argument& e) {
        return error(422, e.what());
      }
    }
    // POST /hint
    HintRequest hint;
    if (ApiResponse bad = parse_hint(req.body, hint); bad.status != 200) return bad;
    if (!h.hint || !h.hint(hint)) return error(503, "the service cannot take a hint now");
    return json_response(202, {{"queued", true}, {"lat_deg", hint.lat_deg}, {"lon_deg", hint.lon_deg}, {"sigma_m", hint.sigma_m}});
  } catch (const std::exception& e) {
    return error(500, std::string("internal error: ") + e.what());
  }
}

}  // namespace orthonav::api

// The local HTTP API (S5) for the onboard AI computer and the ground crew's tools: GET /status,
// GET /metrics (Prometheus text), POST /hint (the same path as MAV_CMD_USER_1), POST /localize
// (where is the object at this pixel, S6), GET /openapi.json.
// handle_request is the whole API as a pure function of the request (validated strictly, every
// bad request a 4xx with a message); HttpApi serves it with cpp-httplib.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

namespace orthonav::api {

struct ApiConfig {
  std::string bind = "127.0.0.1";  // another address needs a token
  int port = 8000;                 // 0: any free port
  std::string token;               // set: every request needs "Authorization: Bearer <token>"
  size_t max_body_bytes = 16 * 1024;
};

struct HintRequest {
  double lat_deg = 0.0, lon_deg = 0.0, sigma_m = 200.0;
};

// POST /localize: a pixel of the nav camera, or of the AI camera with its gimbal (S6).
struct LocalizeRequest {
  double u_px = 0.0, v_px = 0.0;
  std::string camera = "nav";  // "nav" or "ai"
  double pan_deg = 0.0, tilt_deg = 90.0, zoom = 1.0;  // the AI camera's gimbal
  // When the pixel was seen (the detection's frame exposure, Unix seconds); absent: now. A detector
  // answers a few hundred ms after its frame, and the aircraft has moved and turned since.
  std::optional<double> t_unix_s;
};

struct ApiHandlers {
  std::function<nlohmann::json()> status;
  // True when the hint was queued for the navigation thread.
  std::function<bool(const HintRequest&)> hint;
  // The ground point as JSON; throws std::invalid_argument (-> 422) when the request cannot be
  // located (no estimate, ray above the horizon, no AI camera configured), with the reason.
  std::function<nlohmann::json(const LocalizeRequest&)> localize;
};

struct ApiRequest {
  std::string method, path, body;
  std::map<std::string, std::string> headers;  // names lower-case
};
struct ApiResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
};

// Never throws: a handler that throws is a 500 with its message.
ApiResponse handle_request(const ApiRequest& request, const ApiHandlers& handlers, const ApiConfig& config);

// Every finite number in a JSON document as a Prometheus gauge named by its path
// (orthonav_fc_gps_input_sent ...), booleans as 0/1, and the lifecycle state one-hot.
std::string prometheus_text(const nlohmann::json& status);
const nlohmann::json& openapi_document();

// True for 127.0.0.1, ::1 and localhost.
bool is_loopback(const std::string& address);

class HttpApi {
 public:
  // Throws std::invalid_argument for a non-local address without a token, std::runtime_error when
  // the address cannot be bound (the message names it).
  HttpApi(ApiConfig config, ApiHandlers handlers);
  ~HttpApi();
  HttpApi(const HttpApi&) = delete;
  HttpApi& operator=(const HttpApi&) = delete;
  int port() const { return port_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int port_ = 0;
};

}  // namespace orthonav::api

// libFuzzer target for the HTTP API's request handler (S5): method, path, headers and body all come
// from the input; the handler must never crash and always answer valid JSON or Prometheus text.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "api/api.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace orthonav::api;
  const std::string in(reinterpret_cast<const char*>(data), size);
  // Layout: method '\n' path '\n' authorization '\n' body.
  const size_t a = in.find('\n'), b = a == std::string::npos ? a : in.find('\n', a + 1),
               c = b == std::string::npos ? b : in.find('\n', b + 1);
  ApiRequest req;
  if (c == std::string::npos) {
    req.method = "POST";
    req.path = "/hint";
    req.body = in;
  } else {
    req.method = in.substr(0, a);
    req.path = in.substr(a + 1, b - a - 1);
    req.headers["authorization"] = in.substr(b + 1, c - b - 1);
    req.body = in.substr(c + 1);
  }
  ApiHandlers h;
  h.status = [] { return nlohmann::json{{"lifecycle", {{"state", "RUNNING"}}}, {"x", 1.5}}; };
  h.hint = [](const HintRequest& r) { return r.sigma_m > 0; };
  h.localize = [](const LocalizeRequest& r) -> nlohmann::json {
    if (r.u_px < 0) throw std::invalid_argument("outside");
    return {{"lat_deg", r.u_px}, {"zoom", r.zoom}};
  };
  ApiConfig cfg;
  cfg.token = size % 2 ? "tok" : "";
  const ApiResponse r = handle_request(req, h, cfg);
  if (r.status < 200 || r.status >= 600) __builtin_trap();
  if (r.content_type == "application/json") (void)nlohmann::json::parse(r.body);  // throws (crash) if invalid
  return 0;
}

// The local HTTP API (S5): every endpoint through the pure request handler, strict validation with a
// 4xx and a message for every bad request, the bearer token, the body limit, the real server on
// loopback, and `orthonav run` answering /status and taking a /hint.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <random>
#include <thread>

#include "api/api.hpp"

// Last: <resolv.h>'s `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

using namespace orthonav::api;

namespace {

struct Fixture {
  ApiConfig config;
  ApiHandlers handlers;
  std::vector<HintRequest> hints;
  Fixture() {
    handlers.status = [] {
      return nlohmann::json{{"lifecycle", {{"state", "RUNNING"}, {"reason", "navigating"}}},
                            {"estimator", {{"gps_conf", 1.0}, {"initialised", true}, {"name", "eskf"}}},
                            {"fc", {{"gps_input", {{"sent", 1234}, {"rate_hz", 10.0}}}}}};
    };
    handlers.hint = [this](const HintRequest& h) {
      hints.push_back(h);
      return true;
    };
    handlers.localize = [this](const LocalizeRequest& r) -> nlohmann::json {
      localizes.push_back(r);
      if (r.u_px < 0) throw std::invalid_argument("pixel outside the image");
      return {{"lat_deg", 46.8}, {"lon_deg", 10.2}, {"sigma_h_m", 7.5}};
    };
  }
  std::vector<LocalizeRequest> localizes;
  ApiResponse call(const std::string& method, const std::string& path, const std::string& body = "",
                   std::map<std::string, std::string> headers = {}) {
    return handle_request({method, path, body, std::move(headers)}, handlers, config);
  }
};

nlohmann::json body_of(const ApiResponse& r) { return nlohmann::json::parse(r.body); }

}  // namespace

TEST(Api, EveryEndpointAnswers) {
  Fixture f;
  auto r = f.call("GET", "/status");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(body_of(r)["lifecycle"]["state"], "RUNNING");
  r = f.call("GET", "/metrics");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.content_type.rfind("text/plain", 0), 0u);
  EXPECT_NE(r.body.find("orthonav_lifecycle_state{state=\"RUNNING\"} 1\n"), std::string::npos) << r.body;
  EXPECT_NE(r.body.find("orthonav_lifecycle_state{state=\"FAILSAFE\"} 0\n"), std::string::npos);
  EXPECT_NE(r.body.find("orthonav_fc_gps_input_sent 1234\n"), std::string::npos);
  EXPECT_NE(r.body.find("orthonav_estimator_initialised 1\n"), std::string::npos);
  EXPECT_EQ(r.body.find("eskf"), std::string::npos) << "strings are not metrics";
  r = f.call("GET", "/openapi.json");
  EXPECT_EQ(r.status, 200);
  const auto doc = body_of(r);
  EXPECT_EQ(doc["openapi"], "3.0.3");
  for (const char* p : {"/status", "/metrics", "/hint", "/openapi.json"}) EXPECT_TRUE(doc["paths"].contains(p)) << p;
  r = f.call("POST", "/hint", R"({"lat_deg": 46.79, "lon_deg": 10.24, "sigma_m": 150})");
  EXPECT_EQ(r.status, 202) << r.body;
  ASSERT_EQ(f.hints.size(), 1u);
  EXPECT_DOUBLE_EQ(f.hints[0].lat_deg, 46.79);
  EXPECT_DOUBLE_EQ(f.hints[0].sigma_m, 150.0);
  r = f.call("POST", "/hint", R"({"lat_deg": 46.79, "lon_deg": 10.24})");
  EXPECT_EQ(r.status, 202);
  EXPECT_DOUBLE_EQ(f.hints[1].sigma_m, 200.0) << "the MAVLink hint's default";
}

TEST(Api, EveryBadRequestIsA4xxWithAMessage) {
  Fixture f;
  const std::pair<std::string, int> bodies[] = {
      {"", 400},
      {"not json", 400},
      {"[46.7, 10.2]", 400},
      {R"({"lat_deg": 46.7})", 400},
      {R"({"lat_deg": "46.7", "lon_deg": 10.2})", 400},
      {R"({"lat_deg": 46.7, "lon_deg": 10.2, "alt": 5})", 400},
      {R"({"lat_deg": 95, "lon_deg": 10.2})", 400},
      {R"({"lat_deg": 0, "lon_deg": 0})", 400},
      {R"({"lat_deg": 46.7, "lon_deg": 10.2, "sigma_m": 1})", 400},
      {R"({"lat_deg": 46.7, "lon_deg": 10.2, "sigma_m": 1e400})", 400},
      {R"({"lat_deg": 46.7, "lon_deg": 10.2)", 400},
  };
  for (const auto& [b, code] : bodies) {
    const auto r = f.call("POST", "/hint", b);
    EXPECT_EQ(r.status, code) << b;
    ASSERT_NO_THROW(body_of(r)) << b;
    EXPECT_FALSE(body_of(r)["error"].get<std::string>().empty()) << b;
  }
  EXPECT_TRUE(f.hints.empty()) << "no bad hint reached the navigation";
  EXPECT_EQ(f.call("GET", "/hint").status, 405);
  EXPECT_EQ(f.call("POST", "/status").status, 405);
  EXPECT_EQ(f.call("GET", "/nowhere").status, 404);
  EXPECT_EQ(f.call("GET", "/../etc/passwd").status, 404);
  EXPECT_EQ(f.call("POST", "/hint", std::string(20000, ' ')).status, 413);
  f.handlers.status = []() -> nlohmann::json { throw std::runtime_error("boom"); };
  const auto r = f.call("GET", "/status");
  EXPECT_EQ(r.status, 500);
  EXPECT_NE(body_of(r)["error"].get<std::string>().find("boom"), std::string::npos);
}

TEST(Api, TokenIsRequiredWhenConfigured) {
  Fixture f;
  f.config.token = "s3cret";
  EXPECT_EQ(f.call("GET", "/status").status, 401);
  EXPECT_EQ(f.call("GET", "/status", "", {{"authorization", "Bearer wrong"}}).status, 401);
  EXPECT_EQ(f.call("GET", "/status", "", {{"authorization", "Bearer s3cret"}}).status, 200);
  EXPECT_EQ(f.call("POST", "/hint", R"({"lat_deg": 46.7, "lon_deg": 10.2})").status, 401);
  EXPECT_TRUE(f.hints.empty());
}

TEST(Api, RandomInputNeverCrashesTheHandler) {
  // A few thousand random and mutated requests (the libFuzzer target does this at scale in CI).
  Fixture f;
  std::mt19937 rng(7);
  const std::string seeds[] = {R"({"lat_deg": 46.79, "lon_deg": 10.24, "sigma_m": 150})", "{}", "[]", "null", "\"x\""};
  const std::string paths[] = {"/hint", "/status", "/metrics", "/openapi.json", "/x"};
  for (int i = 0; i < 4000; ++i) {
    std::string b = seeds[i % 5];
    const int edits = static_cast<int>(rng() % 6);
    for (int k = 0; k < edits && !b.empty(); ++k) b[rng() % b.size()] = static_cast<char>(rng() % 256);
    const auto r = f.call(i % 3 ? "POST" : "GET", paths[rng() % 5], b);
    EXPECT_GE(r.status, 200);
    EXPECT_LT(r.status, 600);
    if (r.content_type == "application/json") {
      EXPECT_NO_THROW(nlohmann::json::parse(r.body)) << r.body.substr(0, 80);
    }
  }
}

TEST(HttpApi, ServesOnLoopbackAndRefusesAnOpenAddressWithoutAToken) {
  Fixture f;
  ApiConfig c;
  c.port = 0;
  HttpApi api(c, f.handlers);
  httplib::Client cli("127.0.0.1", api.port());
  auto r = cli.Get("/status");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(nlohmann::json::parse(r->body)["lifecycle"]["state"], "RUNNING");
  r = cli.Post("/hint", R"({"lat_deg": 46.79, "lon_deg": 10.24})", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 202);
  r = cli.Post("/hint", R"({"lat_deg": "x"})", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400);
  r = cli.Get("/missing");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 404);
  EXPECT_NO_THROW(nlohmann::json::parse(r->body));
  r = cli.Post("/hint", std::string(100000, '{'), "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 413);
  EXPECT_EQ(f.hints.size(), 1u);

  ApiConfig open;
  open.bind = "0.0.0.0";
  open.port = 0;
  EXPECT_THROW(HttpApi(open, f.handlers), std::invalid_argument);
  open.token = "t0k";
  HttpApi guarded(open, f.handlers);
  httplib::Client cli2("127.0.0.1", guarded.port());
  r = cli2.Get("/status");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 401);
  r = cli2.Get("/status", {{"Authorization", "Bearer t0k"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
}

TEST(HttpApi, OrthonavRunAnswersStatusAndTakesAHint) {
  const int port = 18000 + ::getpid() % 1000;
  const pid_t pid = fork();
  if (pid == 0) {
    const std::string fc = "udp://127.0.0.1:" + std::to_string(port + 1000);
    const std::string api_port = std::to_string(port);
    execl(ORTHONAV_CLI, ORTHONAV_CLI, "run", "--fc", fc.c_str(), "--api-port", api_port.c_str(), "--duration-s", "3",
          "--status-every-s", "0", static_cast<char*>(nullptr));
    _exit(127);
  }
  httplib::Client cli("127.0.0.1", port);
  auto r = cli.Get("/status");
  for (int i = 0; i < 40 && !r; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    r = cli.Get("/status");
  }
  ASSERT_TRUE(r) << "no API on port " << port;
  EXPECT_EQ(r->status, 200);
  const auto st = nlohmann::json::parse(r->body);
  EXPECT_TRUE(st["lifecycle"]["state"] == "WAIT_FC" || st["lifecycle"]["state"] == "BOOT") << st["lifecycle"].dump();
  EXPECT_NE(st["api"].get<std::string>().find("listening on 127.0.0.1:" + std::to_string(port)), std::string::npos);
  r = cli.Post("/hint", R"({"lat_deg": 46.79, "lon_deg": 10.24, "sigma_m": 300})", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 202);
  r = cli.Get("/metrics");
  ASSERT_TRUE(r);
  EXPECT_NE(r->body.find("orthonav_lifecycle_state{state=\"WAIT_FC\"} 1"), std::string::npos) << r->body.substr(0, 500);
  // No estimate yet: the service says so instead of guessing.
  r = cli.Post("/localize", R"({"u_px": 480, "v_px": 360})", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 422);
  EXPECT_NE(r->body.find("no valid position estimate"), std::string::npos) << r->body;
  r = cli.Post("/localize", R"({"u_px": 480, "v_px": 360, "camera": "ai"})", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 422);
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
}

TEST(Api, LocalizeValidatesItsRequestAndPassesTheReasonItCannotLocate) {
  Fixture f;
  auto r = f.call("POST", "/localize", R"({"u_px": 640, "v_px": 360})");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_DOUBLE_EQ(body_of(r)["sigma_h_m"].get<double>(), 7.5);
  ASSERT_EQ(f.localizes.size(), 1u);
  EXPECT_EQ(f.localizes[0].camera, "nav");
  r = f.call("POST", "/localize", R"({"u_px": 10, "v_px": 20, "camera": "ai", "gimbal": {"pan_deg": 45, "tilt_deg": 30, "zoom": 4}})");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(f.localizes[1].camera, "ai");
  EXPECT_DOUBLE_EQ(f.localizes[1].pan_deg, 45.0);
  EXPECT_DOUBLE_EQ(f.localizes[1].tilt_deg, 30.0);
  EXPECT_DOUBLE_EQ(f.localizes[1].zoom, 4.0);
  EXPECT_FALSE(f.localizes[1].t_unix_s.has_value());  // no time given: now
  r = f.call("POST", "/localize", R"({"u_px": 10, "v_px": 20, "t_unix_s": 1798200000.25})");
  ASSERT_EQ(r.status, 200) << r.body;
  ASSERT_TRUE(f.localizes[2].t_unix_s.has_value());
  EXPECT_DOUBLE_EQ(*f.localizes[2].t_unix_s, 1798200000.25);
  for (const char* bad : {R"({"u_px": 640})", R"({"u_px": 1, "v_px": 1, "t_unix_s": "now"})",
                          R"({"u_px": 1, "v_px": 1, "t_unix_s": 12.5})", R"({"u_px": "640", "v_px": 1})", R"({"u_px": 1, "v_px": 1, "camera": "ir"})",
                          R"({"u_px": 1, "v_px": 1, "gimbal": {"tilt_deg": 30}})",
                          R"({"u_px": 1, "v_px": 1, "camera": "ai", "gimbal": {"tilt_deg": 300}})",
                          R"({"u_px": 1, "v_px": 1, "camera": "ai", "gimbal": {"roll_deg": 3}})",
                          R"({"u_px": 1, "v_px": 1, "camera": "ai", "gimbal": {"zoom": 0.5}})", R"({"u_px": 1, "v_px": 1, "x": 0})"}) {
    r = f.call("POST", "/localize", bad);
    EXPECT_EQ(r.status, 400) << bad;
    EXPECT_FALSE(body_of(r)["error"].get<std::string>().empty());
  }
  EXPECT_EQ(f.localizes.size(), 3u) << "no bad request reached the localizer";
  r = f.call("POST", "/localize", R"({"u_px": -5, "v_px": 1})");
  EXPECT_EQ(r.status, 422);
  EXPECT_EQ(body_of(r)["error"], "pixel outside the image");
  EXPECT_EQ(f.call("GET", "/localize").status, 405);
  EXPECT_TRUE(body_of(f.call("GET", "/openapi.json"))["paths"].contains("/localize"));
}

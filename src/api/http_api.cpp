// cpp-httplib adapter for handle_request: one listening thread, a small pool, a body limit.
#include <stdexcept>
#include <chrono>
#include <thread>

#include "api/api.hpp"

// Last: <resolv.h>'s `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace orthonav::api {

struct HttpApi::Impl {
  httplib::Server server;
  std::thread thread;
};

HttpApi::HttpApi(ApiConfig config, ApiHandlers handlers) : impl_(std::make_unique<Impl>()) {
  if (!is_loopback(config.bind) && config.token.empty())
    throw std::invalid_argument("HTTP API on " + config.bind + " (not loopback) needs a bearer token: give --api-token");
  auto& srv = impl_->server;
  srv.set_payload_max_length(config.max_body_bytes);
  srv.set_read_timeout(5, 0);
  srv.set_write_timeout(5, 0);
  auto serve = [config, handlers](const httplib::Request& req, httplib::Response& res) {
    ApiRequest r;
    r.method = req.method;
    r.path = req.path;
    r.body = req.body;
    for (const auto& [k, v] : req.headers) {
      std::string key = k;
      for (char& ch : key) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      r.headers[key] = v;
    }
    const ApiResponse out = handle_request(r, handlers, config);
    res.status = out.status;
    res.set_content(out.body, out.content_type.c_str());
  };
  for (const char* path : {"/status", "/metrics", "/hint", "/localize", "/openapi.json", R"(/.*)"}) {
    srv.Get(path, serve);
    srv.Post(path, serve);
    srv.Put(path, serve);
    srv.Delete(path, serve);
  }
  port_ = config.port == 0 ? srv.bind_to_any_port(config.bind) : (srv.bind_to_port(config.bind, config.port) ? config.port : -1);
  if (port_ <= 0)
    throw std::runtime_error("HTTP API: cannot listen on " + config.bind + ":" + std::to_string(config.port) +
                             " (in use? give --api-port, or --api-port -1 for none)");
  impl_->thread = std::thread([this] { impl_->server.listen_after_bind(); });
  // httplib's stop() does nothing before the listen loop runs: a server destroyed at once would
  // then never be stopped. Construction returns once it is serving.
  for (int i = 0; i < 2000 && !srv.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

HttpApi::~HttpApi() {
  impl_->server.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

}  // namespace orthonav::api

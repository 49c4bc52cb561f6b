// orthonav: visual GPS replacement for fixed-wing UAVs. Entry point: parses the subcommand and
// turns every error that reaches it into a clear message and a non-zero exit code.
#include <spdlog/spdlog.h>

#include <exception>
#include <iostream>

#include "commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"orthonav " ORTHONAV_VERSION " - GPS-denied navigation from a nadir camera and satellite imagery"};
  app.require_subcommand(1);
  bool verbose = false;
  app.add_flag("-v,--verbose", verbose, "debug logging");

  orthonav::app::Action action;
  orthonav::app::add_demo(app, action);
  orthonav::app::add_simulate(app, action);
  orthonav::app::add_replay(app, action);
  orthonav::app::add_score(app, action);
  orthonav::app::add_vo(app, action);
  orthonav::app::add_match(app, action);
  orthonav::app::add_run(app, action);
  orthonav::app::add_doctor(app, action);
  orthonav::app::add_mavlink(app, action);
  orthonav::app::add_autopilot_sim(app, action);
  orthonav::app::add_camera(app, action);
  orthonav::app::add_maps(app, action);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  spdlog::set_level(verbose ? spdlog::level::debug : spdlog::level::info);
  spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  try {
    return action ? action() : 2;
  } catch (const std::exception& e) {
    std::cerr << "orthonav: error: " << e.what() << "\n";
    return 1;
  }
}

// The orthonav command line: one executable, one subcommand per job. Each command validates its
// options, runs, prints a short result and returns a process exit code.
#pragma once

#include <CLI/CLI.hpp>

#include <filesystem>
#include <functional>

namespace orthonav::app {

using Action = std::function<int()>;

// Each registers its subcommand on `app` and sets `action` to run when it is selected.
void add_demo(CLI::App& app, Action& action);
void add_simulate(CLI::App& app, Action& action);
void add_replay(CLI::App& app, Action& action);
void add_score(CLI::App& app, Action& action);
void add_vo(CLI::App& app, Action& action);
void add_match(CLI::App& app, Action& action);  // cmd_match.cpp
void add_run(CLI::App& app, Action& action);      // cmd_link.cpp
void add_doctor(CLI::App& app, Action& action);   // cmd_link.cpp
void add_mavlink(CLI::App& app, Action& action);  // cmd_link.cpp
void add_autopilot_sim(CLI::App& app, Action& action);  // cmd_autopilot_sim.cpp
void add_camera(CLI::App& app, Action& action);         // cmd_autopilot_sim.cpp
void add_maps(CLI::App& app, Action& action);           // cmd_maps.cpp

// The bundled data (tile source profiles, the demo's imagery and route, cameras).
std::filesystem::path data_dir();

// "60:75" -> {60, 75}; throws CLI::ValidationError naming `option` and the offending text.
std::pair<double, double> parse_span(const std::string& text, const std::string& option = "--blank");

}  // namespace orthonav::app

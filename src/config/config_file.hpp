// One YAML file for everything a subcommand takes on its command line (`orthonav run --config
// orthonav.yaml`): each top-level key is a long option name, the command line wins over the file,
// and every mistake is reported as FILE:LINE:COLUMN with what to change.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace orthonav::config {

// A mistake in the config file; what() is "FILE:LINE:COLUMN: message".
class ConfigFileError : public std::runtime_error {
 public:
  ConfigFileError(const std::string& file, int line, int column, const std::string& message);
  std::string file;
  int line = 0, column = 0;  // 1-based; 0 when the mistake has no place (unreadable file)
};

struct AppliedConfig {
  std::vector<std::string> applied;     // keys taken from the file
  std::vector<std::string> overridden;  // keys the command line gave as well (the command line won)
};

// Applies the YAML mapping in `path` to the options of `cmd` that the command line did not give:
// `key: value` sets `--key` (hyphens or underscores), a list gives a repeatable option several
// values, `true`/`false` sets a flag. Each value passes the option's own checks (ranges, choices,
// existing files). Unknown keys, nested maps, bad values, options that exclude one another and
// keys given twice are errors. `skip` names options the file may not set (e.g. "config" itself).
// Call after cmd has parsed its command line.
AppliedConfig apply_config_file(CLI::App& cmd, const std::string& path, const std::vector<std::string>& skip = {});

}  // namespace orthonav::config

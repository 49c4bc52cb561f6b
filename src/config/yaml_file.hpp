// Inside the config module: the one way its files are opened, so every file it reads reports a
// missing file, unreadable bytes and broken YAML alike (ConfigFileError, FILE:LINE:COLUMN).
#pragma once

#include <yaml-cpp/yaml.h>

#include <string>

#include "config/config_file.hpp"

namespace orthonav::config::detail {

// The error at a place in `path` (YAML marks are 0-based; the message's line and column are 1-based).
ConfigFileError error_at(const std::string& path, const YAML::Mark& mark, const std::string& message);

// The YAML document in `path`; `what` names the file in the error when it does not exist.
YAML::Node load_yaml(const std::string& path, const std::string& what);

}  // namespace orthonav::config::detail

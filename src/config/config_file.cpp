#include "config/config_file.hpp"

#include <yaml-cpp/yaml.h>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <filesystem>
#include <map>
#include <set>

#include "config/yaml_file.hpp"

namespace orthonav::config {

ConfigFileError::ConfigFileError(const std::string& f, int l, int c, const std::string& message)
    : std::runtime_error(f + (l > 0 ? ":" + std::to_string(l) + ":" + std::to_string(c) : std::string()) + ": " + message),
      file(f), line(l), column(c) {}

namespace {

std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j)
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

// The long names a config key may use, without the dashes.
std::vector<std::string> long_names(const CLI::App& cmd, const std::set<std::string>& skip) {
  std::vector<std::string> names;
  for (const CLI::Option* o : cmd.get_options()) {
    for (const auto& n : o->get_lnames())
      if (!skip.count(n)) names.push_back(n);
  }
  return names;
}

std::string suggestion(const std::string& key, const std::vector<std::string>& names) {
  std::string best;
  std::size_t best_d = 4;  // only near misses: a typo, a swapped word ending
  for (const auto& n : names) {
    const auto d = edit_distance(key, n);
    if (d < best_d) best_d = d, best = n;
  }
  return best.empty() ? std::string("see `orthonav <command> --help` for the keys") : "did you mean '" + best + "'?";
}

}  // namespace

namespace detail {

ConfigFileError error_at(const std::string& path, const YAML::Mark& m, const std::string& message) {
  return ConfigFileError(path, m.line + 1, m.column + 1, message);
}

YAML::Node load_yaml(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw ConfigFileError(path, 0, 0, "no such " + what);
  try {
    return YAML::LoadFile(path);
  } catch (const YAML::ParserException& e) {
    throw error_at(path, e.mark, "not valid YAML: " + e.msg);
  } catch (const YAML::Exception& e) {
    throw ConfigFileError(path, 0, 0, std::string("cannot read: ") + e.what());
  }
}

}  // namespace detail

AppliedConfig apply_config_file(CLI::App& cmd, const std::string& path, const std::vector<std::string>& skip_list) {
  const std::set<std::string> skip(skip_list.begin(), skip_list.end());
  auto fail = [&](const YAML::Mark& m, const std::string& msg) { return detail::error_at(path, m, msg); };
  const YAML::Node root = detail::load_yaml(path, "config file");
  AppliedConfig out;
  if (root.IsNull()) return out;  // an empty file (or only comments) sets nothing
  if (!root.IsMap()) throw fail(root.Mark(), "expected a mapping of option names to values (e.g. 'fc: tcp://127.0.0.1:5760')");

  const auto names = long_names(cmd, skip);
  std::map<std::string, YAML::Mark> seen;
  for (const auto& kv : root) {
    const YAML::Mark key_mark = kv.first.Mark();
    if (!kv.first.IsScalar()) throw fail(key_mark, "a key must be an option name");
    std::string key = kv.first.Scalar();
    std::replace(key.begin(), key.end(), '_', '-');
    if (skip.count(key)) throw fail(key_mark, "'" + key + "' cannot be set in a config file");
    CLI::Option* opt = std::find(names.begin(), names.end(), key) != names.end() ? cmd.get_option_no_throw("--" + key) : nullptr;
    if (!opt) throw fail(key_mark, "unknown key '" + kv.first.Scalar() + "': " + suggestion(key, names));
    if (auto [it, fresh] = seen.emplace(key, key_mark); !fresh)
      throw fail(key_mark, "'" + key + "' is given twice (first at line " + std::to_string(it->second.line + 1) + ")");
    if (opt->count() > 0) {  // the command line wins
      out.overridden.push_back(key);
      continue;
    }
    const YAML::Node& v = kv.second;
    std::vector<std::string> values;
    if (v.IsScalar()) {
      values.push_back(v.Scalar());
    } else if (v.IsSequence()) {
      if (opt->get_items_expected_max() == 1) throw fail(v.Mark(), "'" + key + "' takes one value, not a list");
      for (const auto& item : v) {
        if (!item.IsScalar()) throw fail(item.Mark(), "'" + key + "': a list item must be a plain value");
        values.push_back(item.Scalar());
      }
    } else if (v.IsNull()) {
      throw fail(key_mark, "'" + key + "' has no value");
    } else {
      throw fail(v.Mark(), "'" + key + "' takes a value, not a mapping");
    }
    for (const CLI::Option* other : opt->get_excludes())
      if (other->count() > 0)
        throw fail(key_mark, "'" + key + "' cannot be used together with '" + other->get_lnames().front() + "'");
    opt->clear();
    try {
      for (const auto& s : values) opt->add_result(s);
      opt->run_callback();  // the option's own checks and conversion, as on the command line
    } catch (const CLI::ParseError& e) {
      opt->clear();
      throw fail(v.Mark(), "'" + key + "': " + e.what());
    }
    out.applied.push_back(key);
  }
  return out;
}

}  // namespace orthonav::config

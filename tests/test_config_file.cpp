// The YAML config file for a subcommand's options: values land in the options as the command line
// would put them, the command line wins, and every mistake names FILE:LINE:COLUMN.
#include <gtest/gtest.h>

#include <CLI/CLI.hpp>

#include <filesystem>
#include <fstream>

#include "config/config_file.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using orthonav::config::apply_config_file;
using orthonav::config::ConfigFileError;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_config_file");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

struct Options {
  std::string fc, plan, key, passphrase;
  double sigma_m = 10.0;
  int port = 8000;
  bool accept_unsigned = false;
  std::vector<std::string> hints;
};

// A subcommand shaped like `run`: ranges, choices, a flag, a file check, exclusive options, a list.
struct Cmd {
  CLI::App app{"t"};
  CLI::App* run = nullptr;
  Options o;
  std::string estimator = "full";
  Cmd() {
    run = app.add_subcommand("run");
    run->add_option("--fc", o.fc);
    run->add_option("--init-sigma-m", o.sigma_m)->default_val(10.0)->check(CLI::Range(1.0, 5000.0));
    run->add_option("--api-port", o.port)->default_val(8000);
    run->add_option("--estimator", estimator)->check(CLI::IsMember({"full", "dr"}));
    run->add_option("--plan", o.plan)->check(CLI::ExistingFile);
    run->add_flag("--accept-unsigned", o.accept_unsigned);
    auto* k = run->add_option("--signing-key", o.key);
    run->add_option("--signing-passphrase", o.passphrase)->excludes(k);
    run->add_option("--hint", o.hints);
    run->add_option("--config");
  }
  void parse(std::vector<std::string> args) {
    args.insert(args.begin(), "run");
    std::reverse(args.begin(), args.end());
    app.parse(args);
  }
};

fs::path write(const std::string& name, const std::string& text) {
  fs::create_directories(kTempRoot);
  const fs::path p = kTempRoot / name;
  std::ofstream(p) << text;
  return p;
}

// The error for `text`, or "" when it applied cleanly.
std::string error_of(const std::string& text, std::vector<std::string> args = {}) {
  Cmd c;
  c.parse(args);
  const auto p = write("e.yaml", text);
  try {
    apply_config_file(*c.run, p.string(), {"config", "help"});
  } catch (const ConfigFileError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind(p.string(), 0), 0u) << "the message starts with the file: " << what;
    return what.substr(p.string().size());
  }
  return "";
}

}  // namespace

TEST(ConfigFile, ValuesLandInTheOptions) {
  Cmd c;
  c.parse({});
  const auto p = write("ok.yaml",
                       "# comment\nfc: tcp://127.0.0.1:5760\ninit_sigma_m: 25.5\nestimator: dr\naccept-unsigned: true\n"
                       "hint: [a, b]\n");
  const auto r = apply_config_file(*c.run, p.string(), {"config"});
  EXPECT_EQ(c.o.fc, "tcp://127.0.0.1:5760");
  EXPECT_DOUBLE_EQ(c.o.sigma_m, 25.5);
  EXPECT_EQ(c.estimator, "dr");
  EXPECT_TRUE(c.o.accept_unsigned);
  EXPECT_EQ(c.o.hints, (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(r.applied.size(), 5u);
  EXPECT_TRUE(r.overridden.empty());
  EXPECT_EQ(c.o.port, 8000) << "keys the file does not name keep their defaults";
}

TEST(ConfigFile, TheCommandLineWins) {
  Cmd c;
  c.parse({"--init-sigma-m", "3", "--accept-unsigned"});
  const auto p = write("cli.yaml", "init-sigma-m: 40\naccept-unsigned: false\napi-port: 9000\n");
  const auto r = apply_config_file(*c.run, p.string());
  EXPECT_DOUBLE_EQ(c.o.sigma_m, 3.0);
  EXPECT_TRUE(c.o.accept_unsigned);
  EXPECT_EQ(c.o.port, 9000);
  EXPECT_EQ(r.overridden, (std::vector<std::string>{"init-sigma-m", "accept-unsigned"}));
}

TEST(ConfigFile, AFlagCanBeSwitchedOff) {
  Cmd c;
  c.parse({});
  c.o.accept_unsigned = true;
  const auto p = write("flag.yaml", "accept-unsigned: false\n");
  apply_config_file(*c.run, p.string());
  EXPECT_FALSE(c.o.accept_unsigned);
}

TEST(ConfigFile, EveryMistakeNamesItsLineAndColumn) {
  EXPECT_EQ(error_of(""), "") << "an empty file sets nothing";
  EXPECT_EQ(error_of("# only a comment\n"), "");

  std::string e = error_of("fc: x\n  init-sigmaa-m: 3\n");  // bad indentation: YAML syntax
  EXPECT_EQ(e.rfind(":2:", 0), 0u) << e;
  EXPECT_NE(e.find("not valid YAML"), std::string::npos) << e;

  e = error_of("fc: x\ninit-sigmaa-m: 3\n");
  EXPECT_EQ(e, ":2:1: unknown key 'init-sigmaa-m': did you mean 'init-sigma-m'?");
  e = error_of("frobnicate: 1\n");
  EXPECT_NE(e.find(":1:1: unknown key 'frobnicate': see"), std::string::npos) << e;

  e = error_of("fc: x\ninit-sigma-m:   0.5\n");
  EXPECT_EQ(e.rfind(":2:17: 'init-sigma-m': ", 0), 0u) << e;
  EXPECT_NE(e.find("0.5"), std::string::npos) << "CLI11's own message names the value: " << e;

  e = error_of("estimator: fast\n");
  EXPECT_EQ(e.rfind(":1:12: 'estimator': ", 0), 0u) << e;
  e = error_of("api-port: eighty\n");
  EXPECT_EQ(e.rfind(":1:11: 'api-port': ", 0), 0u) << e;
  e = error_of("plan: /no/such/plan.json\n");
  EXPECT_EQ(e.rfind(":1:7: 'plan': ", 0), 0u) << e;

  EXPECT_EQ(error_of("fc:\n"), ":1:1: 'fc' has no value");
  EXPECT_EQ(error_of("fc:\n  host: x\n"), ":2:3: 'fc' takes a value, not a mapping");
  EXPECT_EQ(error_of("fc: [a, b]\n"), ":1:5: 'fc' takes one value, not a list");
  EXPECT_EQ(error_of("fc: a\napi-port: 1\nfc: b\n"), ":3:1: 'fc' is given twice (first at line 1)");
  EXPECT_EQ(error_of("api_port: 1\napi-port: 2\n"), ":2:1: 'api-port' is given twice (first at line 1)");
  EXPECT_EQ(error_of("config: other.yaml\n"), ":1:1: 'config' cannot be set in a config file");
  EXPECT_EQ(error_of("- fc\n"), ":1:1: expected a mapping of option names to values (e.g. 'fc: tcp://127.0.0.1:5760')");
  EXPECT_EQ(error_of("signing-passphrase: p\n", {"--signing-key", "00"}),
            ":1:1: 'signing-passphrase' cannot be used together with 'signing-key'");
  EXPECT_EQ(error_of("signing-key: k\nsigning-passphrase: p\n"),
            ":2:1: 'signing-passphrase' cannot be used together with 'signing-key'");
}

TEST(ConfigFile, AMissingFileIsAClearError) {
  Cmd c;
  c.parse({});
  try {
    apply_config_file(*c.run, "/no/such/orthonav.yaml");
    FAIL();
  } catch (const ConfigFileError& e) {
    EXPECT_STREQ(e.what(), "/no/such/orthonav.yaml: no such config file");
  }
}

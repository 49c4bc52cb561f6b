// The YAML config file for a subcommand's options: values land in the options as the command line
// would put them, the command line wins, and every mistake names FILE:LINE:COLUMN.
#include <gtest/gtest.h>

#include <CLI/CLI.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "config/config_file.hpp"
#include "config/sensor_file.hpp"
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

// ---- The sensor datasheet file (--sensors) ----------------------------------------------------

namespace {

using orthonav::config::load_sensor_datasheet;
using orthonav::config::SensorDatasheet;

const std::string kBundledSensors = std::string(ORTHONAV_SOURCE_DIR) + "/data/sensors/mems_default.yaml";

// The error for a datasheet `text`, after the file name, or "" when it loaded.
std::string sensor_error_of(const std::string& text) {
  const auto p = write("sensors.yaml", text);
  try {
    load_sensor_datasheet(p.string());
  } catch (const ConfigFileError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind(p.string(), 0), 0u) << what;
    return what.substr(p.string().size());
  }
  return "";
}

}  // namespace

TEST(SensorDatasheet, TheBundledFileHoldsTheBuiltInValues) {
  // GIVEN the example datasheet shipped with the repository
  const SensorDatasheet file = load_sensor_datasheet(kBundledSensors);
  const SensorDatasheet built_in;
  // THEN every value is the filter's built-in one (to the file's 4-5 digits), so the file documents them
  auto near = [](double a, double b) { return std::abs(a - b) <= 2e-4 * std::abs(b); };
  EXPECT_TRUE(near(file.imu.accel_noise_density_mps2_per_rthz, built_in.imu.accel_noise_density_mps2_per_rthz));
  EXPECT_TRUE(near(file.imu.gyro_noise_density_radps_per_rthz, built_in.imu.gyro_noise_density_radps_per_rthz));
  EXPECT_TRUE(near(file.imu.accel_bias_random_walk_mps2_per_rts, built_in.imu.accel_bias_random_walk_mps2_per_rts));
  EXPECT_TRUE(near(file.imu.gyro_bias_random_walk_radps_per_rts, built_in.imu.gyro_bias_random_walk_radps_per_rts));
  EXPECT_TRUE(near(file.imu.accel_bias_initial_sigma_mps2, built_in.imu.accel_bias_initial_sigma_mps2));
  EXPECT_TRUE(near(file.imu.gyro_bias_initial_sigma_radps, built_in.imu.gyro_bias_initial_sigma_radps));
  EXPECT_TRUE(near(file.roll_pitch_sigma_rad, built_in.roll_pitch_sigma_rad));
  EXPECT_TRUE(near(file.heading_bias.initial_sigma_rad, built_in.heading_bias.initial_sigma_rad));
  EXPECT_TRUE(near(file.heading_bias.random_walk_rad_per_rts, built_in.heading_bias.random_walk_rad_per_rts));
  EXPECT_TRUE(near(file.baro_sigma_m, built_in.baro_sigma_m));
  EXPECT_TRUE(near(file.vo_scale.initial_sigma, built_in.vo_scale.initial_sigma));
  EXPECT_TRUE(near(file.vo_scale.random_walk_per_rts, built_in.vo_scale.random_walk_per_rts));
  EXPECT_TRUE(near(file.camera_tilt.initial_sigma_rad, built_in.camera_tilt.initial_sigma_rad));
  EXPECT_TRUE(near(file.camera_tilt.random_walk_rad_per_rts, built_in.camera_tilt.random_walk_rad_per_rts));
  EXPECT_TRUE(near(file.ahrs_tilt.sigma_rad, built_in.ahrs_tilt.sigma_rad));
  EXPECT_TRUE(near(file.ahrs_tilt.tau_s, built_in.ahrs_tilt.tau_s));
  EXPECT_TRUE(near(file.camera_time.initial_sigma_s, built_in.camera_time.initial_sigma_s));
  EXPECT_TRUE(near(file.camera_time.random_walk_s_per_rts, built_in.camera_time.random_walk_s_per_rts));
}

TEST(SensorDatasheet, GivenKeysLandInTheFilterTheOthersKeepTheirDefault) {
  // GIVEN a datasheet for a worse compass and a better gyro
  const auto p = write("s.yaml", "ahrs:\n  heading_bias_initial_sigma_deg: 5\nimu:\n  gyro_noise_density_radps_per_rthz: 5e-5\n");
  const SensorDatasheet s = load_sensor_datasheet(p.string());
  // WHEN it is put into a filter configuration
  orthonav::estimation::eskf::EskfConfig e;
  const orthonav::estimation::eskf::EskfConfig before = e;
  orthonav::estimation::apply(s, e);
  // THEN the given values are there, in SI units, and nothing else changed
  EXPECT_NEAR(e.heading_bias.initial_sigma_rad, 5.0 * M_PI / 180.0, 1e-12);
  EXPECT_DOUBLE_EQ(e.imu.gyro_noise_density_radps_per_rthz, 5e-5);
  EXPECT_DOUBLE_EQ(e.imu.accel_noise_density_mps2_per_rthz, before.imu.accel_noise_density_mps2_per_rthz);
  EXPECT_DOUBLE_EQ(e.heading_bias.random_walk_rad_per_rts, before.heading_bias.random_walk_rad_per_rts);
  EXPECT_DOUBLE_EQ(e.attitude.sigma_roll_pitch_rad, before.attitude.sigma_roll_pitch_rad);
  EXPECT_DOUBLE_EQ(e.altitude.sigma_m, before.altitude.sigma_m);
  EXPECT_DOUBLE_EQ(e.attitude.sigma_yaw_rad, before.attitude.sigma_yaw_rad);
  // An empty file is the built-in datasheet.
  EXPECT_EQ(sensor_error_of("# nothing\n"), "");
}

TEST(SensorDatasheet, EveryMistakeNamesItsPlaceAndWhatToChange) {
  EXPECT_NE(sensor_error_of("imu:\n  gyro_noise: 1e-4\n").find(":2:3: unknown key 'gyro_noise' in imu (keys: "),
            std::string::npos);
  EXPECT_NE(sensor_error_of("gimbal:\n  fx: 800\n").find(":1:1: unknown section 'gimbal'"), std::string::npos);
  EXPECT_NE(sensor_error_of("baro:\n  sigma_m: fast\n").find(":2:12: baro.sigma_m must be a number"), std::string::npos);
  EXPECT_NE(sensor_error_of("baro:\n  sigma_m: [1, 2]\n").find("baro.sigma_m must be a number"), std::string::npos);
  // A degree value given in radians (or the reverse) is caught by the key's range.
  const std::string unit = sensor_error_of("ahrs:\n  heading_bias_initial_sigma_deg: 0.001\n");
  EXPECT_NE(unit.find(":2:35: ahrs.heading_bias_initial_sigma_deg = 0.001 is outside"), std::string::npos) << unit;
  EXPECT_NE(unit.find("check the unit"), std::string::npos);
  EXPECT_NE(sensor_error_of("imu:\n  accel_bias_initial_sigma_mps2: -1\n").find("is outside"), std::string::npos);
  EXPECT_NE(sensor_error_of("imu:\n  accel_bias_initial_sigma_mps2: .nan\n").find("is outside"), std::string::npos);
  EXPECT_NE(sensor_error_of("imu: 3\n").find("section 'imu' must map keys to numbers"), std::string::npos);
  EXPECT_NE(sensor_error_of("- 1\n- 2\n").find("expected the sections imu, ahrs, baro and camera"), std::string::npos);
  EXPECT_NE(sensor_error_of("imu: {a: 1\n").find("not valid YAML"), std::string::npos);
  try {
    load_sensor_datasheet((kTempRoot / "absent.yaml").string());
    ADD_FAILURE() << "a missing file must throw";
  } catch (const ConfigFileError& e) {
    EXPECT_NE(std::string(e.what()).find("no such sensor datasheet file"), std::string::npos);
  }
}

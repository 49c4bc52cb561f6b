// A fresh folder per test under one root per test binary and process, removed when the binary ends
// (ORTHONAV_KEEP_TEST_FILES=1 keeps them, to look at plots and reports; a failed run keeps them too).
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace test_support {

inline const std::filesystem::path& temp_root(const std::string& binary) {
  static const std::filesystem::path root =
      std::filesystem::temp_directory_path() / ("orthonav_" + binary + "_" + std::to_string(::getpid()));
  return root;
}

class TempCleanup : public ::testing::Environment {
 public:
  explicit TempCleanup(std::filesystem::path root) : root_(std::move(root)) {}
  void TearDown() override {
    // A failed test's files stay, for its logs; a passing run leaves nothing behind.
    if (std::getenv("ORTHONAV_KEEP_TEST_FILES") || !::testing::UnitTest::GetInstance()->Passed()) {
      std::fprintf(stderr, "test files kept in %s\n", root_.c_str());
      return;
    }
    std::error_code ec;
    std::filesystem::remove_all(root_, ec);
  }

 private:
  std::filesystem::path root_;
};

// The current test's folder, emptied.
inline std::filesystem::path temp_dir(const std::filesystem::path& root) {
  const std::filesystem::path dir = root / ::testing::UnitTest::GetInstance()->current_test_info()->name();
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace test_support

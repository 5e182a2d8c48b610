// scratch_test.hpp: a gtest fixture base with a scratch folder of its own,
// temp/PREFIX<pid>_<test name>, made empty before each test and removed
// after it unless the test failed or ISOSTREAM_KEEP_TEST_FILES is set (so a
// failure leaves its logs and meshes to look at).
#pragma once
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace isostream::test {

class ScratchTest : public ::testing::Test {
 protected:
  explicit ScratchTest(const std::string& prefix)
      : dir(std::filesystem::temp_directory_path() /
            (prefix + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name())) {}
  void SetUp() override {
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
  }
  void TearDown() override {
    if (!HasFailure() && !std::getenv("ISOSTREAM_KEEP_TEST_FILES")) std::filesystem::remove_all(dir);
  }
  std::string path(const std::string& name) const { return (dir / name).string(); }

  const std::filesystem::path dir;
};

}  // namespace isostream::test

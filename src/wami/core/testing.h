// Helpers for tests only: a temporary folder removed at the end of the test, the shared real data, and
// the check that an Options struct's Check() names the field it rejects.
#pragma once

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "wami/core/error.h"

namespace wami::testing {

class TempDir {
 public:
  TempDir() {
    static std::atomic<int> n{0};
    path_ = std::filesystem::temp_directory_path() /
            ("wami_test_" + std::to_string(::getpid()) + "_" + std::to_string(n.fetch_add(1)));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

inline void WriteBytes(const std::filesystem::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary) << bytes;
}
inline std::string ReadBytes(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}
// Keeps the first `size` bytes of a file.
inline void Truncate(const std::filesystem::path& p, std::size_t size) { std::filesystem::resize_file(p, size); }

#ifdef WAMI_SHARED_DATA_DIR
inline std::filesystem::path SharedData() { return WAMI_SHARED_DATA_DIR; }
#endif

// `set` applied to default Options makes Check() throw InvalidOption with `field` in its message.
template <class Options, class Set>
void ExpectCheckRejects(const char* field, Set set) {
  Options o;
  set(o);
  try {
    o.Check();
    ADD_FAILURE() << field << ": accepted";
  } catch (const InvalidOption& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
  }
}

}  // namespace wami::testing

// Skips the test with a message when the shared real data is absent.
#define WAMI_REQUIRE_SHARED_DATA(relative)                                                        \
  do {                                                                                            \
    if (!std::filesystem::exists(::wami::testing::SharedData() / (relative)))                     \
      GTEST_SKIP() << "shared data " << (relative) << " is absent under " << WAMI_SHARED_DATA_DIR; \
  } while (false)

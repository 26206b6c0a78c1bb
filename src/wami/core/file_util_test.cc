#include "wami/core/file_util.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "wami/core/error.h"

namespace wami {
namespace {
namespace fs = std::filesystem;

class FileUtilTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("wami_file_util_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(FileUtilTest, AtomicWriteLeavesOnlyTheFinalFile) {
  WriteFileAtomic(dir_ / "a.txt", std::string("hello"));
  EXPECT_EQ(ReadFileText(dir_ / "a.txt"), "hello");
  int entries = 0;
  for (auto& e : fs::directory_iterator(dir_)) entries += (void(e), 1);
  EXPECT_EQ(entries, 1);
}

TEST_F(FileUtilTest, UncommittedAtomicFileIsRemoved) {
  fs::path temp;
  {
    AtomicFile file(dir_ / "b.tif");
    temp = file.temp_path();
    EXPECT_EQ(temp.extension(), ".tif");
    WriteFileAtomic(temp, std::string("partial"));
    EXPECT_TRUE(fs::exists(temp));
  }
  EXPECT_FALSE(fs::exists(temp));
  EXPECT_FALSE(fs::exists(dir_ / "b.tif"));
}

TEST_F(FileUtilTest, MissingFileErrorNamesThePath) {
  try {
    ReadFileBytes(dir_ / "nope.bin");
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.bin: no such file"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ReadFileBytes(dir_), FileError);
}

TEST(LowerExtension, Works) {
  EXPECT_EQ(LowerExtension("a/b/C.LAS"), "las");
  EXPECT_EQ(LowerExtension("noext"), "");
}

}  // namespace
}  // namespace wami

namespace wami {
namespace {

TEST_F(FileUtilTest, ReadFilePrefixStopsAtTheLimitOrTheEnd) {
  WriteFileAtomic(dir_ / "p.txt", std::string("0123456789"));
  EXPECT_EQ(ReadFilePrefix(dir_ / "p.txt", 4), std::vector<char>({'0', '1', '2', '3'}));
  EXPECT_EQ(ReadFilePrefix(dir_ / "p.txt", 100).size(), 10u);
  EXPECT_EQ(ReadFileBytes(dir_ / "p.txt").size(), 10u);
}

}  // namespace
}  // namespace wami

#include "wami/io/image.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "wami/core/error.h"
#include "wami/core/testing.h"

namespace wami {
namespace {

cv::Mat Gradient(int depth) {
  cv::Mat m(37, 53, depth == CV_8U ? CV_8UC1 : CV_16UC1);
  for (int r = 0; r < m.rows; ++r)
    for (int c = 0; c < m.cols; ++c) {
      if (depth == CV_8U) m.at<std::uint8_t>(r, c) = std::uint8_t(r * 5 + c);
      else m.at<std::uint16_t>(r, c) = std::uint16_t(r * 1000 + c * 7);
    }
  return m;
}

TEST(Image, RoundTrips8And16BitLosslessFormats) {
  testing::TempDir dir;
  for (int depth : {CV_8U, CV_16U})
    for (const char* ext : {"png", "tif"}) {
      const cv::Mat m = Gradient(depth);
      const auto path = dir / (std::string("a.") + ext);
      WriteImage(path, m);
      const cv::Mat b = ReadImage(path);
      ASSERT_EQ(b.type(), m.type()) << ext;
      EXPECT_EQ(cv::norm(b, m, cv::NORM_INF), 0.0) << ext;
    }
}

TEST(Image, TruncatedOrForeignFilesAreRejected) {
  testing::TempDir dir;
  WriteImage(dir / "a.jpg", Gradient(CV_8U));
  WriteImage(dir / "a.png", Gradient(CV_8U));
  const std::string jpg = testing::ReadBytes(dir / "a.jpg"), png = testing::ReadBytes(dir / "a.png");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {jpg.substr(0, jpg.size() / 2), "truncated JPEG"},
      {png.substr(0, png.size() - 20), "truncated PNG"},
      {"hello world", "not an image"},
      {"", "not an image"},
  };
  for (const auto& [bytes, needle] : cases) {
    testing::WriteBytes(dir / "bad.img", bytes);
    try {
      ReadImage(dir / "bad.img");
      ADD_FAILURE() << needle;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(ReadImage(dir / "missing.png"), FileError);
}

TEST(ImageReal, ClifFramesAreGreyscale668x1004) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/jpg/000000-100006.jpg");
  const cv::Mat m = ReadImage(testing::SharedData() / "clif2007/jpg/000000-100006.jpg");
  EXPECT_EQ(m.cols, 668);
  EXPECT_EQ(m.rows, 1004);
  EXPECT_EQ(m.type(), CV_8UC1);
}

}  // namespace
}  // namespace wami

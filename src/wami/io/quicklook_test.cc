#include "wami/io/quicklook.h"

#include <gtest/gtest.h>

namespace wami {
namespace {

TEST(Quicklook, DemPictureLeavesNodataBlackAndColoursTheRest) {
  Raster dem = Raster::Make(8, 6, CV_32F, 1, 0.0);
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 8; ++c) dem.bands[0].at<float>(r, c) = float(200 + c);
  dem.bands[0].at<float>(0, 0) = -9999.0f;
  dem.nodata = {-9999.0};
  dem.geo_transform = GeoTransform::NorthUp(0, 6, 1.0);
  const cv::Mat picture = ColourDem(dem);
  ASSERT_EQ(picture.size(), cv::Size(8, 6));
  ASSERT_EQ(picture.type(), CV_8UC3);
  EXPECT_EQ(picture.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));
  // Low and high ends of the height range get different colours.
  EXPECT_NE(picture.at<cv::Vec3b>(3, 1), picture.at<cv::Vec3b>(3, 7));
  EXPECT_NE(picture.at<cv::Vec3b>(3, 4), cv::Vec3b(0, 0, 0));
}

}  // namespace
}  // namespace wami

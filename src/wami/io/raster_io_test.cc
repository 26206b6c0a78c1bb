#include "wami/io/raster_io.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"
#include "wami/core/testing.h"
#include "wami/sensor/geodesy.h"

namespace wami {
namespace {

TEST(RasterIo, GeoTiffRoundTripKeepsGeoreferencingNodataAndValues) {
  testing::TempDir dir;
  Raster r = Raster::Make(300, 200, CV_32F, 2, 0.0);
  for (int y = 0; y < 200; ++y)
    for (int x = 0; x < 300; ++x) {
      r.bands[0].at<float>(y, x) = 200.0f + 0.1f * x - 0.05f * y;
      r.bands[1].at<float>(y, x) = 0.01f * (x % 7);
    }
  r.bands[0].at<float>(10, 10) = -9999.0f;
  r.nodata = {-9999.0, std::nullopt};
  r.band_names = {"altitude", "altitude_std"};
  r.geo_transform = GeoTransform::NorthUp(329000.0, 4430000.0, 0.5);
  r.crs_wkt = ProjectedCrs("EPSG:32617").wkt();
  WriteGeoTiff(dir / "dem.tif", r);
  const Raster b = ReadRaster(dir / "dem.tif");
  ASSERT_EQ(b.bands.size(), 2u);
  EXPECT_EQ(cv::norm(b.bands[0], r.bands[0], cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(b.bands[1], r.bands[1], cv::NORM_INF), 0.0);
  ASSERT_TRUE(b.geo_transform);
  EXPECT_EQ(b.geo_transform->gt, r.geo_transform->gt);
  EXPECT_EQ(b.nodata[0], -9999.0);
  EXPECT_EQ(b.nodata[1], -9999.0) << "GeoTIFF's one nodata value applies to every band";
  EXPECT_EQ(b.band_names[0], "altitude");
  EXPECT_EQ(ProjectedCrs(b.crs_wkt).epsg(), 32617);
  const Eigen::Vector2d centre = b.geo_transform->MapFromRaster(0.5, 0.5);
  EXPECT_EQ(centre, Eigen::Vector2d(329000.25, 4429999.75));
  EXPECT_LT((b.geo_transform->RasterFromMap(centre.x(), centre.y()) - Eigen::Vector2d(0.5, 0.5)).norm(), 1e-9);
}

TEST(RasterIo, BandsWithDifferentNodataAreRefused) {
  testing::TempDir dir;
  Raster r = Raster::Make(4, 4, CV_32F, 2, 0.0);
  r.nodata = {-9999.0, 0.0};
  EXPECT_THROW(WriteGeoTiff(dir / "x.tif", r), FileError);
  EXPECT_FALSE(std::filesystem::exists(dir / "x.tif"));
}

TEST(RasterIo, TruncatedAndForeignFilesGiveErrors) {
  testing::TempDir dir;
  Raster r = Raster::Make(512, 512, CV_16U, 1, 7.0);
  GeoTiffWriteOptions o;
  o.compress = "NONE";
  o.tiled = false;
  WriteGeoTiff(dir / "a.tif", r, o);
  const std::string bytes = testing::ReadBytes(dir / "a.tif");
  testing::WriteBytes(dir / "cut.tif", bytes.substr(0, bytes.size() / 2));
  EXPECT_THROW(ReadRaster(dir / "cut.tif"), FileError);
  testing::WriteBytes(dir / "junk.tif", "II*\0garbage");
  EXPECT_THROW(ReadRasterInfo(dir / "junk.tif"), FileError);
  try {
    ReadRaster(dir / "none.tif");
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("none.tif: no such file"), std::string::npos) << e.what();
  }
}

TEST(RasterIo, WritesDtedLevel1) {
  testing::TempDir dir;
  Raster r = Raster::Make(1201, 1201, CV_16S, 1, 0.0);
  for (int y = 0; y < 1201; ++y)
    for (int x = 0; x < 1201; ++x) r.bands[0].at<std::int16_t>(y, x) = std::int16_t(200 + x / 10);
  const double step = 1.0 / 1200.0;
  r.geo_transform = GeoTransform{{-83.0 - step / 2, step, 0, 41.0 + step / 2, 0, -step}};
  r.crs_wkt = "EPSG:4326";
  WriteDted(dir / "n40w083.dt1", r);
  const Raster b = ReadRaster(dir / "n40w083.dt1");
  EXPECT_EQ(b.width(), 1201);
  EXPECT_EQ(b.bands[0].at<std::int16_t>(600, 600), 260);
  EXPECT_EQ(ReadRasterInfo(dir / "n40w083.dt1").driver, "DTED");
}

TEST(RasterIo, WorldFilesGiveCornerTransformsAndMalformedOnesErrors) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "a.wld", "0.5\n0\n0\n-0.5\n1000.25\n2000.75\n");
  const GeoTransform g = ReadWorldFile(dir / "a.wld");
  EXPECT_EQ(g.gt, (std::array<double, 6>{1000.0, 0.5, 0, 2001.0, 0, -0.5}));
  for (const char* bad : {"1 0 0 -1 5", "0 0 0 -1 5 6", "1 0 0 -1 5 six"}) {
    testing::WriteBytes(dir / "b.wld", bad);
    EXPECT_THROW(ReadWorldFile(dir / "b.wld"), FileError) << bad;
  }
}

TEST(RasterIoReal, AutzenWorldFileAgreesWithGdal) {
  WAMI_REQUIRE_SHARED_DATA("autzen/autzen.wld");
  const GeoTransform ours = ReadWorldFile(testing::SharedData() / "autzen/autzen.wld");
  const RasterInfo gdal = ReadRasterInfo(testing::SharedData() / "autzen/autzen.jpg");
  ASSERT_TRUE(gdal.geo_transform);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(ours.gt[i], gdal.geo_transform->gt[i], 1e-9) << i;
}

TEST(RasterIoReal, AutzenOrthophotoWithWorldFile) {
  WAMI_REQUIRE_SHARED_DATA("autzen/autzen.jpg");
  const RasterInfo info = ReadRasterInfo(testing::SharedData() / "autzen/autzen.jpg");
  EXPECT_EQ(info.width, 3248);
  EXPECT_EQ(info.height, 4385);
  EXPECT_EQ(info.bands.size(), 3u);
  ASSERT_TRUE(info.geo_transform);
  // The world file gives the first pixel's centre; GDAL reports its corner, half a pixel away.
  EXPECT_NEAR(info.geo_transform->gt[0], 635615.9278659122 - 0.5, 1e-6);
  EXPECT_NEAR(info.geo_transform->gt[3], 853362.1430851521 + 0.5, 1e-6);
}

}  // namespace
}  // namespace wami

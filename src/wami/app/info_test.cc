#include "wami/app/info.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"
#include "wami/core/testing.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"

namespace wami {
namespace {

TEST(Info, SummarisesAWrittenCloudWithItsCrsAndBounds) {
  testing::TempDir dir;
  PointCloud c;
  c.xyz = {{329000, 4429000, 200}, {329010, 4429020, 230}};
  c.classification = {2, 6};
  c.crs_wkt = "EPSG:32617";
  WriteLas(dir / "c.las", c);
  const auto j = SummarizeFile(dir / "c.las", {});
  EXPECT_EQ(j["points"], 2);
  EXPECT_EQ(j["crs"]["epsg"], 32617);
  EXPECT_EQ(j["bounds"]["y"][1], 4429020.0);
  EXPECT_EQ(j["classification"]["6"], 1);
  const std::string text = FormatSummary(j);
  EXPECT_NE(text.find("(LAS point cloud)"), std::string::npos) << text;
  EXPECT_NE(text.find("epsg: 32617"), std::string::npos) << text;
}

TEST(Info, RasterStatisticsSkipNodataAndNan) {
  testing::TempDir dir;
  Raster r = Raster::Make(4, 1, CV_32F, 1, 5.0);
  r.bands[0].at<float>(0, 0) = -9999.0f;
  r.bands[0].at<float>(0, 1) = std::nanf("");
  r.bands[0].at<float>(0, 3) = 7.0f;
  r.nodata = {-9999.0};
  WriteGeoTiff(dir / "f.tif", r);
  auto j = SummarizeFile(dir / "f.tif", {});
  EXPECT_EQ(j["bands"][0]["valid_pixels"], 2);
  EXPECT_EQ(j["bands"][0]["min"], 5.0);
  EXPECT_EQ(j["bands"][0]["max"], 7.0);
  // A nodata value a Byte band cannot hold marks no pixel: zeros stay valid.
  Raster b = Raster::Make(3, 1, CV_8U, 1, 0.0);
  b.bands[0].at<std::uint8_t>(0, 2) = 9;
  b.nodata = {-9999.0};
  WriteGeoTiff(dir / "b.tif", b);
  j = SummarizeFile(dir / "b.tif", {});
  ASSERT_EQ(j["bands"][0]["nodata"], -9999.0) << "GDAL keeps the declared nodata";
  EXPECT_EQ(j["bands"][0]["valid_pixels"], 3);
  EXPECT_EQ(j["bands"][0]["min"], 0.0);
}

TEST(Info, UnknownAndMissingFilesAreErrors) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "x.xyz", "1 2 3");
  EXPECT_THROW(SummarizeFile(dir / "x.xyz", {}), FileError);
  EXPECT_THROW(SummarizeFile(dir / "nope.las", {}), FileError);
  EXPECT_THROW(SummarizeFile(dir.path(), {}), FileError);  // a folder without dataset.json
}

}  // namespace
}  // namespace wami

#include "wami/app/info.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"
#include "wami/core/testing.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"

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

TEST(Info, UnknownAndMissingFilesAreErrors) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "x.xyz", "1 2 3");
  EXPECT_THROW(SummarizeFile(dir / "x.xyz", {}), FileError);
  EXPECT_THROW(SummarizeFile(dir / "nope.las", {}), FileError);
  EXPECT_THROW(SummarizeFile(dir.path(), {}), FileError);  // a folder without dataset.json
}

}  // namespace
}  // namespace wami

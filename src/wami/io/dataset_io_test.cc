#include "wami/io/dataset_io.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"
#include "wami/core/testing.h"

namespace wami {
namespace {

Dataset Small(const std::filesystem::path& root) {
  Dataset d;
  d.name = "test";
  d.crs = "EPSG:32617";
  d.origin = {329000, 4429000, 0};
  CameraRecord c;
  c.id = 0;
  c.intrinsics = Camera::Pinhole(1024, 768, 3000, 511.5, 383.5);
  c.intrinsics.params[camera_param::kK1] = -0.05;
  c.mount.roll = 0.005;
  d.cameras.push_back(c);
  std::filesystem::create_directories(root / "images");
  for (int i = 0; i < 3; ++i) {
    FrameRecord f;
    f.id = i;
    f.image = "images/" + std::to_string(i) + ".png";
    testing::WriteBytes(root / f.image, "x");
    f.time_s = 0.5 * i;
    GpsInsRecord g;
    g.position = Geodetic::FromDegrees(40.0, -83.0 + 0.001 * i, 2100);
    g.attitude = {0.1 * i, 0.01, -0.02};
    g.position_sigma_m = {2, 2, 4};
    f.gps_ins = g;
    d.frames.push_back(f);
  }
  d.products["lidar"] = "images/0.png";
  return d;
}

TEST(DatasetIo, RoundTrips) {
  testing::TempDir dir;
  const Dataset d = Small(dir.path());
  WriteDataset(dir.path(), d);
  const Dataset b = ReadDataset(dir.path());
  EXPECT_EQ(b.name, "test");
  ASSERT_EQ(b.frames.size(), 3u);
  EXPECT_NEAR(b.frames[2].gps_ins->position.lon, d.frames[2].gps_ins->position.lon, 1e-15);
  EXPECT_NEAR(b.frames[1].gps_ins->attitude.yaw, 0.1, 1e-15);
  EXPECT_EQ(b.frames[2].gps_ins->position_sigma_m, Eigen::Vector3d(2, 2, 4));
  EXPECT_EQ(b.cameras[0].intrinsics.params, d.cameras[0].intrinsics.params);
  EXPECT_NEAR(b.cameras[0].mount.roll, 0.005, 1e-15);
  EXPECT_EQ(b.origin, d.origin);
  EXPECT_EQ(b.Resolve(b.frames[0].image), dir.path() / "images/0.png");
}

TEST(DatasetIo, ReportsEveryProblemAtOnce) {
  testing::TempDir dir;
  Dataset d = Small(dir.path());
  d.frames[1].image = "images/missing.png";
  d.frames[2].camera_id = 5;
  d.frames[2].time_s = -1;
  d.crs = "EPSG:4326";
  d.cameras[0].intrinsics.width = 0;
  WriteDataset(dir.path(), d);
  try {
    ReadDataset(dir / "dataset.json");
    FAIL();
  } catch (const FileError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("4 problems"), std::string::npos) << what;
    for (const char* needle : {"frames[2].camera_id: no camera 5", "frames[2].time_s", "dataset.crs", "camera size"})
      EXPECT_NE(what.find(needle), std::string::npos) << needle << " in " << what;
    EXPECT_EQ(what.find('\n'), std::string::npos);
  }
  // The missing image alone: the validation names it, the reader keeps the frame for the stages to skip.
  d = Small(dir.path());
  d.frames[1].image = "images/missing.png";
  WriteDataset(dir.path(), d);
  const std::vector<std::string> problems = ValidateDataset(ReadDataset(dir / "dataset.json"));
  ASSERT_EQ(problems.size(), 1u);
  EXPECT_NE(problems[0].find("frames[1].image: no such file"), std::string::npos) << problems[0];
  EXPECT_EQ(ReadDataset(dir.path()).frames.size(), d.frames.size());
  // No image at all is an error.
  for (FrameRecord& f : d.frames) f.image = "images/missing.png";
  WriteDataset(dir.path(), d);
  try {
    ReadDataset(dir.path());
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("none of the"), std::string::npos) << e.what();
  }
}

TEST(DatasetIo, SchemaProblems) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "dataset.json", "{\"schema\": \"wami.dataset\", \"schema_version\": 99, \"frames\": 3}");
  try {
    ReadDataset(dir / "dataset.json");
    FAIL();
  } catch (const FileError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("schema_version: 99 is not supported"), std::string::npos) << what;
    EXPECT_NE(what.find("dataset.crs: missing"), std::string::npos) << what;
    EXPECT_NE(what.find("dataset.frames: missing or not an array"), std::string::npos) << what;
  }
  testing::WriteBytes(dir / "dataset.json", "{\"schema\": ");
  EXPECT_THROW(ReadDataset(dir.path()), FileError);
}

}  // namespace
}  // namespace wami

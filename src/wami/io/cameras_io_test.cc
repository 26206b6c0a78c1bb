#include "wami/io/cameras_io.h"

#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/testing.h"

namespace wami {
namespace {

TEST(Krtd, RoundTrips) {
  testing::TempDir dir;
  Camera c = Camera::Pinhole(0, 0, 3694.5, 334, 502);
  c.params[camera_param::kK1] = 0.3;
  const Rigid3d cam_from_world(Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized())),
                               Eigen::Vector3d(-79, 123.5, 3072.5));
  WriteKrtd(dir / "a.krtd", c, cam_from_world);
  const KrtdCamera k = ReadKrtd(dir / "a.krtd");
  EXPECT_EQ(k.intrinsics.params, c.params);
  EXPECT_LT((k.cam_from_world.translation - cam_from_world.translation).norm(), 1e-9);
  EXPECT_LT(RotationAngle(k.cam_from_world.rotation, cam_from_world.rotation), 1e-12);
}

// The COLMAP model's two lists agree: each track entry (image, index) names a 2D point of that image
// that names the 3D point back, at the projection of the point (COLMAP's +0.5 pixel convention).
TEST(Colmap, PointsAndTheirTracksCrossReference) {
  testing::TempDir dir;
  const Camera c = Camera::Pinhole(640, 480, 800, 320, 240);
  std::vector<std::pair<std::string, Rigid3d>> images;
  for (int k = 0; k < 3; ++k)
    images.push_back({"frames/f" + std::to_string(k) + ".png",
                      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.05 * k, Eigen::Vector3d::UnitY())), Eigen::Vector3d(k, 0, 50))});
  std::vector<ColmapPoint> points(3);
  points[0].xyz = {1, 2, 3}, points[1].xyz = {-4, 1, 0}, points[2].xyz = {0, -3, 5};
  const std::vector<std::vector<int>> seen = {{0, 1, 2}, {2, 0}, {1, 2}};
  for (int p = 0; p < 3; ++p) {
    points[p].error_px = 0.1 * p;
    for (int k : seen[p]) points[p].track.push_back({k, *c.Project(images[k].second * points[p].xyz)});
  }
  WriteColmapText(dir.path(), c, images, "test frame", points);

  std::vector<std::vector<std::array<double, 3>>> points2d;  // per image: x, y, point id
  {
    std::istringstream in(ReadFileText(dir / "images.txt"));
    std::string line;
    std::vector<std::string> data;
    while (std::getline(in, line))
      if (line.empty() || line[0] != '#') data.push_back(line);
    ASSERT_EQ(data.size(), 6u);
    for (std::size_t i = 0; i < data.size(); i += 2) {
      std::istringstream p2(data[i + 1]);
      std::vector<std::array<double, 3>> list;
      std::array<double, 3> e;
      while (p2 >> e[0] >> e[1] >> e[2]) list.push_back(e);
      points2d.push_back(list);
    }
  }
  std::istringstream in(ReadFileText(dir / "points3D.txt"));
  std::string line;
  int count = 0, entries = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream l(line);
    int id, r, g, b;
    double x, y, z, error;
    ASSERT_TRUE(l >> id >> x >> y >> z >> r >> g >> b >> error);
    ASSERT_TRUE(id >= 1 && id <= 3);
    const ColmapPoint& p = points[id - 1];
    EXPECT_NEAR((Eigen::Vector3d(x, y, z) - p.xyz).norm(), 0, 1e-3);
    EXPECT_NEAR(error, p.error_px, 1e-4);
    int image, index, k = 0;
    while (l >> image >> index) {
      ASSERT_LT(k, int(p.track.size()));
      EXPECT_EQ(image - 1, p.track[k].first);
      ASSERT_LT(index, int(points2d[image - 1].size()));
      const auto& e = points2d[image - 1][index];
      EXPECT_EQ(int(e[2]), id);
      const Eigen::Vector2d projected = *c.Project(images[image - 1].second * p.xyz);
      EXPECT_NEAR(e[0], projected.x() + 0.5, 1e-3);
      EXPECT_NEAR(e[1], projected.y() + 0.5, 1e-3);
      ++k, ++entries;
    }
    EXPECT_EQ(k, int(p.track.size()));
    ++count;
  }
  EXPECT_EQ(count, 3);
  EXPECT_EQ(entries, 7);
  EXPECT_EQ(points2d[0].size() + points2d[1].size() + points2d[2].size(), 7u);
}

TEST(Krtd, Malformed) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "a.krtd", "1 0 0\n0 1 0\n0 0 1\n");
  EXPECT_THROW(ReadKrtd(dir / "a.krtd"), FileError);
  testing::WriteBytes(dir / "a.krtd", "1 0 0 0 1 0 0 0 1  2 0 0 0 1 0 0 0 1  0 0 0");
  EXPECT_THROW(ReadKrtd(dir / "a.krtd"), FileError);  // R is not a rotation
  testing::WriteBytes(dir / "a.krtd", "1 0 0 0 1 0 0 0 1  1 0 0 0 1 0 0 0 1  0 0 zz");
  EXPECT_THROW(ReadKrtd(dir / "a.krtd"), FileError);
}

TEST(KrtdReal, MaptkCameraSitsAboutThreeKilometresUp) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/maptk_reference/ba_output/krtd/000000-100006.krtd");
  const KrtdCamera k = ReadKrtd(testing::SharedData() / "clif2007/maptk_reference/ba_output/krtd/000000-100006.krtd");
  EXPECT_NEAR(k.intrinsics.fx(), 3582.86, 0.01);
  EXPECT_NEAR(k.cam_from_world.Inverse().translation.z(), 2810.47, 0.01);
}

TEST(Pos, ReadsAfrlAndMaptkRecords) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "a.txt", "344.19,6.69,34.05,40.0048,-82.9920,9219.89,51827.14,1451,51.1,-8.6,0.03,3,-4,1\n");
  PosRecord r = ReadPos(dir / "a.txt");
  EXPECT_EQ(r.gps_week, 1451);
  EXPECT_NEAR(r.lat_deg, 40.0048, 1e-12);
  EXPECT_EQ(r.extra.size(), 6u);
  EXPECT_TRUE(r.source.empty());
  testing::WriteBytes(dir / "b.pos", "MAPTK, -16.74, 7.46, 25.60, 40.0053, -82.9920, 9220.71, 0, 0, -1\n");
  r = ReadPos(dir / "b.pos");
  EXPECT_EQ(r.source, "MAPTK");
  EXPECT_NEAR(r.yaw_deg, -16.74, 1e-12);
  testing::WriteBytes(dir / "c.txt", "1,2,3\n");
  EXPECT_THROW(ReadPos(dir / "c.txt"), FileError);
  testing::WriteBytes(dir / "d.txt", "0,0,0,95,0,0,0,0\n");
  EXPECT_THROW(ReadPos(dir / "d.txt"), FileError);
}

TEST(CameraSet, ReadsWhatCalibrationWritesAndNamesTheFileOnBadInput) {
  testing::TempDir dir;
  Camera cam = Camera::Pinhole(640, 480, 1000, 320, 240);
  cam.params[camera_param::kK1] = -0.1;
  nlohmann::ordered_json j;
  j["schema"] = "wami.cameras";
  j["version"] = 1;
  j["crs"] = "EPSG:32617";
  j["origin"] = {1, 2, 3};
  j["intrinsics"] = CameraToJson(cam);
  const Rigid3d pose(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX())), Eigen::Vector3d(4, 5, 6));
  j["frames"] = {{{"frame", 7}, {"image", "a.png"}, {"cam_from_world", PoseToJson(pose)}}};
  testing::WriteBytes(dir / "cameras.json", j.dump());
  const CameraSet set = ReadCameraSet(dir / "cameras.json");
  EXPECT_EQ(set.intrinsics.width, 640);
  EXPECT_DOUBLE_EQ(set.intrinsics.params[camera_param::kK1], -0.1);
  EXPECT_EQ(set.origin, Eigen::Vector3d(1, 2, 3));
  ASSERT_EQ(set.cam_from_world.count(7), 1u);
  EXPECT_LT((set.cam_from_world.at(7).translation - pose.translation).norm(), 1e-12);

  auto expect_error = [&](const std::string& text, const std::string& what) {
    testing::WriteBytes(dir / "bad.json", text);
    try {
      ReadCameraSet(dir / "bad.json");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find("bad.json"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  expect_error("{not json", "not valid JSON");
  expect_error(R"({"schema": "other"})", "not a camera file");
  nlohmann::ordered_json bad = j;
  bad["intrinsics"]["params"] = {1, 2, 3};
  expect_error(bad.dump(), "camera parameters");
  bad = j;
  bad["frames"] = nlohmann::ordered_json::array();
  expect_error(bad.dump(), "no frames");
  bad = j;
  bad["intrinsics"]["width"] = 0;
  expect_error(bad.dump(), "camera size");
  bad = j;
  bad["frames"][0]["cam_from_world"]["rotation_wxyz"] = {0, 0, 0, 0};
  expect_error(bad.dump(), "frame 7: rotation_wxyz is no unit quaternion");
  bad = j;
  bad["frames"][0]["cam_from_world"]["translation"] = {1e300, 0, 0};
  expect_error(bad.dump(), "frame 7: camera centre");
  bad = j;
  bad["frames"].push_back(bad["frames"][0]);
  expect_error(bad.dump(), "frame 7 appears twice");
  // A quaternion written to 4 decimals is still a rotation.
  bad = j;
  for (auto& c : bad["frames"][0]["cam_from_world"]["rotation_wxyz"]) c = std::round(c.get<double>() * 1e4) / 1e4;
  testing::WriteBytes(dir / "rounded.json", bad.dump());
  EXPECT_NO_THROW(ReadCameraSet(dir / "rounded.json"));
}

TEST(PosReal, EveryClifRecordReads) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/pos");
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(testing::SharedData() / "clif2007/pos")) {
    const PosRecord r = ReadPos(e.path());
    EXPECT_NEAR(r.lat_deg, 40.0, 0.05);
    EXPECT_NEAR(r.altitude_raw * 0.3048, 2810, 100) << "altitude is in feet";
    ++n;
  }
  EXPECT_EQ(n, 250);
}

TEST(CameraSet, APoseInAnotherWorldOriginSeesTheSamePoints) {
  CameraSet set;
  set.origin = Eigen::Vector3d(329000, 4425000, 200);
  const Rigid3d pose(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized())), Eigen::Vector3d(10, -20, 3000));
  const Eigen::Vector3d other(329280, 4425364, 0);
  const Rigid3d moved = set.InWorldAt(pose, other);
  const Eigen::Vector3d crs(329312.5, 4425101.25, 215.0);  // one point, in each world frame
  EXPECT_LT((pose * (crs - set.origin) - moved * (crs - other)).norm(), 1e-6);
}

TEST(FramesWithCameras, KeepsTheOrderAndReportsTheRest) {
  Dataset ds;
  for (std::int64_t id : {4, 5, 6, 7}) ds.frames.push_back({id, "f.png", double(id), 0, std::nullopt});
  CameraSet cams;
  cams.cam_from_world[7] = Rigid3d();
  cams.cam_from_world[5] = Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(1, 2, 3));
  std::vector<std::string> warnings;
  std::vector<std::size_t> missing;
  const auto frames = FramesWithCameras(ds, cams, "test", &warnings, &missing);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].index, 1u);
  EXPECT_EQ(frames[0].cam_from_world.translation, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(frames[1].index, 3u);
  EXPECT_EQ(missing, (std::vector<std::size_t>{0, 2}));
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(warnings[0], "2 of 4 frames have no camera and are skipped");
  cams.cam_from_world[4] = cams.cam_from_world[6] = Rigid3d();
  warnings.clear();
  EXPECT_EQ(FramesWithCameras(ds, cams, "test", &warnings).size(), 4u);
  EXPECT_TRUE(warnings.empty());
}

}  // namespace
}  // namespace wami

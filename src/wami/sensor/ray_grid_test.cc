#include "wami/sensor/ray_grid.h"

#include <gtest/gtest.h>

namespace wami {
namespace {

TEST(RayGrid, MatchesTheCameraModelToAHundredthOfAPixel) {
  Camera cam = Camera::Pinhole(320, 240, 900, 163.5, 117.25);
  cam.params[camera_param::kK1] = -0.4;
  cam.params[camera_param::kK2] = 0.1;
  const RayGrid grid(cam);
  for (float v = -0.5f; v <= 239.5f; v += 7.3f)
    for (float u = -0.5f; u <= 319.5f; u += 9.1f) {
      const Eigen::Vector3f d = grid.Direction(u, v);
      const auto px = cam.Project(d.cast<double>());
      ASSERT_TRUE(px.has_value());
      EXPECT_NEAR(px->x(), u, 0.01);
      EXPECT_NEAR(px->y(), v, 0.01);
    }
}

TEST(RayGrid, ThePixelCentreShortcutGivesTheSameNumbers) {
  Camera cam = Camera::Pinhole(320, 240, 900, 163.5, 117.25);
  cam.params[camera_param::kK1] = -0.4;
  const RayGrid grid(cam);
  for (int row : {0, 1, 117, 238, 239})
    for (int col : {0, 1, 163, 318, 319}) {
      const Eigen::Vector3f a = grid.Direction(float(col), float(row)), b = grid.PixelCentreDirection(col, row);
      EXPECT_EQ(a.x(), b.x()) << col << "," << row;
      EXPECT_EQ(a.y(), b.y()) << col << "," << row;
      EXPECT_EQ(a.z(), b.z());
    }
}

}  // namespace
}  // namespace wami

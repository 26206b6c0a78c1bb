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

}  // namespace
}  // namespace wami

#include "wami/sensor/camera.h"

#include <gtest/gtest.h>

#include <random>

#include "wami/core/error.h"

namespace wami {
namespace {

Camera RandomCamera(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  const int w = 600 + int(u(rng) * 4000), h = 400 + int(u(rng) * 3000);
  Camera c = Camera::Pinhole(w, h, 800 + u(rng) * 15000, w / 2.0 + (u(rng) - 0.5) * 40, h / 2.0 + (u(rng) - 0.5) * 40);
  c.params[camera_param::kFy] = c.fx() * (1 + (u(rng) - 0.5) * 0.01);
  // Distortion strong enough to move image corners by many pixels but invertible over the image.
  const double half_diag = std::hypot(w, h) / 2 / c.fx();  // normalised radius of the corners
  const double r2 = half_diag * half_diag;
  c.params[camera_param::kK1] = (u(rng) - 0.5) * 0.3 / std::max(r2, 1e-3) * std::min(1.0, r2 * 4);
  c.params[camera_param::kK2] = (u(rng) - 0.5) * 0.05 / std::max(r2 * r2, 1e-6) * std::min(1.0, r2 * 4);
  c.params[camera_param::kP1] = (u(rng) - 0.5) * 1e-3;
  c.params[camera_param::kP2] = (u(rng) - 0.5) * 1e-3;
  c.params[camera_param::kK3] = (u(rng) - 0.5) * 0.01 / std::max(r2 * r2 * r2, 1e-9) * std::min(1.0, r2 * 4);
  return c;
}

TEST(Camera, ProjectOfUnprojectIsIdentityProperty) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  double worst = 0;
  for (int c_i = 0; c_i < 200; ++c_i) {
    const Camera cam = RandomCamera(rng);
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector2d pixel(-0.5 + u(rng) * cam.width, -0.5 + u(rng) * cam.height);
      const Eigen::Vector3d ray = cam.Unproject(pixel);
      EXPECT_NEAR(ray.norm(), 1.0, 1e-12);
      const double depth = 100 + u(rng) * 10000;
      const auto back = cam.Project(ray * depth);
      ASSERT_TRUE(back.has_value());
      worst = std::max(worst, (*back - pixel).norm());
    }
  }
  EXPECT_LT(worst, 1e-6) << "worst round-trip error in pixels";
}

TEST(Camera, UnprojectOfProjectIsTheSameRay) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(-1, 1);
  const Camera cam = RandomCamera(rng);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector3d p(u(rng) * 0.1, u(rng) * 0.1, 1.0);
    const auto pixel = cam.Project(p * 2500.0);
    ASSERT_TRUE(pixel);
    EXPECT_LT((cam.Unproject(*pixel) - p.normalized()).norm(), 1e-10);
  }
}

TEST(Camera, PrincipalPointMapsToOpticalAxis) {
  Camera cam = Camera::Pinhole(1000, 800, 2000, 499.5, 399.5);
  cam.params[camera_param::kK1] = 0.2;
  EXPECT_LT((cam.Unproject({499.5, 399.5}) - Eigen::Vector3d::UnitZ()).norm(), 1e-15);
  EXPECT_FALSE(cam.Project({0, 0, -5}).has_value());
  EXPECT_TRUE(cam.InImage({-0.5, -0.5}));
  EXPECT_FALSE(cam.InImage({1000, 10}));
}

TEST(Camera, TemplatedProjectionWorksOnOtherScalarTypes) {
  const Camera cam = Camera::Pinhole(100, 100, 50, 49.5, 49.5);
  float params[camera_param::kCount];
  for (int i = 0; i < camera_param::kCount; ++i) params[i] = float(cam.params[i]);
  const float p[3] = {1.f, 2.f, 10.f};
  float pixel[2];
  ProjectToPixel(params, p, pixel);
  EXPECT_FLOAT_EQ(pixel[0], 54.5f);
  EXPECT_FLOAT_EQ(pixel[1], 59.5f);
}

TEST(Camera, CheckRejectsBadModels) {
  Camera cam = Camera::Pinhole(0, 10, 5, 0, 0);
  EXPECT_THROW(cam.Check("test"), Error);
  cam = Camera::Pinhole(10, 10, -5, 0, 0);
  EXPECT_THROW(cam.Check("test"), Error);
  cam = Camera::Pinhole(10, 10, 5, 0, 0);
  cam.params[camera_param::kK1] = std::nan("");
  EXPECT_THROW(cam.Check("test"), Error);
}

}  // namespace
}  // namespace wami

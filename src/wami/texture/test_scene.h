// Test-only: a small synthetic scene and collection for texture and detection tests. A ground plane
// (200 x 200 m, 2 m grid) with an albedo pattern and one box in the middle (10 x 10 m, `box_height_m`
// tall); frames "photographed" through the renderer's geometry (so occlusion is exact) with a per-frame
// gain, offset and noise, and optional bright 4 x 2 m "vehicles" on the ground.
#pragma once

#include <tbb/task_arena.h>

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <opencv2/core.hpp>
#include <random>
#include <vector>

#include "wami/raycast/ray_scene.h"
#include "wami/sensor/ray_grid.h"
#include "wami/texture/render.h"

namespace wami::testing {

// Ground plane (200 x 200 m, 2 m grid) with a 10 x 10 x 20 m box in the middle; albedo pattern on the
// ground, bright box. Frames are "photographed" through the renderer's geometry with a per-frame gain
// and offset.
struct Scene {
  std::vector<Eigen::Vector3f> v;
  std::vector<std::array<std::uint32_t, 3>> f;
  // The ground: (2 half_size_m)^2 on a grid of `cell_m`.
  explicit Scene(float box_height_m = 20.0f, float half_size_m = 100.0f, float cell_m = 2.0f) {
    const int n = int(2 * half_size_m / cell_m);
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) v.emplace_back(-half_size_m + cell_m * i, -half_size_m + cell_m * j, 0.0f);
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const std::uint32_t a = std::uint32_t(j * (n + 1) + i);
        f.push_back({a, a + 1, a + std::uint32_t(n) + 2});
        f.push_back({a, a + std::uint32_t(n) + 2, a + std::uint32_t(n) + 1});
      }
    // Box: 5 faces (no bottom).
    const std::uint32_t b = std::uint32_t(v.size());
    for (float z : {0.0f, box_height_m})
      for (auto [x, y] : {std::pair{-5.0f, -5.0f}, {5.0f, -5.0f}, {5.0f, 5.0f}, {-5.0f, 5.0f}}) v.emplace_back(x, y, z);
    f.push_back({b + 4, b + 5, b + 6}), f.push_back({b + 4, b + 6, b + 7});
    for (std::uint32_t k = 0; k < 4; ++k) {
      const std::uint32_t k1 = (k + 1) % 4;
      f.push_back({b + k, b + k1, b + 4 + k1}), f.push_back({b + k, b + 4 + k1, b + 4 + k});
    }
  }
  // Whether p is at least `margin` metres inside one checker and one speckle cell (away from the steps).
  static bool Smooth(const Eigen::Vector3f& p, float margin) {
    const auto cell = [](float x, float y) {
      return std::array<int, 4>{int(std::floor(x / 7)), int(std::floor(y / 5)), int(std::floor(x / 3)), int(std::floor(y / 3))};
    };
    for (float dx : {-margin, margin})
      for (float dy : {-margin, margin})
        if (cell(p.x() + dx, p.y() + dy) != cell(p.x(), p.y())) return false;
    return std::max(std::abs(p.x()), std::abs(p.y())) > 5 + margin;
  }
  static float Albedo(const Eigen::Vector3f& p) {
    if (p.z() > 0.05f) return 200.0f;
    // Plus a random 3 m value pattern, so that features are distinctive (the rest repeats).
    const int cx = int(std::floor(p.x() / 3)), cy = int(std::floor(p.y() / 3));
    const std::uint32_t h = std::uint32_t(cx * 73856093) ^ std::uint32_t(cy * 19349663);
    const float speckle = float((h * 2654435761u) >> 28) - 7.5f;  // -7.5 .. 7.5
    return 60.0f + 40.0f * std::sin(p.x() * 0.35f) * std::cos(p.y() * 0.23f) +
           20.0f * ((int(std::floor(p.x() / 7)) + int(std::floor(p.y() / 5))) & 1) + speckle;
  }
};

inline Rigid3d LookingAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose(), r.row(1) = y.transpose(), r.row(2) = z.transpose();
  return Rigid3d(r, -r * eye);
}

struct Collection {
  Scene scene;
  RayScene rays;
  Camera camera = Camera::Pinhole(320, 240, 500, 159.5, 119.5);
  RayGrid grid{camera};
  std::vector<Rigid3d> poses;
  std::vector<double> gains, offsets;
  // `frames` views on a circle (300 m out, 350 m up) `step_deg` apart, looking at the box.
  explicit Collection(float box_height_m = 20.0f, int frames = 10, double step_deg = 36.0, float half_size_m = 100.0f)
      : scene(box_height_m, half_size_m, half_size_m > 100.0f ? 4.0f : 2.0f), rays(scene.v, scene.f) {
    camera.params[camera_param::kK1] = -0.05;
    grid = RayGrid(camera);
    for (int k = 0; k < frames; ++k) {
      const double az = step_deg * k * M_PI / 180;
      poses.push_back(LookingAt({300 * std::sin(az), 300 * std::cos(az), 350}, {0, 0, 0}));
      gains.push_back(1.0 + 0.08 * std::sin(1.7 * k));
      offsets.push_back(3.0 * std::cos(0.9 * k));
    }
  }
  // 8-bit frame k with noise; a bright 4 x 2 m "vehicle" at `blob` when given.
  cv::Mat Frame(int k, std::uint32_t seed, const Eigen::Vector2f* blob = nullptr) const {
    tbb::task_arena arena(2);
    const RenderedView g = RenderPerspective(rays, {}, grid, poses[k], {false, false}, arena);
    const Eigen::Matrix3f wfc = poses[k].RotationMatrix().transpose().cast<float>();
    const Eigen::Vector3f c = poses[k].Inverse().translation.cast<float>();
    std::mt19937 rng(seed);
    std::normal_distribution<float> noise(0, 1.5f);
    cv::Mat img(camera.height, camera.width, CV_8U, cv::Scalar(0));
    for (int r = 0; r < img.rows; ++r)
      for (int col = 0; col < img.cols; ++col) {
        const float t = g.range.at<float>(r, col);
        if (std::isnan(t)) continue;
        const Eigen::Vector3f p = c + t * (wfc * grid.Direction(float(col), float(r))).normalized();
        float a = Scene::Albedo(p);
        if (blob && std::abs(p.x() - blob->x()) < 2 && std::abs(p.y() - blob->y()) < 1 && p.z() < 0.1f) a = 230;
        img.at<std::uint8_t>(r, col) = cv::saturate_cast<std::uint8_t>(gains[k] * a + offsets[k] + noise(rng));
      }
    return img;
  }
};

}  // namespace wami::testing

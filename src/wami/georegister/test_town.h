// A synthetic town for georegistration tests and benchmarks: gently undulating ground and flat-roofed
// blocks of 6-30 m, sampled as jittered posts (LIDAR-like) or densely with walls (reconstruction-like).
// Coordinates: metres about `centre` (CRS units are the caller's business).
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <vector>

#include "wami/core/random.h"
#include "wami/scene/point_cloud.h"

namespace wami {

// A synthetic town: gently sloping ground and flat-roofed blocks of 6-30 m.
struct Town {
  std::vector<Eigen::AlignedBox2d> blocks;
  std::vector<double> heights;
  double Height(double x, double y) const {
    double z = 200 + 0.01 * x - 0.006 * y + 1.5 * std::sin(x / 60) * std::cos(y / 45);
    for (std::size_t i = 0; i < blocks.size(); ++i)
      if (blocks[i].contains(Eigen::Vector2d(x, y))) z = std::max(z, 200 + heights[i]);
    return z;
  }
};

inline Town MakeTown(double half, int n, std::uint64_t seed) {
  Town t;
  Rng rng(seed);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d c(rng.Uniform(-half, half), rng.Uniform(-half, half));
    const Eigen::Vector2d h(rng.Uniform(6, 25), rng.Uniform(6, 25));
    t.blocks.emplace_back(c - h, c + h);
    t.heights.push_back(rng.Uniform(6, 30));
  }
  return t;
}

// Jittered posts over [-half, half]^2 (plus walls at block edges when `walls`), around `centre`.
inline PointCloud SampleTown(const Town& t, double half, double spacing, double noise, bool walls, std::uint64_t seed,
                         const Eigen::Vector3d& centre) {
  PointCloud pc;
  Rng rng(seed);
  for (double y = -half; y < half; y += spacing)
    for (double x = -half; x < half; x += spacing) {
      const double px = x + rng.Uniform(-0.4, 0.4) * spacing, py = y + rng.Uniform(-0.4, 0.4) * spacing;
      pc.xyz.push_back(centre + Eigen::Vector3d(px, py, t.Height(px, py) + rng.Normal(noise)));
    }
  if (walls)
    for (const auto& b : t.blocks)
      for (int side = 0; side < 4; ++side) {
        const Eigen::Vector2d c[4] = {b.min(), {b.max().x(), b.min().y()}, b.max(), {b.min().x(), b.max().y()}};
        const Eigen::Vector2d a = c[side], e = c[(side + 1) % 4];
        for (double s = 0; s < 1; s += spacing / (e - a).norm())
          for (double z = 0.5; z < 6; z += spacing) {
            const Eigen::Vector2d p = a + s * (e - a);
            if (std::abs(p.x()) < half && std::abs(p.y()) < half) pc.xyz.push_back(centre + Eigen::Vector3d(p.x(), p.y(), 200 + z));
          }
      }
  return pc;
}

}  // namespace wami

#include "wami/georegister/altitude_grid.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "wami/core/random.h"

namespace wami {
namespace {

// The grid by its definition: every cell against every point, in double precision.
AltitudeGrid BruteForce(const std::vector<Eigen::Vector3d>& points, const GridSpec& spec, double r, CellWeight weight) {
  AltitudeGrid g;
  g.spec = spec;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  g.altitude.assign(spec.size(), nan);
  g.altitude_std.assign(spec.size(), nan);
  g.mask.assign(spec.size(), 0);
  g.centroid_dx.assign(spec.size(), 0);
  g.centroid_dy.assign(spec.size(), 0);
  const double sigma = r / 2;
  for (int row = 0; row < spec.rows; ++row)
    for (int col = 0; col < spec.cols; ++col) {
      const Eigen::Vector2d c = spec.Centre(col, row);
      double sw = 0, sx = 0, sy = 0, sz = 0, szz = 0;
      for (const Eigen::Vector3d& p : points) {
        if (!p.allFinite()) continue;
        const double dx = p.x() - c.x(), dy = p.y() - c.y(), d2 = dx * dx + dy * dy;
        if (d2 >= r * r) continue;
        const double w = weight == CellWeight::kGaussian ? std::exp(-d2 / (2 * sigma * sigma))
                         : weight == CellWeight::kLinear ? 1 - std::sqrt(d2) / r
                                                         : 1.0;
        sw += w, sx += w * dx, sy += w * dy, sz += w * p.z(), szz += w * p.z() * p.z();
      }
      if (!(sw > 0)) continue;
      const std::size_t i = g.Index(col, row);
      const double mean = sz / sw;
      g.altitude[i] = float(mean);
      g.altitude_std[i] = float(std::sqrt(std::max(0.0, szz / sw - mean * mean)));
      g.mask[i] = 1;
      g.centroid_dx[i] = float(sx / sw);
      g.centroid_dy[i] = float(sy / sw);
    }
  return g;
}

// Scattered points over part of a grid (its edge cells reach only one side of the data), on a slope
// with steps, a few far outside the grid and a few not finite.
std::vector<Eigen::Vector3d> Scattered(std::uint64_t seed) {
  Rng rng(seed);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < 3000; ++i) {
    const double x = rng.Uniform(1000, 1030), y = rng.Uniform(-520, -500);
    pts.emplace_back(x, y, 250 + 0.3 * x - 0.2 * y + (x > 1015 ? 8 : 0) + rng.Normal(0.2));
  }
  pts.emplace_back(5000, -510, 300);
  pts.emplace_back(std::numeric_limits<double>::quiet_NaN(), -510, 300);
  pts.emplace_back(1010, -510, std::numeric_limits<double>::infinity());
  return pts;
}

TEST(AltitudeGrid, MatchesTheDefinitionForEveryWeight) {
  const std::vector<Eigen::Vector3d> pts = Scattered(3);
  const GridSpec spec = GridSpec::Covering({995, -525}, {1035, -495}, 1.0);
  for (CellWeight weight : {CellWeight::kGaussian, CellWeight::kLinear, CellWeight::kUniform}) {
    for (double r : {3.0, 1.7}) {
      const AltitudeGrid fast = BuildAltitudeGrid(pts, spec, r, weight);
      const AltitudeGrid slow = BruteForce(pts, spec, r, weight);
      std::size_t cells = 0;
      for (std::size_t i = 0; i < spec.size(); ++i) {
        ASSERT_EQ(fast.mask[i], slow.mask[i]) << "cell " << i << " r " << r;
        if (!slow.mask[i]) {
          EXPECT_TRUE(std::isnan(fast.altitude[i]));
          continue;
        }
        ++cells;
        EXPECT_NEAR(fast.altitude[i], slow.altitude[i], 2e-4) << "cell " << i;
        EXPECT_NEAR(fast.altitude_std[i], slow.altitude_std[i], 2e-3) << "cell " << i;
        EXPECT_NEAR(fast.centroid_dx[i], slow.centroid_dx[i], 1e-4) << "cell " << i;
        EXPECT_NEAR(fast.centroid_dy[i], slow.centroid_dy[i], 1e-4) << "cell " << i;
      }
      EXPECT_EQ(fast.valid, cells);
      EXPECT_GT(cells, 700u);
    }
  }
}

TEST(AltitudeGrid, IndependentOfInputOrderAndThreads) {
  std::vector<Eigen::Vector3d> pts = Scattered(5);
  const GridSpec spec = GridSpec::Covering({995, -525}, {1035, -495}, 0.5);
  const AltitudeGrid a = BuildAltitudeGrid(pts, spec, 2.0, CellWeight::kGaussian, 1);
  std::reverse(pts.begin(), pts.end());
  std::rotate(pts.begin(), pts.begin() + 1234, pts.end());
  const AltitudeGrid b = BuildAltitudeGrid(pts, spec, 2.0, CellWeight::kGaussian, 0);
  ASSERT_EQ(a.valid, b.valid);
  for (std::size_t i = 0; i < spec.size(); ++i) {
    ASSERT_EQ(a.mask[i], b.mask[i]);
    if (!a.mask[i]) continue;
    // Bit for bit: the same sums in the same order.
    EXPECT_EQ(a.altitude[i], b.altitude[i]);
    EXPECT_EQ(a.altitude_std[i], b.altitude_std[i]);
    EXPECT_EQ(a.centroid_dx[i], b.centroid_dx[i]);
  }
}

TEST(AltitudeGrid, TopSurfaceMapsAndKeepsTheRoofs) {
  // Roof points at 20 m and wall points below them in the same buckets; CRS feet about an origin.
  const double ft = 0.3048;
  const Eigen::Vector3d origin(1000, 2000, 0);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < 40; ++i)
    for (int j = 0; j < 40; ++j) {
      const Eigen::Vector3d roof(i * 0.25, j * 0.25, 20);
      pts.push_back(origin + roof / ft);
      if (i == 10) pts.push_back(origin + Eigen::Vector3d(roof.x(), roof.y(), 12) / ft);  // a wall: dropped
      if (i == 20) pts.push_back(origin + Eigen::Vector3d(roof.x(), roof.y(), 19.5) / ft);  // within 1 m: kept
    }
  pts.emplace_back(std::numeric_limits<double>::quiet_NaN(), 0, 0);
  const std::vector<Eigen::Vector3d> top = TopSurface(pts, 0.5, 1.0, origin, ft);
  ASSERT_EQ(top.size(), 40u * 40u + 40u);
  for (const Eigen::Vector3d& p : top) {
    EXPECT_GE(p.z(), 19.5 - 1e-9);
    EXPECT_GE(p.x(), -1e-9);
    EXPECT_LE(p.x(), 9.75 + 1e-9);
  }
  // Input order kept: the first output is the first input, mapped.
  EXPECT_NEAR((top.front() - (pts.front() - origin) * ft).norm(), 0, 1e-9);
}

}  // namespace
}  // namespace wami

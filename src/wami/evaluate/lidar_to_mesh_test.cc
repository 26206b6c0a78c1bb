#include "wami/evaluate/lidar_to_mesh.h"

#include <gtest/gtest.h>

#include <limits>

#include "wami/core/error.h"
#include "wami/core/random.h"

namespace wami {
namespace {

// A regular grid mesh over [0, n s]^2 at height h(x, y), in CRS units about `origin`.
TriangleMesh GridMesh(int n, double s, const Eigen::Vector3d& origin, double (*h)(double, double)) {
  TriangleMesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.vertices.push_back(origin + Eigen::Vector3d(i * s, j * s, h(i * s, j * s)));
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const std::uint32_t a = j * (n + 1) + i, b = a + 1, c = a + (n + 1), d = c + 1;
      m.faces.push_back({a, b, d});
      m.faces.push_back({a, d, c});
    }
  return m;
}

double Flat(double, double) { return 100.0; }
double Tilted(double x, double) { return 100.0 + 0.5 * x; }

const Eigen::Vector3d kOrigin(329000, 4425000, 0);

TEST(LidarToMesh, DistancesStatisticsHistogramAndFootprint) {
  const TriangleMesh mesh = GridMesh(20, 1.0, kOrigin, Flat);
  PointCloud lidar;
  Rng rng(4);
  std::vector<double> truth;
  for (int k = 0; k < 2000; ++k) {
    const double h = rng.Uniform(-1.5, 1.5);
    // Ground points within 1.5 m, "building" points (class 6) within 0.5 m.
    const bool building = k % 4 == 0;
    lidar.xyz.push_back(kOrigin + Eigen::Vector3d(rng.Uniform(1, 19), rng.Uniform(1, 19), 100 + (building ? h / 3 : h)));
    lidar.classification.push_back(building ? 6 : 2);
    truth.push_back(std::abs(building ? h / 3 : h));
  }
  lidar.xyz.push_back(kOrigin + Eigen::Vector3d(40, 40, 100));  // outside the footprint
  lidar.classification.push_back(2);
  LidarToMeshOptions o;
  o.histogram_bin_m = 0.5;
  o.histogram_max_m = 2;
  const LidarToMeshResult r = LidarToMesh(o, mesh, lidar, 2);
  ASSERT_EQ(r.evaluated, 2000u);
  EXPECT_EQ(r.outside_footprint, 1u);
  for (std::size_t k = 0; k < r.evaluated; ++k) {
    EXPECT_NEAR(r.distances[k], truth[r.indices[k]], 1e-4);
    EXPECT_NEAR(std::abs(r.dz[k]), truth[r.indices[k]], 1e-4);
  }
  const DistanceSummary expect = SummariseDistances(truth);
  EXPECT_NEAR(r.distance.median, expect.median, 1e-4);
  EXPECT_NEAR(r.distance.mean, 0.75 * 0.75 + 0.25 * 0.25, 0.05);  // |U(-1.5, 1.5)| and |U(-0.5, 0.5)|
  ASSERT_EQ(r.by_class.size(), 2u);
  EXPECT_EQ(r.by_class.at("ground").count, 1500u);
  EXPECT_EQ(r.by_class.at("building").count, 500u);
  EXPECT_NEAR(r.by_class.at("ground").mean, 0.75, 0.05);
  EXPECT_NEAR(r.by_class.at("building").mean, 0.25, 0.02);
  EXPECT_NEAR(r.by_class.at("building").p90, 0.45, 0.03);
  EXPECT_EQ(r.ToJson()["distance_by_class"]["building"]["count"], 500u);
  EXPECT_EQ(AsprsClassName(5), "high_vegetation");
  EXPECT_EQ(AsprsClassName(64), "class_64");
  EXPECT_NEAR(r.vertical.median, 0.0, 0.1);  // signed: symmetric about 0
  ASSERT_EQ(r.histogram.size(), 4u);
  std::size_t total = 0;
  for (std::size_t c : r.histogram) total += c;
  EXPECT_EQ(total, 2000u);
  EXPECT_NEAR(double(r.histogram[0]) / 2000, 0.75 / 3 + 0.25, 0.05);
  EXPECT_FALSE(r.error_map.bands.empty());
}

TEST(SummariseDistances, InterpolatedQuantilesOfShuffledValues) {
  std::vector<double> v;
  for (int k = 1; k <= 101; ++k) v.push_back(k);
  std::vector<double> shuffled;
  for (int k = 0; k < 101; ++k) shuffled.push_back(v[(k * 37) % 101]);  // 37 and 101 coprime: a permutation
  shuffled.push_back(std::numeric_limits<double>::quiet_NaN());          // not counted
  const DistanceSummary s = SummariseDistances(shuffled);
  EXPECT_EQ(s.count, 101u);
  EXPECT_DOUBLE_EQ(s.p16, 17);
  EXPECT_DOUBLE_EQ(s.median, 51);
  EXPECT_DOUBLE_EQ(s.p84, 85);
  EXPECT_DOUBLE_EQ(s.p90, 91);
  EXPECT_DOUBLE_EQ(s.p95, 96);
  EXPECT_DOUBLE_EQ(s.max, 101);
  EXPECT_DOUBLE_EQ(s.mean, 51);
  // Between order statistics: linear interpolation.
  const DistanceSummary two = SummariseDistances({0.0, 10.0});
  EXPECT_DOUBLE_EQ(two.median, 5.0);
  EXPECT_DOUBLE_EQ(two.p90, 9.0);
  EXPECT_DOUBLE_EQ(SummariseDistances({3.0}).p95, 3.0);
  EXPECT_EQ(SummariseDistances({}).count, 0u);
}

TEST(LidarToMesh, ExactVersusThreeNearestOnASlope) {
  const TriangleMesh mesh = GridMesh(20, 1.0, kOrigin, Tilted);
  PointCloud lidar;
  for (double y = 2.25; y < 18; y += 1.5)
    for (double x = 2.25; x < 18; x += 1.5) lidar.xyz.push_back(kOrigin + Eigen::Vector3d(x, y, Tilted(x, y) + 1.0));
  LidarToMeshOptions o;
  const LidarToMeshResult exact = LidarToMesh(o, mesh, lidar, 2);
  // Distance to the plane z = 100 + 0.5 x from 1 m above it: 1 / sqrt(1 + 0.25).
  EXPECT_NEAR(exact.distance.median, 1 / std::sqrt(1.25), 1e-4);
  EXPECT_NEAR(exact.vertical.median, 1.0, 1e-4);
  o.method = "three_nearest";
  const LidarToMeshResult approx = LidarToMesh(o, mesh, lidar, 2);
  // The facet of the three nearest vertices lies in the same plane here.
  EXPECT_NEAR(approx.distance.median, exact.distance.median, 1e-3);
}

TEST(LidarToMesh, FeetAndBadInput) {
  // The same flat case in international feet: distances come out in metres.
  TriangleMesh mesh = GridMesh(20, 1.0 / 0.3048, kOrigin, Flat);
  mesh.crs_wkt = "EPSG:2992";
  PointCloud lidar;
  lidar.crs_wkt = "EPSG:2992";
  lidar.xyz.push_back(kOrigin + Eigen::Vector3d(30, 30, 100 + 1.0 / 0.3048));
  const LidarToMeshResult r = LidarToMesh({}, mesh, lidar, 2);
  ASSERT_EQ(r.evaluated, 1u);
  EXPECT_NEAR(r.distances[0], 1.0, 1e-4);
  lidar.crs_wkt = "EPSG:32617";
  EXPECT_THROW(LidarToMesh({}, mesh, lidar, 2), Error);
  EXPECT_THROW(LidarToMesh({}, TriangleMesh{}, lidar, 2), Error);
  LidarToMeshOptions bad;
  bad.method = "guess";
  EXPECT_THROW(bad.Check(), InvalidOption);
}

}  // namespace
}  // namespace wami

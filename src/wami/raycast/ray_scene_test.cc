#include "wami/raycast/ray_scene.h"

#include <gtest/gtest.h>

#include <limits>
#include <random>

namespace wami {
namespace {

// A unit-ish cube [0,10]^3 as 12 triangles, outward counter-clockwise.
void Cube(std::vector<Eigen::Vector3f>* v, std::vector<std::array<std::uint32_t, 3>>* t) {
  for (int i = 0; i < 8; ++i) v->emplace_back(10.0f * (i & 1), 10.0f * ((i >> 1) & 1), 10.0f * ((i >> 2) & 1));
  const std::uint32_t q[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : q) {
    t->push_back({f[0], f[1], f[2]});
    t->push_back({f[0], f[2], f[3]});
  }
}

TEST(RayScene, HitsCubeFacesAtAnalyticDistances) {
  std::vector<Eigen::Vector3f> v;
  std::vector<std::array<std::uint32_t, 3>> t;
  Cube(&v, &t);
  RayScene scene(v, t);
  EXPECT_EQ(scene.triangle_count(), 12u);
  const RayHit down = scene.Intersect({3, 4, 50}, {0, 0, -1});
  ASSERT_TRUE(down.valid());
  EXPECT_NEAR(down.t, 40.0f, 1e-4);
  EXPECT_NEAR(down.normal.z(), 1.0f, 1e-6);
  const RayHit side = scene.Intersect({-5, 5, 5}, {1, 0, 0});
  ASSERT_TRUE(side.valid());
  EXPECT_NEAR(side.t, 5.0f, 1e-4);
  EXPECT_NEAR(side.normal.x(), -1.0f, 1e-6);
  EXPECT_FALSE(scene.Intersect({20, 20, 50}, {0, 0, -1}).valid());
  EXPECT_TRUE(scene.Occluded({3, 4, 50}, {0, 0, -1}));
  EXPECT_FALSE(scene.Occluded({3, 4, 50}, {0, 0, -1}, 0.0f, 39.0f));
  EXPECT_FALSE(scene.Occluded({3, 4, 50}, {0, 0, 1}));
}

TEST(RayScene, PacketsAgreeWithSingleRays) {
  std::vector<Eigen::Vector3f> v;
  std::vector<std::array<std::uint32_t, 3>> t;
  Cube(&v, &t);
  RayScene scene(v, t);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-5.0f, 15.0f);
  for (int round = 0; round < 20; ++round) {
    alignas(64) RTCRayHit16 rays;
    alignas(64) RTCRay16 shadow;
    alignas(64) int valid[16];
    Eigen::Vector3f org[16], dir[16];
    for (int i = 0; i < 16; ++i) {
      valid[i] = (i % 5 == 4) ? 0 : -1;
      org[i] = {u(rng), u(rng), 40.0f};
      dir[i] = Eigen::Vector3f(u(rng) * 0.02f, u(rng) * 0.02f, -1.0f).normalized();
      rays.ray.org_x[i] = shadow.org_x[i] = org[i].x();
      rays.ray.org_y[i] = shadow.org_y[i] = org[i].y();
      rays.ray.org_z[i] = shadow.org_z[i] = org[i].z();
      rays.ray.dir_x[i] = shadow.dir_x[i] = dir[i].x();
      rays.ray.dir_y[i] = shadow.dir_y[i] = dir[i].y();
      rays.ray.dir_z[i] = shadow.dir_z[i] = dir[i].z();
      rays.ray.tnear[i] = shadow.tnear[i] = 0.0f;
      rays.ray.tfar[i] = shadow.tfar[i] = 1e9f;
    }
    scene.Intersect16(valid, &rays);
    scene.Occluded16(valid, &shadow);
    for (int i = 0; i < 16; ++i) {
      if (!valid[i]) continue;
      const RayHit one = scene.Intersect(org[i], dir[i]);
      EXPECT_EQ(one.valid(), rays.hit.geomID[i] != kNoHit);
      EXPECT_EQ(one.valid(), shadow.tfar[i] < 0);
      if (one.valid()) {
        EXPECT_EQ(one.triangle, rays.hit.primID[i]);
        EXPECT_FLOAT_EQ(one.t, rays.ray.tfar[i]);
      }
    }
  }
}

TEST(RayScene, RaysItCannotTraceMiss) {
  std::vector<Eigen::Vector3f> v;
  std::vector<std::array<std::uint32_t, 3>> t;
  Cube(&v, &t);
  RayScene scene(v, t);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  const Eigen::Vector3f good_org(5, 5, 40), down(0, 0, -1);
  EXPECT_TRUE(RayTraceable(good_org, down));
  EXPECT_TRUE(scene.Intersect(good_org, down).valid());
  EXPECT_TRUE(scene.Occluded(good_org, down));
  // A pose from a broken file: a NaN or huge camera centre, a zero or infinite direction; a negative tnear.
  const std::vector<std::pair<Eigen::Vector3f, Eigen::Vector3f>> broken = {
      {{nan, 5, 40}, down}, {{5, 5, nan}, down}, {good_org, {0, nan, -1}}, {{1e38f, 5, 40}, down},
      {good_org, {0, 0, 0}}, {good_org, {0, 0, -inf}}};
  for (const auto& [o, d] : broken) {
    EXPECT_FALSE(RayTraceable(o, d)) << o.transpose() << " " << d.transpose();
    EXPECT_FALSE(scene.Intersect(o, d).valid());
    EXPECT_FALSE(scene.Occluded(o, d));
  }
  EXPECT_FALSE(RayTraceable(good_org, down, -1.0f));
  EXPECT_FALSE(scene.Intersect(good_org, down, -1.0f).valid());
}

TEST(RayScene, EmptySceneHitsNothing) {
  RayScene scene({}, {});
  EXPECT_TRUE(scene.empty());
  EXPECT_FALSE(scene.Intersect({0, 0, 0}, {0, 0, 1}).valid());
  EXPECT_FALSE(scene.Occluded({0, 0, 0}, {0, 0, 1}));
}

}  // namespace
}  // namespace wami

#include "wami/evaluate/reconstruction_eval.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <utility>

namespace wami {
namespace {

// A flat square mesh over [x0, x1] x [y0, y1] at height z (world frame).
TriangleMesh Square(double x0, double y0, double x1, double y1, double z) {
  TriangleMesh m;
  m.vertices = {{x0, y0, z}, {x1, y0, z}, {x1, y1, z}, {x0, y1, z}};
  m.faces = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

// A footprint grid of 1 m cells over [x0, x0 + cols] x [y0 - rows, y0], every cell measured.
HeightGrid Footprint(double x0, double y0, int cols, int rows, float z) {
  HeightGrid g;
  g.x0 = x0, g.y0 = y0, g.spacing = 1, g.cols = cols, g.rows = rows;
  g.height.assign(std::size_t(cols) * rows, z);
  g.le90.assign(g.height.size(), 1.0f);
  g.count.assign(g.height.size(), 3);
  return g;
}

// Two reconstructions with different extents are scored at the same post sites where they overlap, so
// their errors can be compared post by post (the lattice is fixed in the world frame, not in the footprint).
TEST(EvaluateMesh, PostsLieOnALatticeFixedInTheWorldFrame) {
  TruthSurface truth;
  truth.mesh = Square(-100, -100, 100, 100, 10.0);
  truth.face_class = {1, 1};
  const TriangleMesh recon = Square(-60, -60, 60, 60, 10.5);
  std::vector<MeshPost> a, b;
  const MeshAccuracy acc_a = EvaluateMesh(recon, Footprint(-40.3, 40.7, 80, 80, 10.5f), truth, 2.0, &a);
  EvaluateMesh(recon, Footprint(-13.9, 25.2, 50, 60, 10.5f), truth, 2.0, &b);
  ASSERT_GT(a.size(), 1000u);
  EXPECT_NEAR(acc_a.all.median, 0.5, 1e-3);
  std::map<std::pair<float, float>, int> sites;
  for (const MeshPost& p : a) sites[{p.x, p.y}] = 1;
  int shared = 0, inside_both = 0;
  for (const MeshPost& p : b) {
    shared += sites.count({p.x, p.y}) > 0;
    inside_both += p.x > -40.3 && p.x < 39.7 && p.y > -39.3 && p.y < 40.7;
  }
  EXPECT_GT(inside_both, 500);
  EXPECT_EQ(shared, inside_both);  // every post of b inside a's footprint is one of a's
}

}  // namespace
}  // namespace wami

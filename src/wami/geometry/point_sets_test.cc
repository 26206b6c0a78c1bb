#include "wami/geometry/point_sets.h"

#include <gtest/gtest.h>

namespace wami {
namespace {

TEST(ComparePointSets, OffsetsAboutTheMeanAndAfterTheBestSimilarity) {
  // b: an orbit in UTM-sized coordinates; a: b moved by a similarity, plus one point pushed 3 m up.
  Eigen::Matrix3Xd b(3, 36);
  for (int i = 0; i < 36; ++i)
    b.col(i) = Eigen::Vector3d(330000 + 3000 * std::cos(i * 0.17), 4425000 + 3000 * std::sin(i * 0.17), 2800 + 5 * (i % 3));
  const Sim3d a_from_b(1.001, Eigen::Quaterniond(Eigen::AngleAxisd(0.002, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(0, 0, 0));
  Eigen::Matrix3Xd a(3, 36);
  for (int i = 0; i < 36; ++i) a.col(i) = a_from_b * Eigen::Vector3d(b.col(i));
  const PointSetAgreement exact = ComparePointSets(a, b);
  EXPECT_LT(exact.RmsAfterSimilarity(), 1e-6);
  EXPECT_GT(exact.RmsAboutMean(), 5);  // scale and rotation about a far origin move the points metres apart
  for (int i = 0; i < 36; ++i) EXPECT_LT((exact.b_from_a * Eigen::Vector3d(a.col(i)) - b.col(i)).norm(), 1e-6);

  Eigen::Matrix3Xd shifted = b;
  shifted.col(7).z() += 3;
  const PointSetAgreement one = ComparePointSets(shifted, b);
  EXPECT_NEAR(one.mean_offset.z(), 3.0 / 36, 1e-9);
  EXPECT_NEAR(one.about_mean[7].z(), 3 - 3.0 / 36, 1e-9);
  EXPECT_NEAR(one.MaxAboutMean(), 3 - 3.0 / 36, 1e-9);
  EXPECT_NEAR(one.RmsAboutMean(), std::sqrt((std::pow(3 - 3.0 / 36, 2) + 35 * std::pow(3.0 / 36, 2)) / 36), 1e-9);
  EXPECT_GT(one.after_similarity[7], 2.5);
}

}  // namespace
}  // namespace wami

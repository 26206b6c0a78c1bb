#include "wami/geometry/rigid3.h"

#include <gtest/gtest.h>

#include <random>

namespace wami {
namespace {

Eigen::Quaterniond RandomRotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized();
}

TEST(Rigid3d, InverseAndCompositionProperty) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1000, 1000);
  for (int i = 0; i < 200; ++i) {
    const Rigid3d b_from_a(RandomRotation(rng), Eigen::Vector3d(u(rng), u(rng), u(rng)));
    const Rigid3d c_from_b(RandomRotation(rng), Eigen::Vector3d(u(rng), u(rng), u(rng)));
    const Eigen::Vector3d x(u(rng), u(rng), u(rng));
    EXPECT_LT((b_from_a.Inverse() * (b_from_a * x) - x).norm(), 1e-9);
    EXPECT_LT(((c_from_b * b_from_a) * x - c_from_b * (b_from_a * x)).norm(), 1e-9);
    EXPECT_LT((b_from_a.ToMatrix4() * x.homogeneous() - (b_from_a * x).homogeneous()).norm(), 1e-9);
  }
}

TEST(Sim3d, AlignRecoversAPlantedSimilarity) {
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(-500, 500);
  const Sim3d truth(1.0024, RandomRotation(rng), Eigen::Vector3d(24, -13, 5));
  Eigen::Matrix3Xd src(3, 50), dst(3, 50);
  for (int i = 0; i < 50; ++i) {
    src.col(i) = Eigen::Vector3d(u(rng), u(rng), u(rng) * 0.1);
    dst.col(i) = truth * Eigen::Vector3d(src.col(i));
  }
  const Sim3d est = Sim3d::Align(src, dst);
  EXPECT_NEAR(est.scale, truth.scale, 1e-12);
  EXPECT_LT(RotationAngle(est.rotation, truth.rotation), 1e-10);
  EXPECT_LT((est.translation - truth.translation).norm(), 1e-8);
  const Sim3d round = Sim3d::FromMatrix4(truth.ToMatrix4());
  EXPECT_NEAR(round.scale, truth.scale, 1e-12);
  EXPECT_LT(((truth.Inverse() * truth) * Eigen::Vector3d(1, 2, 3) - Eigen::Vector3d(1, 2, 3)).norm(), 1e-9);
}

TEST(Sim3d, FromMatrixRejectsShear) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(0, 1) = 0.3;
  EXPECT_THROW(Sim3d::FromMatrix4(m), std::invalid_argument);
  m = Eigen::Matrix4d::Identity();
  m(2, 2) = -1;
  EXPECT_THROW(Sim3d::FromMatrix4(m), std::invalid_argument);
}

}  // namespace
}  // namespace wami

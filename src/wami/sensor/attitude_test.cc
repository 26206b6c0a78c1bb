#include "wami/sensor/attitude.h"

#include <gtest/gtest.h>

#include <numbers>
#include <random>

namespace wami {
namespace {

TEST(Attitude, YawPitchRollRoundTripProperty) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> yaw(-std::numbers::pi + 1e-9, std::numbers::pi);
  std::uniform_real_distribution<double> pitch(-std::numbers::pi / 2 + 1e-4, std::numbers::pi / 2 - 1e-4);
  for (int i = 0; i < 2000; ++i) {
    const YawPitchRoll a{yaw(rng), pitch(rng), yaw(rng)};
    const YawPitchRoll b = YawPitchRollFromNedFromBody(NedFromBody(a));
    EXPECT_NEAR(a.yaw, b.yaw, 1e-9);
    EXPECT_NEAR(a.pitch, b.pitch, 1e-9);
    EXPECT_NEAR(a.roll, b.roll, 1e-9);
  }
}

TEST(Attitude, GimbalLockStillRoundTripsTheRotation) {
  const YawPitchRoll a{0.3, std::numbers::pi / 2, 0.2};
  const Eigen::Matrix3d r = NedFromBody(a);
  EXPECT_LT((NedFromBody(YawPitchRollFromNedFromBody(r)) - r).norm(), 1e-9);
}

TEST(Attitude, ConventionsMatchTheirDocumentation) {
  // Heading 90 deg: the nose (body x) points east.
  const Eigen::Vector3d nose_ned = NedFromBody({DegToRad(90), 0, 0}) * Eigen::Vector3d::UnitX();
  EXPECT_LT((EnuFromNed() * nose_ned - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  // Pitch up 10 deg: the nose rises (negative NED z).
  EXPECT_LT((NedFromBody({0, DegToRad(10), 0}) * Eigen::Vector3d::UnitX()).z(), 0);
  // Roll right 10 deg: the right wing (body y) goes down (positive NED z).
  EXPECT_GT((NedFromBody({0, 0, DegToRad(10)}) * Eigen::Vector3d::UnitY()).z(), 0);
  // Level flight, nominal mount: the camera looks straight down, image top towards the nose.
  const Eigen::Matrix3d ned_from_cam = NedFromBody({0, 0, 0}) * BodyFromCameraNominal();
  EXPECT_LT((ned_from_cam * Eigen::Vector3d::UnitZ() - Eigen::Vector3d(0, 0, 1)).norm(), 1e-12);
  EXPECT_LT((ned_from_cam * -Eigen::Vector3d::UnitY() - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  EXPECT_NEAR(BodyFromCameraNominal().determinant(), 1.0, 1e-12);
}

TEST(Attitude, BoresightRoundTrip) {
  Boresight b;
  b.roll = DegToRad(0.3);
  b.pitch = DegToRad(-0.2);
  b.yaw = DegToRad(0.1);
  const Boresight c = Boresight::FromRotation(b.Rotation());
  EXPECT_NEAR(c.roll, b.roll, 1e-12);
  EXPECT_NEAR(c.pitch, b.pitch, 1e-12);
  EXPECT_NEAR(c.yaw, b.yaw, 1e-12);
}

}  // namespace
}  // namespace wami

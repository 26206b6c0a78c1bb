#include "wami/calibrate/navigation.h"

#include <gtest/gtest.h>

#include "wami/simulate/platform.h"

namespace wami {
namespace {

// The simulator writes its metadata with the project's conventions; reading it back through
// CamFromWorldFromNavigation must leave exactly the configured errors.
TEST(Navigation, MetadataCamerasDifferFromTruthByTheSimulatedErrorsOnly) {
  const SimulateOptions o = SimulateOptions::Preset("demo");
  const ProjectedCrs crs(o.scene.crs);
  const Eigen::Vector3d origin(329000, 4425000, 0), aim(0, 0, 200);
  const sim::Platform p = sim::SimulatePlatform(o, crs, origin, aim, o.seed);
  double worst_nominal = 0;
  for (const sim::FrameTruth& f : p.frames) {
    const Rigid3d with_true_mount = CamFromWorldFromNavigation(f.reported, p.body_from_camera_true, crs, origin);
    const Eigen::Vector3d centre = -(with_true_mount.RotationMatrix().transpose() * with_true_mount.translation);
    EXPECT_NEAR((centre - f.camera_centre).norm(), f.gps_error_enu_m.norm(), 0.01);
    EXPECT_NEAR(RotationAngle(with_true_mount.rotation, f.cam_from_world.rotation), f.ins_error_rad.norm(),
                0.3 * f.ins_error_rad.norm() + 1e-5);
    const Rigid3d with_nominal_mount =
        CamFromWorldFromNavigation(f.reported, p.nominal_mount.BodyFromCamera(), crs, origin);
    worst_nominal = std::max(worst_nominal, RotationAngle(with_nominal_mount.rotation, f.cam_from_world.rotation));
    // Its optical axis meets the ground near the scene centre.
    const auto ground = AimPoint(with_true_mount, aim.z());
    ASSERT_TRUE(ground.has_value());
    EXPECT_LT((ground->head<2>() - aim.head<2>()).norm(), 60.0);
  }
  EXPECT_GT(RadToDeg(worst_nominal), 0.2);
  EXPECT_LT(RadToDeg(worst_nominal), 1.0);
}

TEST(Navigation, AimPointOfANadirCamera) {
  // A camera at (10, 20, 500) looking straight down.
  Eigen::Matrix3d world_from_cam;
  world_from_cam << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  const Eigen::Vector3d c(10, 20, 500);
  const Rigid3d cam_from_world(Eigen::Matrix3d(world_from_cam.transpose()), -world_from_cam.transpose() * c);
  const auto p = AimPoint(cam_from_world, 100);
  ASSERT_TRUE(p.has_value());
  EXPECT_NEAR((*p - Eigen::Vector3d(10, 20, 100)).norm(), 0, 1e-9);
  // Looking up: no aim point.
  const Rigid3d up(Eigen::Matrix3d(Eigen::Matrix3d::Identity()), -c);
  EXPECT_FALSE(AimPoint(up, 100).has_value());
}

}  // namespace
}  // namespace wami

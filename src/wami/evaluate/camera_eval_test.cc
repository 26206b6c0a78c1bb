#include "wami/evaluate/camera_eval.h"

#include <gtest/gtest.h>

#include <cmath>

namespace wami {
namespace {

Eigen::Matrix3d Rot(double x, double y, double z) { return RotationFromAngleAxis(Eigen::Vector3d(x, y, z)); }
double Deg(double rad) { return rad * 180 / M_PI; }

// The estimator's best possible answer for a camera whose principal point it holds at the image centre
// and whose INS has a constant error: a mount turned by the principal point's offset and by that error.
// The raw mount comparison calls it wrong; the pointing and INS-relative comparisons call it right.
TEST(EvaluateCameras, BoresightAsPointingAndRelativeToTheIns) {
  CameraSet truth, est;
  truth.intrinsics = Camera::Pinhole(1000, 800, 5000, 499.5 + 5, 399.5 - 4);
  est.intrinsics = Camera::Pinhole(1000, 800, 5000, 499.5, 399.5);
  const Eigen::Matrix3d true_mount = Rot(M_PI, 0, 0) * Rot(0.002, -0.001, 0.0015);
  const Eigen::Matrix3d ins_error = Rot(0.0006, 0.0003, -0.0004);  // reported = true * this, in the body
  const Eigen::Matrix3d pp_turn = Rot(-4.0 / 5000, -5.0 / 5000, 0);  // rays of the offset principal point, from the centred one
  const Eigen::Matrix3d est_mount = ins_error.transpose() * true_mount * pp_turn;
  std::map<std::int64_t, Eigen::Matrix3d> ins;
  std::vector<Eigen::Vector3d> points;
  for (int k = 0; k < 8; ++k) {
    const double a = k * M_PI / 4;
    const Eigen::Vector3d centre(1500 * std::cos(a), 1500 * std::sin(a), 2000);
    // Airframe heading along the orbit, banked; its camera looks at the centre through the true mount.
    const Eigen::Matrix3d body_true = Rot(0, 0, a + M_PI / 2) * Rot(0.4, 0, 0);
    ins[k] = body_true * ins_error;
    const Eigen::Matrix3d world_from_cam_true = body_true * true_mount;
    truth.cam_from_world[k] = Rigid3d(Eigen::Matrix3d(world_from_cam_true.transpose()), -world_from_cam_true.transpose() * centre);
    const Eigen::Matrix3d world_from_cam_est = ins[k] * est_mount;
    est.cam_from_world[k] = Rigid3d(Eigen::Matrix3d(world_from_cam_est.transpose()), -world_from_cam_est.transpose() * centre);
    // Ground points each camera sees.
    for (int i = 0; i < 30; ++i) {
      const auto hit = [&](const Eigen::Vector2d& px) {
        const Eigen::Vector3d d = world_from_cam_true * truth.intrinsics.Unproject(px);
        return Eigen::Vector3d(centre + d * (-centre.z() / d.z()));
      };
      points.push_back(hit(Eigen::Vector2d(100 + 27 * i, 80 + 21 * i)));
    }
  }
  const CameraAccuracy a = EvaluateCameras(est, truth, points, est_mount, true_mount, ins);
  ASSERT_TRUE(a.boresight_error_deg && a.boresight_pointing_deg && a.boresight_vs_ins_deg && a.ins_constant_error_deg);
  EXPECT_NEAR(*a.ins_constant_error_deg, Deg(Eigen::AngleAxisd(ins_error).angle()), 1e-6);
  EXPECT_GT(*a.boresight_error_deg, 0.08);  // the principal point's 0.073 deg and the INS error's 0.045
  EXPECT_NEAR(*a.boresight_pointing_deg, Deg(Eigen::AngleAxisd(ins_error).angle()), 0.003);
  EXPECT_LT(*a.boresight_vs_ins_deg, 0.003);
  EXPECT_LT(a.pointing_error_deg.median, 0.003);  // the frames point where the true cameras do
  EXPECT_LT(a.relative_registration_px.median, 0.3);
  // Without the INS records: no INS-relative figure.
  EXPECT_FALSE(EvaluateCameras(est, truth, points, est_mount, true_mount).boresight_vs_ins_deg);
}

}  // namespace
}  // namespace wami

// Platform attitude (INS convention) and the sensor-to-airframe mount (boresight).
//
// Conventions (docs/conventions.md):
// - navigation frame NED (x north, y east, z down); body frame x forward (nose), y right wing, z down;
// - yaw (heading) from north, positive clockwise seen from above; pitch positive nose up; roll positive
//   right wing down; applied as ned_from_body = Rz(yaw) * Ry(pitch) * Rx(roll) (aerospace Z-Y-X);
// - camera frame x right, y down, z forward (camera.h);
// - nominal mount: a nadir camera whose image top points to the nose (image x = right wing, image
//   y = tail, optical axis = body z);
// - boresight: small rotation angles (roll, pitch, yaw about the body axes) with
//   body_from_camera = Boresight(angles) * body_from_camera_nominal.
// All angles are radians.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace wami {

struct YawPitchRoll {
  double yaw = 0.0;    // radians, from north, clockwise
  double pitch = 0.0;  // radians, nose up
  double roll = 0.0;   // radians, right wing down
};

Eigen::Matrix3d NedFromBody(const YawPitchRoll& ypr);
// Inverse of NedFromBody; yaw in (-pi, pi], pitch in [-pi/2, pi/2], roll in (-pi, pi]. At pitch = +-90
// deg (gimbal lock) the roll is set to 0 and the yaw absorbs the remaining rotation.
YawPitchRoll YawPitchRollFromNedFromBody(const Eigen::Matrix3d& ned_from_body);

// Fixed rotation from NED to ENU coordinates of the same point (E = y_ned, N = x_ned, U = -z_ned).
Eigen::Matrix3d EnuFromNed();

// Nominal nadir mount (see above).
Eigen::Matrix3d BodyFromCameraNominal();

// Small-angle boresight misalignment, as a rotation in the body frame.
struct Boresight {
  double roll = 0.0;   // radians, about body x
  double pitch = 0.0;  // radians, about body y
  double yaw = 0.0;    // radians, about body z
  Eigen::Matrix3d Rotation() const;
  Eigen::Matrix3d BodyFromCamera() const { return Rotation() * BodyFromCameraNominal(); }
  static Boresight FromRotation(const Eigen::Matrix3d& body_from_camera_true_times_nominal_inverse);
};

double DegToRad(double deg);
double RadToDeg(double rad);

}  // namespace wami

#include "wami/sensor/attitude.h"

#include <cmath>
#include <numbers>

namespace wami {

double DegToRad(double deg) { return deg * std::numbers::pi / 180.0; }
double RadToDeg(double rad) { return rad * 180.0 / std::numbers::pi; }

namespace {
Eigen::Matrix3d ZyxRotation(double z, double y, double x) {
  return (Eigen::AngleAxisd(z, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(y, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(x, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// (z, y, x) angles of a Z-Y-X rotation matrix.
Eigen::Vector3d ZyxAngles(const Eigen::Matrix3d& r) {
  const double sy = std::clamp(-r(2, 0), -1.0, 1.0);
  const double y = std::asin(sy);
  if (std::abs(sy) > 1.0 - 1e-12) {
    // Gimbal lock: only z - x (or z + x) is defined; put it all in z.
    const double z = std::atan2(-r(0, 1), r(1, 1));
    return {z, y, 0.0};
  }
  return {std::atan2(r(1, 0), r(0, 0)), y, std::atan2(r(2, 1), r(2, 2))};
}
}  // namespace

Eigen::Matrix3d NedFromBody(const YawPitchRoll& ypr) { return ZyxRotation(ypr.yaw, ypr.pitch, ypr.roll); }

YawPitchRoll YawPitchRollFromNedFromBody(const Eigen::Matrix3d& ned_from_body) {
  const Eigen::Vector3d a = ZyxAngles(ned_from_body);
  return {a[0], a[1], a[2]};
}

Eigen::Matrix3d EnuFromNed() {
  Eigen::Matrix3d m;
  m << 0, 1, 0, 1, 0, 0, 0, 0, -1;
  return m;
}

Eigen::Matrix3d BodyFromCameraNominal() {
  Eigen::Matrix3d m;
  // Columns: camera x, y, z axes expressed in the body frame.
  m.col(0) = Eigen::Vector3d(0, 1, 0);
  m.col(1) = Eigen::Vector3d(-1, 0, 0);
  m.col(2) = Eigen::Vector3d(0, 0, 1);
  return m;
}

Eigen::Matrix3d Boresight::Rotation() const { return ZyxRotation(yaw, pitch, roll); }

Boresight Boresight::FromRotation(const Eigen::Matrix3d& r) {
  const Eigen::Vector3d a = ZyxAngles(r);
  Boresight b;
  b.yaw = a[0];
  b.pitch = a[1];
  b.roll = a[2];
  return b;
}

}  // namespace wami

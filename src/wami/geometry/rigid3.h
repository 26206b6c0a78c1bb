// Rigid and similarity transforms as value types.
//
// Naming follows the frames they connect: `b_from_a` maps coordinates in frame a to frame b, so
// compositions read right to left and cancel visibly: cam_from_world = cam_from_body * body_from_world.
// Units: metres, radians (docs/conventions.md).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <ostream>

namespace wami {

struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& r, const Eigen::Vector3d& t) : rotation(r.normalized()), translation(t) {}
  Rigid3d(const Eigen::Matrix3d& r, const Eigen::Vector3d& t) : rotation(Eigen::Quaterniond(r).normalized()), translation(t) {}

  Eigen::Matrix3d RotationMatrix() const { return rotation.toRotationMatrix(); }
  Eigen::Matrix4d ToMatrix4() const;
  Eigen::Matrix<double, 3, 4> ToMatrix3x4() const;
  Rigid3d Inverse() const;

  // Applies the transform to a point.
  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const { return rotation * x + translation; }
  // Composition: (c_from_b * b_from_a) = c_from_a.
  Rigid3d operator*(const Rigid3d& b_from_a) const;
};

struct Sim3d {
  double scale = 1.0;
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Sim3d() = default;
  Sim3d(double s, const Eigen::Quaterniond& r, const Eigen::Vector3d& t)
      : scale(s), rotation(r.normalized()), translation(t) {}
  explicit Sim3d(const Rigid3d& rigid) : rotation(rigid.rotation), translation(rigid.translation) {}

  Eigen::Matrix4d ToMatrix4() const;
  // Throws std::invalid_argument unless the 3x3 block is a positive scale times a rotation.
  static Sim3d FromMatrix4(const Eigen::Matrix4d& m);
  Sim3d Inverse() const;

  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const { return scale * (rotation * x) + translation; }
  Sim3d operator*(const Sim3d& b_from_a) const;

  // Umeyama least-squares similarity `dst_from_src` with dst ~ s R src + t. Needs >= 3 non-collinear
  // points; `estimate_scale` false gives the rigid solution.
  static Sim3d Align(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool estimate_scale = true);
};

// Rotation matrix of an angle-axis vector (angle = its norm, radians); identity for the zero vector.
Eigen::Matrix3d RotationFromAngleAxis(const Eigen::Vector3d& angle_axis);

// Angle in radians of the rotation taking a to b.
double RotationAngle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);

std::ostream& operator<<(std::ostream& os, const Rigid3d& t);
std::ostream& operator<<(std::ostream& os, const Sim3d& t);

}  // namespace wami

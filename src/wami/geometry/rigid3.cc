#include "wami/geometry/rigid3.h"

#include <Eigen/SVD>
#include <cmath>
#include <stdexcept>

namespace wami {

Eigen::Matrix4d Rigid3d::ToMatrix4() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = RotationMatrix();
  m.topRightCorner<3, 1>() = translation;
  return m;
}

Eigen::Matrix<double, 3, 4> Rigid3d::ToMatrix3x4() const { return ToMatrix4().topRows<3>(); }

Rigid3d Rigid3d::Inverse() const {
  const Eigen::Quaterniond inv = rotation.conjugate();
  return Rigid3d(inv, -(inv * translation));
}

Rigid3d Rigid3d::operator*(const Rigid3d& b_from_a) const {
  return Rigid3d(rotation * b_from_a.rotation, rotation * b_from_a.translation + translation);
}

Eigen::Matrix4d Sim3d::ToMatrix4() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = scale * rotation.toRotationMatrix();
  m.topRightCorner<3, 1>() = translation;
  return m;
}

Sim3d Sim3d::FromMatrix4(const Eigen::Matrix4d& m) {
  const Eigen::Matrix3d sr = m.topLeftCorner<3, 3>();
  const double det = sr.determinant();
  if (!(det > 0) || !m.allFinite()) throw std::invalid_argument("matrix is not a similarity (det <= 0)");
  const double s = std::cbrt(det);
  const Eigen::Matrix3d r = sr / s;
  if ((r * r.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6)
    throw std::invalid_argument("matrix is not a similarity (3x3 block is not a scaled rotation)");
  if ((m.bottomRows<1>() - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-12)
    throw std::invalid_argument("matrix is not a similarity (last row is not 0 0 0 1)");
  return Sim3d(s, Eigen::Quaterniond(r), m.topRightCorner<3, 1>());
}

Sim3d Sim3d::Inverse() const {
  const Eigen::Quaterniond inv = rotation.conjugate();
  return Sim3d(1.0 / scale, inv, -(inv * translation) / scale);
}

Sim3d Sim3d::operator*(const Sim3d& b_from_a) const {
  return Sim3d(scale * b_from_a.scale, rotation * b_from_a.rotation,
               scale * (rotation * b_from_a.translation) + translation);
}

Sim3d Sim3d::Align(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool estimate_scale) {
  if (src.cols() != dst.cols() || src.cols() < 3) throw std::invalid_argument("Sim3d::Align needs >= 3 pairs");
  const Eigen::Matrix4d m = Eigen::umeyama(src, dst, estimate_scale);
  return FromMatrix4(m);
}

Eigen::Matrix3d RotationFromAngleAxis(const Eigen::Vector3d& w) {
  const double angle = w.norm();
  if (angle < 1e-15) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

double RotationAngle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return a.angularDistance(b);
}

std::ostream& operator<<(std::ostream& os, const Rigid3d& t) {
  const auto& q = t.rotation;
  return os << "Rigid3d(q=[" << q.w() << ", " << q.x() << ", " << q.y() << ", " << q.z() << "], t=["
            << t.translation.transpose() << "])";
}

std::ostream& operator<<(std::ostream& os, const Sim3d& t) {
  const auto& q = t.rotation;
  return os << "Sim3d(s=" << t.scale << ", q=[" << q.w() << ", " << q.x() << ", " << q.y() << ", " << q.z()
            << "], t=[" << t.translation.transpose() << "])";
}

}  // namespace wami

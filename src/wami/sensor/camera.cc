#include "wami/sensor/camera.h"

#include <Eigen/LU>

#include "wami/core/error.h"

namespace wami {

Camera Camera::Pinhole(int width, int height, double focal_px, double cx, double cy) {
  Camera c;
  c.width = width;
  c.height = height;
  c.params[camera_param::kFx] = focal_px;
  c.params[camera_param::kFy] = focal_px;
  c.params[camera_param::kCx] = cx;
  c.params[camera_param::kCy] = cy;
  return c;
}

std::optional<Eigen::Vector2d> Camera::Project(const Eigen::Vector3d& p_cam) const {
  if (!(p_cam.z() > 0)) return std::nullopt;
  Eigen::Vector2d pixel;
  ProjectToPixel(params.data(), p_cam.data(), pixel.data());
  return pixel;
}

Eigen::Vector2d Camera::UndistortNormalized(const Eigen::Vector2d& distorted) const {
  using namespace camera_param;
  const double k1 = params[kK1], k2 = params[kK2], k3 = params[kK3], p1 = params[kP1], p2 = params[kP2];
  Eigen::Vector2d x = distorted;  // the undistorted point is close to the distorted one
  for (int iter = 0; iter < 100; ++iter) {
    double xd, yd;
    DistortNormalized(params.data(), x.x(), x.y(), &xd, &yd);
    const Eigen::Vector2d residual(xd - distorted.x(), yd - distorted.y());
    if (residual.squaredNorm() < 1e-28) break;
    // Jacobian of DistortNormalized at x.
    const double u = x.x(), v = x.y();
    const double r2 = u * u + v * v;
    const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double dradial_dr2 = k1 + r2 * (2 * k2 + 3 * r2 * k3);
    Eigen::Matrix2d j;
    j(0, 0) = radial + 2 * u * u * dradial_dr2 + 2 * p1 * v + 6 * p2 * u;
    j(0, 1) = 2 * u * v * dradial_dr2 + 2 * p1 * u + 2 * p2 * v;
    j(1, 0) = 2 * u * v * dradial_dr2 + 2 * p1 * u + 2 * p2 * v;
    j(1, 1) = radial + 2 * v * v * dradial_dr2 + 6 * p1 * v + 2 * p2 * u;
    const double det = j.determinant();
    if (!(std::abs(det) > 1e-12)) break;  // distortion not invertible here
    Eigen::Vector2d step = j.inverse() * residual;
    // Damp very large steps; they only occur far outside a sane field of view.
    const double max_step = 0.5 * std::max(1.0, x.norm());
    if (step.norm() > max_step) step *= max_step / step.norm();
    x -= step;
  }
  return x;
}

Eigen::Vector3d Camera::Unproject(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d distorted((pixel.x() - cx()) / fx(), (pixel.y() - cy()) / fy());
  const Eigen::Vector2d x = UndistortNormalized(distorted);
  return Eigen::Vector3d(x.x(), x.y(), 1.0).normalized();
}

bool Camera::InImage(const Eigen::Vector2d& pixel, double margin) const {
  return pixel.x() >= -0.5 - margin && pixel.y() >= -0.5 - margin && pixel.x() <= width - 0.5 + margin &&
         pixel.y() <= height - 0.5 + margin;
}

void Camera::Check(const std::string& where) const {
  if (width <= 0 || height <= 0)
    throw Error(where + ": camera size must be positive, got " + std::to_string(width) + " x " +
                std::to_string(height));
  for (double p : params)
    if (!std::isfinite(p)) throw Error(where + ": camera parameters must be finite");
  if (!(fx() > 0) || !(fy() > 0)) throw Error(where + ": focal lengths fx, fy must be > 0");
  if (!(pixel_pitch_m >= 0)) throw Error(where + ": pixel_pitch_m must be >= 0");
}

}  // namespace wami

#include "wami/sensor/stare.h"

#include <cmath>

namespace wami {

std::optional<Eigen::Vector3d> AimPoint(const Rigid3d& cam_from_world, double ground_z) {
  const Eigen::Matrix3d world_from_camera = cam_from_world.RotationMatrix().transpose();
  const Eigen::Vector3d centre = -(world_from_camera * cam_from_world.translation);
  const Eigen::Vector3d axis = world_from_camera.col(2);
  if (axis.z() > -1e-6) return std::nullopt;
  return centre + axis * ((ground_z - centre.z()) / axis.z());
}

namespace {
double Spread(const std::vector<Rigid3d>& cams, double ground_z) {
  std::vector<Eigen::Vector2d> points;
  for (const Rigid3d& c : cams) {
    const auto p = AimPoint(c, ground_z);
    if (!p) return std::numeric_limits<double>::infinity();
    points.push_back(p->head<2>());
  }
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : points) mean += p;
  mean /= double(points.size());
  double sum = 0;
  for (const auto& p : points) sum += (p - mean).squaredNorm();
  return std::sqrt(sum / double(points.size()));
}
}  // namespace

StareFit FitStareGround(const std::vector<Rigid3d>& cams, double z_lo, double z_hi) {
  StareFit fit;
  if (cams.empty() || !(z_lo <= z_hi)) return fit;
  for (double z = z_lo; z <= z_hi; z += 20) {
    const double s = Spread(cams, z);
    if (s < fit.spread_m) fit.spread_m = s, fit.ground_z = z;
  }
  const double centre = fit.ground_z;
  for (double z = std::max(z_lo, centre - 20); z <= std::min(z_hi, centre + 20); z += 1) {
    const double s = Spread(cams, z);
    if (s < fit.spread_m) fit.spread_m = s, fit.ground_z = z;
  }
  return fit;
}

}  // namespace wami

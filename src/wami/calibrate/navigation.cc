#include "wami/calibrate/navigation.h"

namespace wami {

Rigid3d CamFromWorldFromNavigation(const GpsInsRecord& nav, const Eigen::Matrix3d& body_from_camera,
                                   const ProjectedCrs& crs, const Eigen::Vector3d& origin) {
  const Eigen::Matrix3d world_from_camera =
      crs.GridFromEnu(nav.position) * EnuFromNed() * NedFromBody(nav.attitude) * body_from_camera;
  const Eigen::Vector3d centre = crs.ProjectedFromGeodetic(nav.position) - origin;
  return Rigid3d(Eigen::Matrix3d(world_from_camera.transpose()), -world_from_camera.transpose() * centre);
}

std::optional<Eigen::Vector3d> AimPoint(const Rigid3d& cam_from_world, double ground_z) {
  const Eigen::Matrix3d world_from_camera = cam_from_world.RotationMatrix().transpose();
  const Eigen::Vector3d centre = -(world_from_camera * cam_from_world.translation);
  const Eigen::Vector3d axis = world_from_camera.col(2);
  if (axis.z() > -1e-6) return std::nullopt;
  return centre + axis * ((ground_z - centre.z()) / axis.z());
}

}  // namespace wami

#include "wami/calibrate/navigation.h"

#include <cmath>

namespace wami {

Eigen::Matrix3d WorldFromBodyIns(const GpsInsRecord& nav, const ProjectedCrs& crs) {
  return crs.GridFromEnu(nav.position) * EnuFromNed() * NedFromBody(nav.attitude);
}

Rigid3d CamFromWorldFromNavigation(const GpsInsRecord& nav, const Eigen::Matrix3d& body_from_camera,
                                   const ProjectedCrs& crs, const Eigen::Vector3d& origin) {
  const Eigen::Matrix3d world_from_camera = WorldFromBodyIns(nav, crs) * body_from_camera;
  const Eigen::Vector3d centre = crs.ProjectedFromGeodetic(nav.position) - origin;
  return Rigid3d(Eigen::Matrix3d(world_from_camera.transpose()), -world_from_camera.transpose() * centre);
}

}  // namespace wami

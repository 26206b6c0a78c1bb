// Cameras from navigation metadata: the GPS position and INS attitude of a frame, through the camera's
// mount, into the dataset's world frame (projected CRS minus origin).
//
//   world_from_camera = GridFromEnu(g) * EnuFromNed() * NedFromBody(ypr) * body_from_camera
//   camera centre     = crs.ProjectedFromGeodetic(g) - origin
// (docs/conventions.md). The GPS antenna is taken to be at the camera (no lever arm).
#pragma once

#include <Eigen/Core>
#include <limits>
#include <optional>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/scene/dataset.h"
#include "wami/sensor/geodesy.h"
#include "wami/sensor/stare.h"

namespace wami {

// The airframe's orientation in the world (grid) frame from its INS attitude: GridFromEnu * EnuFromNed *
// NedFromBody.
Eigen::Matrix3d WorldFromBodyIns(const GpsInsRecord& nav, const ProjectedCrs& crs);

Rigid3d CamFromWorldFromNavigation(const GpsInsRecord& nav, const Eigen::Matrix3d& body_from_camera,
                                   const ProjectedCrs& crs, const Eigen::Vector3d& origin);

}  // namespace wami

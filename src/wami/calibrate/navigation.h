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

namespace wami {

Rigid3d CamFromWorldFromNavigation(const GpsInsRecord& nav, const Eigen::Matrix3d& body_from_camera,
                                   const ProjectedCrs& crs, const Eigen::Vector3d& origin);

// The point where a camera's optical axis meets the horizontal plane z = ground_z (world frame), or
// nullopt when the axis does not point down.
std::optional<Eigen::Vector3d> AimPoint(const Rigid3d& cam_from_world, double ground_z);

// Persistent surveillance stares at one place: the ground plane height (searched over [z_lo, z_hi]) on
// which the cameras' aim points cluster tightest, and that cluster's RMS radius (metres; infinity when
// some axis does not point down).
struct StareFit {
  double ground_z = 0;
  double spread_m = std::numeric_limits<double>::infinity();
};
StareFit FitStareGround(const std::vector<Rigid3d>& cams_from_world, double z_lo, double z_hi);

}  // namespace wami

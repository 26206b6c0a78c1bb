// Where a staring camera looks: aim points on a horizontal ground plane and the plane on which an
// orbit's aim points cluster. World frame: the dataset's (CRS - origin), metres, z up.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <optional>
#include <vector>

#include "wami/geometry/rigid3.h"

namespace wami {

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

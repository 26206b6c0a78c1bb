// The aircraft and its camera: orbit, true camera poses, and the GPS/INS metadata a real collection
// would carry (with white noise, bias and drift), kept apart from the truth.
//
// Frames: world = the dataset's projected CRS minus its origin (x east, y north, z up), treated as a
// Cartesian frame; the INS attitude is relative to true north and the local vertical at the aircraft
// (docs/conventions.md), converted with ProjectedCrs::GridFromEnu.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/scene/dataset.h"
#include "wami/sensor/attitude.h"
#include "wami/sensor/camera.h"
#include "wami/sensor/geodesy.h"
#include "wami/simulate/sim_options.h"

namespace wami::sim {

struct FrameTruth {
  double time_s = 0;
  Rigid3d cam_from_world;
  Eigen::Vector3d camera_centre = Eigen::Vector3d::Zero();  // world frame
  Eigen::Vector3d aim_point = Eigen::Vector3d::Zero();      // world frame
  YawPitchRoll attitude;                                    // true airframe attitude
  GpsInsRecord reported;                                    // what the metadata says
  Eigen::Vector3d gps_error_enu_m = Eigen::Vector3d::Zero();  // reported - true
  Eigen::Vector3d ins_error_rad = Eigen::Vector3d::Zero();    // reported - true: yaw, pitch, roll
  double gain = 1, offset_dn = 0;                             // radiometric drift of this frame
};

struct Platform {
  Camera true_camera, nominal_camera;
  Boresight nominal_mount;                // written into the metadata
  Eigen::Matrix3d body_from_camera_true;  // nominal mount with the boresight error
  Boresight boresight_error;              // true misalignment on top of the nominal mount
  std::vector<FrameTruth> frames;
};

// `world_origin`: CRS coordinates of the world frame's origin; `ground_z`: the scene's mean ground
// height (world z); `aim`: the scene centre the camera looks at.
Platform SimulatePlatform(const SimulateOptions& options, const ProjectedCrs& crs, const Eigen::Vector3d& world_origin,
                          const Eigen::Vector3d& aim, std::uint64_t seed);

}  // namespace wami::sim

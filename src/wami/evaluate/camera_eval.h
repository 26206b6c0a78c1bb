// Calibrated cameras against simulator truth (evaluation only): camera centre and attitude errors, the
// intrinsics and boresight against the true ones, and the relative registration error: truth points
// projected through the estimated cameras (after the best 7-DOF alignment of the estimated frame to the
// true one, from the camera centres) against their projection through the true cameras, in pixels.
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <vector>

#include "wami/evaluate/lidar_to_mesh.h"
#include "wami/geometry/rigid3.h"
#include "wami/io/cameras_io.h"
#include "wami/scene/dataset.h"

namespace wami {

struct CameraAccuracy {
  std::size_t frames = 0;
  DistanceSummary centre_error_m;          // |estimated - true centre|, as the files hold them
  DistanceSummary centre_error_aligned_m;  // the same after the best similarity
  Sim3d true_from_estimated;               // that similarity (CRS units)
  DistanceSummary attitude_error_deg;      // rotation angle between estimated and true orientation
  DistanceSummary relative_registration_px;  // per projected point and frame, after the alignment that best explains the images
  DistanceSummary relative_registration_centres_px;  // the same after the centres' similarity
  Sim3d true_from_estimated_images;        // that best alignment
  std::vector<std::pair<std::int64_t, double>> frame_registration_px;  // per frame: (id, median of its points)
  double focal_error_fraction = 0;         // estimated / true - 1
  Eigen::Vector2d principal_point_error_px = Eigen::Vector2d::Zero();
  double k1_error = 0, k2_error = 0;
  std::optional<double> boresight_error_deg;
  // Where pixels point rather than how the parameters split: a principal point held at the image centre
  // turns the mount by the same angle (in a ~10 deg field of view the two cannot be told apart), and a
  // constant INS error is a mount error no single collection can separate from the true mount.
  DistanceSummary pointing_error_deg;              // per frame: RMS angle between the world rays of a pixel grid, estimated vs true
  std::optional<double> boresight_pointing_deg;    // the rotation best aligning the body-frame rays of that grid (mount and intrinsics)
  std::optional<double> boresight_vs_ins_deg;      // the same against the mount the true cameras have relative to the INS record (its mean over the frames)
  std::optional<double> ins_constant_error_deg;    // how far that mount lies from the true one: the collection's mean INS error
  nlohmann::ordered_json ToJson() const;
};

// `truth_points`: CRS coordinates of points on the true surface (e.g. truth mesh vertices). Frames in
// only one of the sets are ignored; throws wami::Error when fewer than 3 frames are shared.
// `estimated_mount` / `true_mount`: body_from_camera of each, when known (for the boresight).
// `world_from_body_ins`: per frame id, the airframe's attitude as its INS recorded it (world frame of the
// camera sets), for the mount relative to the INS.
CameraAccuracy EvaluateCameras(const CameraSet& estimated, const CameraSet& truth, const std::vector<Eigen::Vector3d>& truth_points,
                               const std::optional<Eigen::Matrix3d>& estimated_mount = std::nullopt,
                               const std::optional<Eigen::Matrix3d>& true_mount = std::nullopt,
                               const std::map<std::int64_t, Eigen::Matrix3d>& world_from_body_ins = {});

// Points on the true surface for EvaluateCameras: every n-th vertex (about 3000) of the truth mesh beside
// a simulator truth file (truth/mesh.ply next to truth/truth.json); empty where there is none.
std::vector<Eigen::Vector3d> TruthSurfacePoints(const std::filesystem::path& truth_cameras);

// The frame the calibrated imagery puts everything in, against the true one: the 7-DOF alignment
// (true <- estimated, CRS units) that best explains the images, as EvaluateCameras finds it. A model made
// from those cameras lies in this frame up to its own errors, so this is what a georegistration of it
// (and of the cameras with it) should recover.
Sim3d TrueFromCalibratedFrame(const std::filesystem::path& cameras, const std::filesystem::path& truth_cameras);

// Camera centres against the dataset's GPS fixes (real collections have no truth; the GPS is what a
// calibration must stay consistent with, to within its noise). Frames matched by id; GPS projected into
// the dataset's CRS. The mean offset is what the imagery moved the whole collection by (GPS bias, and
// for a free network such as COLMAP's, meaningless); the spread about it and after the best similarity
// are comparable across tools.
struct GpsAgreement {
  std::size_t frames = 0;
  Eigen::Vector3d mean_offset_m = Eigen::Vector3d::Zero();  // mean of centre - GPS, CRS axes
  DistanceSummary about_mean_m;       // |centre - GPS - mean offset|
  DistanceSummary after_similarity_m; // |S(centre) - GPS| after the best similarity S
  Sim3d gps_from_estimated;           // S (CRS units)
  std::vector<std::pair<std::int64_t, Eigen::Vector3d>> per_frame;  // (id, centre - GPS - mean offset), m
  nlohmann::ordered_json ToJson() const;
};
// Throws wami::Error when fewer than 3 frames have both a camera and a GPS fix.
GpsAgreement EvaluateCentresAgainstGps(const CameraSet& estimated, const Dataset& dataset);

}  // namespace wami

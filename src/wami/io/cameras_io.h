// Camera files of the peers: KRTD (MAP-Tk / TeleSculptor) and AFRL POS records (GPS/INS metadata).
//
// KRTD: K (3x3 intrinsics, pixels), R (3x3 rotation, world -> camera), t (3, camera = R * world + t),
// then distortion coefficients (OpenCV order k1 k2 p1 p2 k3...); frames as in camera.h.
// POS: one comma-separated record per frame: yaw, pitch, roll (degrees), latitude, longitude (degrees),
// altitude (units as the sensor wrote them; CLIF's are feet), GPS seconds of week, GPS week, then
// further INS fields (kept raw).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/scene/dataset.h"
#include "wami/sensor/camera.h"

namespace wami {

struct KrtdCamera {
  Camera intrinsics;  // width/height unknown in KRTD: 0
  Rigid3d cam_from_world;
};
KrtdCamera ReadKrtd(const std::filesystem::path& path);
void WriteKrtd(const std::filesystem::path& path, const Camera& intrinsics, const Rigid3d& cam_from_world);

struct PosRecord {
  double yaw_deg = 0, pitch_deg = 0, roll_deg = 0;
  double lat_deg = 0, lon_deg = 0;
  double altitude_raw = 0;  // as written (feet for CLIF)
  double gps_seconds_of_week = 0;
  int gps_week = 0;
  std::vector<double> extra;  // further fields, as written
  std::string source;         // leading tag some tools write ("MAPTK"); empty for AFRL's own records
};
PosRecord ReadPos(const std::filesystem::path& path);

// A 3D point of a COLMAP model and the images that see it.
struct ColmapPoint {
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();  // the caller's world frame, as the images' poses
  std::array<std::uint8_t, 3> rgb = {128, 128, 128};
  double error_px = 0;                            // its mean reprojection error
  std::vector<std::pair<int, Eigen::Vector2d>> track;  // (index into the images, pixel with centres at integers)
};

// COLMAP text model (cameras.txt with one OPENCV camera, images.txt with each image's 2D points,
// points3D.txt with the points and their tracks; both lists empty without `points`) in `folder`:
// COLMAP and its readers load it. Pixel centres shift by +0.5 (COLMAP's convention); the world frame
// is the caller's, stated in `world_comment` at the top of images.txt.
void WriteColmapText(const std::filesystem::path& folder, const Camera& camera,
                     const std::vector<std::pair<std::string, Rigid3d>>& images, const std::string& world_comment,
                     const std::vector<ColmapPoint>& points = {});

// JSON forms used by truth and camera files: {"rotation_wxyz": [4], "translation": [3]} and
// {"model": "OPENCV+k3", "width", "height", "params": [9], "params_names", "pixel_pitch_m"}.
nlohmann::ordered_json PoseToJson(const Rigid3d& cam_from_world);
// The inverse of PoseToJson (json or ordered_json); nlohmann's exceptions on a malformed value.
template <class Json>
Rigid3d PoseFromJson(const Json& j) {
  const auto& q = j.at("rotation_wxyz");
  const auto& t = j.at("translation");
  return Rigid3d(Eigen::Quaterniond(q.at(0).template get<double>(), q.at(1).template get<double>(),
                                    q.at(2).template get<double>(), q.at(3).template get<double>()),
                 Eigen::Vector3d(t.at(0).template get<double>(), t.at(1).template get<double>(), t.at(2).template get<double>()));
}
// A 3 x 3 matrix stored as three rows.
template <class Json>
Eigen::Matrix3d Matrix3FromJson(const Json& j) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = j.at(r).at(c).template get<double>();
  return m;
}
nlohmann::ordered_json CameraToJson(const Camera& camera);
// The inverse of CameraToJson; throws wami::Error naming `where` on a malformed or unusable camera.
Camera CameraFromJson(const nlohmann::json& j, const std::string& where);

// Calibrated cameras of a collection: `wami calibrate`'s cameras.json (schema "wami.cameras" v1), also
// the shape of the simulator's truth/truth.json (there the camera is under "camera").
struct CameraSet {
  Camera intrinsics;
  std::map<std::int64_t, Rigid3d> cam_from_world;  // frame id -> pose, world = CRS - origin
  std::string crs;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  std::optional<double> terrain_z;  // median height of calibration's tie points (world z), when known

  // A pose of this set re-expressed for a world frame at another origin (world' = CRS - `world_origin`),
  // e.g. a texture model's.
  Rigid3d InWorldAt(const Rigid3d& pose, const Eigen::Vector3d& world_origin) const {
    Rigid3d out = pose;
    out.translation += pose.RotationMatrix() * (world_origin - origin);
    return out;
  }
};
// Throws FileError naming the file and what is wrong.
CameraSet ReadCameraSet(const std::filesystem::path& path);

struct FrameWithCamera {
  std::size_t index = 0;  // into dataset.frames
  Rigid3d cam_from_world;
};
// The frames `cameras` hold a pose for, in collection order. When some have none, the warning "N of M
// frames have no camera and are skipped" is appended to *warnings and logged under `stage`; their
// indices go to *missing when given.
std::vector<FrameWithCamera> FramesWithCameras(const Dataset& dataset, const CameraSet& cameras, const std::string& stage,
                                               std::vector<std::string>* warnings, std::vector<std::size_t>* missing = nullptr);

}  // namespace wami

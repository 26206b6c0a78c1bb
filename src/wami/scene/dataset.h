// A WAMI collection as every stage sees it: frames (image, time, GPS/INS record), cameras (nominal
// intrinsics and mount), the CRS of its products, and where each product lives. Serialised as
// `dataset.json`, documented in docs/dataset.md (schema "wami.dataset", version 1).
//
// Units inside: metres and radians; the JSON file stores angles in degrees in fields named *_deg.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "wami/sensor/attitude.h"
#include "wami/sensor/camera.h"
#include "wami/sensor/geodesy.h"

namespace wami {

inline constexpr int kDatasetSchemaVersion = 1;

// Navigation solution for one frame, as a real collection carries it: WGS84 position of the sensor and
// the INS attitude of the airframe, with the 1-sigma accuracies the metadata claims (0 = unknown).
struct GpsInsRecord {
  Geodetic position;                                   // radians, metres above WGS84 ellipsoid
  YawPitchRoll attitude;                               // radians, INS convention (attitude.h)
  Eigen::Vector3d position_sigma_m = Eigen::Vector3d::Zero();   // east, north, up
  Eigen::Vector3d attitude_sigma_rad = Eigen::Vector3d::Zero(); // yaw, pitch, roll
};

struct FrameRecord {
  std::int64_t id = 0;
  std::string image;  // path relative to the dataset folder
  double time_s = 0;  // seconds, any epoch, increasing along the collection
  int camera_id = 0;
  std::optional<GpsInsRecord> gps_ins;
};

struct CameraRecord {
  int id = 0;
  std::string name;
  Camera intrinsics;   // nominal (from the metadata), not truth
  Boresight mount;     // nominal sensor-to-airframe boresight (radians)
};

struct Dataset {
  std::string name;
  std::string description;
  std::string crs;  // projected CRS of the products: "EPSG:32617" or a WKT
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // products' local coordinates = CRS coordinates - origin
  std::vector<CameraRecord> cameras;
  std::vector<FrameRecord> frames;
  std::map<std::string, std::string> products;  // role ("lidar", "ortho", "truth", ...) -> relative path

  std::filesystem::path root;  // folder holding dataset.json; set by the reader, not serialised

  const CameraRecord* FindCamera(int id) const;
  std::filesystem::path Resolve(const std::string& relative) const { return root / relative; }
};

}  // namespace wami

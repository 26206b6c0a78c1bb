// Depth maps on disk: `frame_N.tif` (float32 bands depth, le90, ce90, depth_lo, depth_hi, depth_std,
// metres, -9999 nodata, not georeferenced) beside `frame_N.json` (schema "wami.depth_map" v1: frame id,
// size, the pinhole K of the depth map's pixels, cam_from_world in the dataset's world frame = CRS minus
// `world_origin`, CRS units). A GIS opens the TIFF; the JSON makes each map usable without the run.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <opencv2/core.hpp>
#include <string>

#include "wami/reconstruct/depth_filter.h"

namespace wami {

// Writes `<folder>/frame_<id>.tif` then its `.json` (each through a temporary name), and the picture
// `frame_<id>.png`.
void WriteDepthMap(const std::filesystem::path& folder, const DepthMap& map, const Eigen::Vector3d& world_origin,
                   const std::string& crs_wkt);

// A picture for people: the posterior's mode (red near, blue far; black where the filter has no
// estimate) beside its LE90 (Turbo, 0 .. `le90_max_m`; white beyond), each captioned.
cv::Mat DepthMapPicture(const DepthMap& map, double le90_max_m = 5.0);

struct StoredDepthMap {
  DepthMap map;                     // depth_mean and evidence are not stored: empty
  Eigen::Vector3d world_origin = Eigen::Vector3d::Zero();
  std::string crs_wkt;
};
// Reads a map from its `.tif` or `.json` path; throws wami::FileError naming the file on a missing
// partner, a malformed JSON, or bands that do not match it. Maps written before the uncertainty bands
// (depth and le90 only) are refused with a message saying so.
StoredDepthMap ReadDepthMap(const std::filesystem::path& path);

}  // namespace wami

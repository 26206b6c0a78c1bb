// Per-pixel viewing rays of a camera, tabulated once: the exact (undistorted) normalised direction at
// every pixel corner, bilinearly interpolated inside the pixel. Rendering casts millions of rays per
// frame through the same intrinsics; this avoids a Newton undistortion per ray.
//
// Frames and units: camera frame of camera.h; pixel centres at integer (u, v), corners at half-integers.
// Memory: 8 bytes per pixel corner.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "wami/sensor/camera.h"

namespace wami {

class RayGrid {
 public:
  explicit RayGrid(const Camera& camera);
  // Camera-frame direction (not unit; z = 1) through continuous pixel position (u, v).
  Eigen::Vector3f Direction(float u, float v) const;
  const Camera& camera() const { return camera_; }

 private:
  Camera camera_;
  int stride_ = 0;
  std::vector<Eigen::Vector2f> corners_;
};

}  // namespace wami

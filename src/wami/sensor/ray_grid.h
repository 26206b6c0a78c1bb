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
  // Direction(col, row) at a pixel centre (0 <= col < width, 0 <= row < height), the same numbers,
  // inlined for renderers that cast one ray per pixel.
  Eigen::Vector3f PixelCentreDirection(int col, int row) const {
    const Eigen::Vector2f* p = &corners_[std::size_t(row) * std::size_t(stride_) + std::size_t(col)];
    const Eigen::Vector2f top = p[0] + 0.5f * (p[1] - p[0]);
    const Eigen::Vector2f bottom = p[stride_] + 0.5f * (p[stride_ + 1] - p[stride_]);
    const Eigen::Vector2f xy = top + 0.5f * (bottom - top);
    return {xy.x(), xy.y(), 1.0f};
  }
  const Camera& camera() const { return camera_; }

 private:
  Camera camera_;
  int stride_ = 0;
  std::vector<Eigen::Vector2f> corners_;
};

}  // namespace wami

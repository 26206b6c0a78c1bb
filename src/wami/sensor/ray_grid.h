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
  Eigen::Vector3f PixelCentreDirection(int col, int row) const { return Interpolate(col, row, 0.5f, 0.5f); }
  const Camera& camera() const { return camera_; }

 private:
  // Bilinear between the corners of pixel (col, row), at fraction (fu, fv) from its top-left corner.
  Eigen::Vector3f Interpolate(int col, int row, float fu, float fv) const {
    const Eigen::Vector2f* p = &corners_[std::size_t(row) * std::size_t(stride_) + std::size_t(col)];
    const Eigen::Vector2f top = p[0] + fu * (p[1] - p[0]);
    const Eigen::Vector2f bottom = p[stride_] + fu * (p[stride_ + 1] - p[stride_]);
    const Eigen::Vector2f xy = top + fv * (bottom - top);
    return {xy.x(), xy.y(), 1.0f};
  }

  Camera camera_;
  int stride_ = 0;
  std::vector<Eigen::Vector2f> corners_;
};

}  // namespace wami

#include "wami/sensor/ray_grid.h"

#include <algorithm>

namespace wami {

RayGrid::RayGrid(const Camera& camera) : camera_(camera), stride_(camera.width + 1) {
  corners_.resize(std::size_t(camera.width + 1) * (camera.height + 1));
  for (int r = 0; r <= camera.height; ++r)
    for (int c = 0; c <= camera.width; ++c) {
      const Eigen::Vector3d d = camera.Unproject(Eigen::Vector2d(c - 0.5, r - 0.5));
      corners_[std::size_t(r) * stride_ + c] = Eigen::Vector2f(float(d.x() / d.z()), float(d.y() / d.z()));
    }
}

Eigen::Vector3f RayGrid::Direction(float u, float v) const {
  const float cu = std::clamp(u + 0.5f, 0.0f, float(camera_.width) - 1e-4f);
  const float cv = std::clamp(v + 0.5f, 0.0f, float(camera_.height) - 1e-4f);
  const int c = int(cu), r = int(cv);
  return Interpolate(c, r, cu - float(c), cv - float(r));
}

}  // namespace wami

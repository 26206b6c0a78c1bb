// Image formation by ray casting (Embree): area-sampled radiance with Lambertian shading, sun and sky
// light, cast shadows and specular glints, for perspective cameras (with distortion) and orthographic
// grids; and first-surface heights and classes for DSM, class rasters and LIDAR.
//
// Frames: world (city.h). Radiance is relative: 1 = a white Lambertian surface under full sun at zenith.
#pragma once

#include <tbb/task_arena.h>

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/raycast/ray_scene.h"
#include "wami/sensor/camera.h"
#include "wami/simulate/city.h"

namespace wami::sim {

struct Light {
  Eigen::Vector3f sun = Eigen::Vector3f(0, 0, 1);  // unit vector towards the sun (world frame)
  float sun_irradiance = 1.0f;
  float ambient = 0.3f;
  float glint_gain = 6.0f;
  float glint_exponent = 200.0f;
  bool vegetation_inverted = false;  // reference epoch: another season
  float vegetation_inversion = 0.0f;
  // Sun from azimuth (clockwise from north) and elevation, degrees, in the world (grid) frame.
  static Light FromSun(double azimuth_deg, double elevation_deg, double ambient, double glint_gain,
                       double glint_exponent);
};

// A mesh with its appearance and its BVH.
struct Layer {
  const SceneMesh* mesh = nullptr;
  const RayScene* rays = nullptr;
};

// Undistorted normalised coordinates at every pixel corner of a camera, so that each sample ray costs
// a bilinear lookup instead of a Newton undistortion.
class RayGrid {
 public:
  explicit RayGrid(const Camera& camera);
  // Camera-frame direction (not unit) through continuous pixel position (u, v) (pixel centres at integers).
  Eigen::Vector3f Direction(float u, float v) const;
  const Camera& camera() const { return camera_; }

 private:
  Camera camera_;
  int stride_ = 0;
  std::vector<Eigen::Vector2f> corners_;
};

// What one ray found.
struct Sample {
  float radiance = 0;
  float t = -1;             // ray parameter of the hit (distance for unit directions); -1 on a miss
  std::uint8_t cls = 0;     // SurfaceClass
  std::int32_t mover = -1;  // mover id when it hit the mover layer
  float normal_z = 0;       // up component of the unit surface normal
};

class Renderer {
 public:
  Renderer(const City& city, Layer statics);

  // Mean radiance over n x n jittered samples per pixel of `grid`'s camera at pose `cam_from_world`.
  // `movers` may be null. `seed` drives the sample jitter (the result is independent of thread count).
  cv::Mat RenderPerspective(const RayGrid& grid, const Rigid3d& cam_from_world, const Layer* movers, const Light& light,
                            int samples_per_axis, std::uint64_t seed, tbb::task_arena& arena) const;

  // Orthographic view from above over a north-up grid: pixel (col, row) covers
  // [x0 + col*gsd, x0 + (col+1)*gsd] x [y0 - (row+1)*gsd, y0 - row*gsd]. Radiance (CV_32F), and at each
  // pixel centre the first-surface height (CV_32F) and SurfaceClass (CV_8U).
  struct Ortho {
    cv::Mat radiance, height, cls;
  };
  Ortho RenderOrtho(double x0, double y0, double gsd, int width, int height, const Light& light, int samples_per_axis,
                    std::uint64_t seed, tbb::task_arena& arena) const;

  // Traces up to 16 rays and shades what they hit. Directions need not be unit; Sample::t is in units
  // of the direction's length.
  void TraceBatch(int count, const Eigen::Vector3f* origin, const Eigen::Vector3f* dir, const Layer* movers,
                  const Light& light, Sample* out) const;

  const City& city() const { return city_; }
  const Layer& statics() const { return statics_; }
  float top() const { return top_; }

 private:
  const City& city_;
  Layer statics_;
  float top_ = 0;  // start height of vertical rays: above the highest vertex
};

}  // namespace wami::sim

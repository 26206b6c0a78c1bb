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
#include "wami/sensor/ray_grid.h"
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

// Where on the ground a small layer (the movers) can matter: cells within `dilation` of its triangles.
class Footprint {
 public:
  Footprint() = default;
  Footprint(const SceneMesh& mesh, double dilation_m, double cell_m = 2.0);
  bool Near(float x, float y) const {
    const int c = int(std::floor((x - x0_) * inv_cell_)), r = int(std::floor((y - y0_) * inv_cell_));
    return c >= 0 && r >= 0 && c < width_ && r < height_ && cells_[std::size_t(r) * width_ + c];
  }

 private:
  float x0_ = 0, y0_ = 0, inv_cell_ = 1;
  int width_ = 0, height_ = 0;
  std::vector<std::uint8_t> cells_;
};

// A mesh with its appearance and its BVH; `footprint` (optional) lets rays that end far from the layer
// skip it: a ray can only hit the layer if its first hit on the static scene is near the footprint.
struct Layer {
  const SceneMesh* mesh = nullptr;
  const RayScene* rays = nullptr;
  const Footprint* footprint = nullptr;
};

// The triangles of `mesh` that may cast shadows at sun elevation `sun_elevation_deg`: everything but
// the terrain, unless the sun is so low (< 15 deg) that the terrain's own slopes could shade it.
struct ShadowCasters {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<std::uint32_t, 3>> triangles;
  bool includes_terrain = false;
};
ShadowCasters SelectShadowCasters(const SceneMesh& mesh, double sun_elevation_deg);

// How far (metres) from its footprint an object of `height_m` can cover or shade the ground in this
// view: its height times the flattest cotangent of the frame's corner rays and of the sun, plus a metre.
double ReachOnTheGround(const RayGrid& grid, const Rigid3d& cam_from_world, const Light& light, double height_m);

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
  // `shadow_casters`: the triangles that can cast shadows onto others, used for the shadow rays; null =
  // all of `statics`. Leaving the gently rolling terrain out of it (ShadowCasters) halves the cost of a
  // shadow ray, which otherwise grazes the terrain's BVH for its first few hundred metres.
  Renderer(const City& city, Layer statics, const RayScene* shadow_casters = nullptr);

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
  const RayScene* shadow_casters_ = nullptr;
  float top_ = 0;  // start height of vertical rays: above the highest vertex
};

}  // namespace wami::sim

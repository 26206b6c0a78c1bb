// Rendering of the textured model (Embree ray casting, 16-ray packets over 4 x 4 pixel blocks): expected
// intensity, its spread, range or height, surface normal and a visibility/texel-state mask, to any
// perspective camera (with distortion, through a RayGrid) or to a north-up orthographic grid (true ortho).
//
// Frames and units: world frame = dataset CRS - origin, metres; camera conventions of sensor/camera.h.
// Intensities are in the texture model's photometric scale (grey levels of the first frame it was built
// from, see texture_model.h).
#pragma once

#include <tbb/task_arena.h>

#include <opencv2/core.hpp>

#include "wami/geometry/rigid3.h"
#include "wami/raycast/ray_scene.h"
#include "wami/sensor/ray_grid.h"
#include "wami/texture/texel_atlas.h"
#include "wami/texture/texel_stats.h"

namespace wami {

// What a hit looks up. Both null: geometry only (range/height, normal, mask 1 on a hit). The atlas
// indexes the triangles of the scene it is rendered with: build that scene from the TextureModel's own
// vertices() and faces() (which it reorders), as TexturedModel does.
struct TexturedSurface {
  const TexelAtlas* atlas = nullptr;
  const TexelStats* stats = nullptr;
  const std::vector<std::uint8_t>* skirt = nullptr;  // per face: 1 on the ground skirt (TextureModel::skirt_face_flags); null: none
};

struct RenderLayers {
  bool texture = true;  // expected + spread (needs a TexturedSurface)
  bool normal = true;
  bool quantiles = false;  // q05 + q95 (needs a TexturedSurface)
  bool guessed = true;     // the ground skirt (its texels kTexelGuessed); false: no surface there, as for a true ortho
};

// The products of the model itself (true ortho, pictures): expected and spread, the ground skirt left out.
constexpr RenderLayers kMeshOnlyLayers{true, false, false, false};

struct RenderedView {
  cv::Mat expected;  // CV_32F grey level, NaN where nothing is known
  cv::Mat spread;    // CV_32F robust 1-sigma grey levels, NaN like expected
  cv::Mat q05, q95;  // CV_32F 5 % and 95 % quantiles (layers.quantiles), NaN like expected
  cv::Mat range;     // perspective: CV_32F metres from the camera centre, NaN on a miss
  cv::Mat height;    // orthographic: CV_32F world z of the first surface, NaN on a miss
  cv::Mat normal;    // CV_32FC3 unit world normal facing the viewer, 0 on a miss
  cv::Mat mask;      // CV_8U TexelState of the texel hit (kTexelNoSurface on a miss)
};

// Pixel (u, v) is traced through rays.Direction(u, v), its centre.
RenderedView RenderPerspective(const RayScene& scene, const TexturedSurface& surface, const RayGrid& rays,
                               const Rigid3d& cam_from_world, const RenderLayers& layers, tbb::task_arena& arena);

// North-up grid: pixel (col, row) centred at (x0 + (col + 0.5) gsd, y0 - (row + 0.5) gsd), traced straight
// down from z_top.
struct OrthoGrid {
  double x0 = 0, y0 = 0;  // world coordinates of the top-left corner
  double gsd = 1;         // metres per pixel
  int width = 0, height = 0;
  double z_top = 1e4;     // rays start here (above everything)
};
RenderedView RenderOrtho(const RayScene& scene, const TexturedSurface& surface, const OrthoGrid& grid,
                         const RenderLayers& layers, tbb::task_arena& arena);

}  // namespace wami

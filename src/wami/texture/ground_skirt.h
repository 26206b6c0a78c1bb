// A ground surface beyond a mesh: where the frames see ground that the mesh does not cover (the edges of
// a reconstruction, holes that walls hid from its reference frames), a 2.5D grid of triangles at an
// estimate of the bare ground, so that the texture model can learn those areas too and a frame that
// looks past the reconstruction still gets a prediction there. What the skirt does not model (a
// building beyond the reconstruction) shows as a wide per-texel spread, which the change test tolerates.
//
// Frames: everything in the world frame (CRS - dataset origin), metres; the grid is north-up in x, y.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

namespace wami {

struct GroundSkirtOptions {
  double cell_m = 4;          // skirt grid spacing (two triangles a cell)
  int min_views = 3;          // a cell must lie in this many frames' footprints
  double ground_cell_m = 16;  // the bare-ground estimate's grid: a low quantile of the mesh's heights per cell
  int ground_window = 2;      // ... then the ground level among the cells within this many (buildings up to ~5 cells wide):
  double ground_quantile = 0.25;    // ... a level: this quantile of those cells' lows (pits and noisy edges lie below it)
  double ground_tolerance_m = 1.5;  // ... and the median of the lows within this of the level (roofs' cells lie above)
  double below_m = 0.2;       // the skirt lies this far below the ground estimate, so that the mesh hides it where both are
  double holes_max_m2 = 200;  // also holes inside the mesh's cover up to this area (ground that walls and trees hid
                              // from the reconstruction; larger holes are more often roofs it could not match); 0: none
};

// One frame's view: its centre and the world directions of rays along its image border (any length).
struct SkirtView {
  Eigen::Vector3f centre;
  std::vector<Eigen::Vector3f> border_rays;  // in order around the image (a convex footprint)
};

struct GroundSkirt {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<std::uint32_t, 3>> faces;  // indices into `vertices`, counter-clockwise from above
  double area_m2 = 0;
};

// The skirt of the mesh (`vertices`, `faces`, world frame) under the views' footprints: every grid cell
// that at least `min_views` footprints hold and that lies outside the mesh's cover (reached from the
// grid's border without crossing it) or in a hole of the cover of at most `holes_max_m2`, plus the ring
// of covered cells around those (the mesh lies above the skirt there and hides it, so no gap opens
// between the two). Empty when the mesh covers every seen cell.
GroundSkirt BuildGroundSkirt(const std::vector<Eigen::Vector3f>& vertices,
                             const std::vector<std::array<std::uint32_t, 3>>& faces, const std::vector<SkirtView>& views,
                             const GroundSkirtOptions& options);

}  // namespace wami

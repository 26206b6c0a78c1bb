// Surface products from a fused cloud (paper section 2): a 2.5D height grid at `spacing_m`, its triangular
// mesh (vertices at the cell centres, the diagonal of each quad chosen along the smaller height step, so
// walls become steep facets), a DEM raster with an uncertainty band, and a DTED level 2 tile.
//
// Coordinates: the grid and mesh are in the dataset's world frame (CRS - origin), metres; rasters are
// written in the CRS itself (origin added).
#pragma once

#include <filesystem>
#include <vector>

#include "wami/scene/point_cloud.h"
#include "wami/scene/raster.h"

namespace wami {

struct SurfaceOptions {
  double spacing_m = 1.0;      // mesh vertex and DEM cell spacing
  int min_points = 1;          // points a cell needs to get a height of its own
  int fill_cells = 8;          // holes are filled from their edges up to this many cells in
  double fill_step_m = 1.0;    // a hole by a step takes its lower side: neighbours this far above the lowest count no more
  double upper_quantile = 0.5; // height of a cell: this weighted quantile of its points' heights (0.5: median)
  double cluster_gap_m = 3.0;  // a cell's points split by a vertical gap wider than this hold two surfaces
  double upper_cluster_share = 0.3;  // such a cell takes the upper one when it holds this share of the weight
  template <class V>
  void VisitFields(V& v) {
    v("spacing_m", spacing_m, "mesh vertex and DEM cell spacing, m");
    v("min_points", min_points, "points a cell needs to get a height of its own");
    v("fill_cells", fill_cells, "holes are filled from their edges up to this many cells in");
    v("fill_step_m", fill_step_m, "a hole by a step takes its lower side: neighbours this far above the lowest measured cell nearby count no more, m");
    v("upper_quantile", upper_quantile, "a cell's height: this weighted quantile of its points' heights");
    v("cluster_gap_m", cluster_gap_m, "a cell's points split by a vertical gap wider than this hold two surfaces, m");
    v("upper_cluster_share", upper_cluster_share, "such a cell takes the upper surface when it holds this share of the weight");
  }
  void Check() const;
};

// North-up grid: cell (col, row) covers x in [x0 + col s, x0 + (col + 1) s), y in (y0 - (row + 1) s, y0 - row s].
struct HeightGrid {
  double x0 = 0, y0 = 0, spacing = 1;
  int cols = 0, rows = 0;
  std::vector<float> height;   // NaN: no data
  std::vector<float> le90;     // vertical 90 % error of the cell's height, m (NaN: no data)
  std::vector<std::uint16_t> count;  // points in the cell (0 for filled cells)
  float at(int col, int row) const { return height[std::size_t(row) * cols + col]; }
  Eigen::Vector2d CellCentre(int col, int row) const { return {x0 + (col + 0.5) * spacing, y0 - (row + 0.5) * spacing}; }
};

// Heights from the cloud's points (weights 1 / le90^2 when the cloud has "le90"), then hole filling.
HeightGrid GridCloud(const SurfaceOptions& options, const PointCloud& cloud);
TriangleMesh MeshFromGrid(const HeightGrid& grid);
// The grid as a GeoTIFF-ready raster in the CRS (`origin` added): band "height" (float32, nodata
// -9999) and, when `with_uncertainty`, nothing else: the uncertainty is its own raster (UncertaintyRaster).
Raster DemRaster(const HeightGrid& grid, const Eigen::Vector3d& origin, const std::string& crs_wkt);
Raster UncertaintyRaster(const HeightGrid& grid, const Eigen::Vector3d& origin, const std::string& crs_wkt);
// A DTED level 2 tile (1 arc-second posts, 3601 x 3601, the whole 1 x 1 degree cell holding the DEM's
// centre, void -32767 outside the DEM) sampled from the DEM; heights as in the dataset's CRS (no geoid
// change). Returns the tile's file name (e.g. "n39_w083.dt2"), written into `folder`.
std::string WriteDtedTile(const std::filesystem::path& folder, const HeightGrid& grid, const Eigen::Vector3d& origin,
                          const std::string& crs);

}  // namespace wami

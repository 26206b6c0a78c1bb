// Easting-Northing height grids of a point cloud (paper section 3): per cell the distance-weighted mean
// altitude, the weighted altitude standard deviation, and a mask of the cells with any point within
// DistThresh. Coordinates are metres in a local horizontal frame (the caller subtracts a pivot and
// converts CRS units); rows run north to south like an image, row 0 at the top.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <vector>

namespace wami {

// Cell (col, row) has its centre at (left + (col + 0.5) spacing, top - (row + 0.5) spacing).
struct GridSpec {
  double left = 0, top = 0, spacing = 1;
  int cols = 0, rows = 0;
  std::size_t size() const { return std::size_t(cols) * std::size_t(rows); }
  Eigen::Vector2d Centre(int col, int row) const { return {left + (col + 0.5) * spacing, top - (row + 0.5) * spacing}; }
  // Continuous cell coordinates of a point: (col, row) of the cell whose centre it is at integer values.
  Eigen::Vector2d CellAt(const Eigen::Vector2d& xy) const {
    return {(xy.x() - left) / spacing - 0.5, (top - xy.y()) / spacing - 0.5};
  }
  // The grid of `spacing` whose cell edges lie on multiples of it, covering [lo, hi] (at least one cell).
  static GridSpec Covering(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double spacing);
};

struct AltitudeGrid {
  GridSpec spec;
  std::vector<float> altitude;      // weighted mean altitude, NaN outside the mask
  std::vector<float> altitude_std;  // weighted altitude standard deviation, NaN outside the mask
  std::vector<std::uint8_t> mask;   // 1 where some point lies within the distance threshold
  // Weighted centroid of the cell's points minus its centre (metres): near the data's edge the points
  // sit on one side, and the mean altitude belongs there rather than at the centre.
  std::vector<float> centroid_dx, centroid_dy;
  std::size_t valid = 0;            // cells in the mask
  double CentroidOffset(std::size_t i) const { return std::sqrt(CentroidOffset2(i)); }
  double CentroidOffset2(std::size_t i) const { return double(centroid_dx[i]) * centroid_dx[i] + double(centroid_dy[i]) * centroid_dy[i]; }
  bool In(int col, int row) const { return col >= 0 && row >= 0 && col < spec.cols && row < spec.rows; }
  std::size_t Index(int col, int row) const { return std::size_t(row) * spec.cols + col; }
};

enum class CellWeight {
  kGaussian,  // exp(-d^2 / (2 (DistThresh/2)^2)): smooth in the offset, so the metric is too
  kLinear,    // 1 - d / DistThresh
  kUniform,   // every point within the threshold alike
};

// Points (x, y, z; metres) into `spec`'s cells; each cell takes the points whose horizontal distance
// from its centre is below `dist_thresh`, found through a bucket grid (no scan of all points).
// `threads` 0 = all cores.
AltitudeGrid BuildAltitudeGrid(const std::vector<Eigen::Vector3d>& points, const GridSpec& spec, double dist_thresh,
                           CellWeight weight = CellWeight::kGaussian, int threads = 0);

// The points a LIDAR would see from above: those within `depth` of the highest point of their `cell` x
// `cell` bucket. Drops the wall points a reconstruction from oblique views holds (LIDAR has none), which
// would otherwise pull the mean altitude down along every roof edge.
// The points are first mapped to (p - origin) * scale (e.g. CRS units to local metres), and `cell` and
// `depth` are in the mapped units; the output holds the mapped points, in input order.
std::vector<Eigen::Vector3d> TopSurface(const std::vector<Eigen::Vector3d>& points, double cell, double depth,
                                        const Eigen::Vector3d& origin = Eigen::Vector3d::Zero(), double scale = 1);

// The next pyramid level: 2 x 2 cells into one; altitude the mean of the children in the mask, std
// that of their union (mean child variance plus the variance of the child means), centroid their mean.
AltitudeGrid Downsample(const AltitudeGrid& grid);

}  // namespace wami

// A georeferenced raster: bands of one size, a GDAL-style geo-transform and a CRS.
//
// Geo-transform (GDAL convention): the top-left CORNER of pixel (col, row) is at
//   x = gt[0] + col * gt[1] + row * gt[2],  y = gt[3] + col * gt[4] + row * gt[5],
// so the centre of pixel (col, row) is at (col + 0.5, row + 0.5) in this formula. Coordinates in the
// CRS's units.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace wami {

struct GeoTransform {
  std::array<double, 6> gt = {0, 1, 0, 0, 0, 1};
  // Map coordinates of a continuous raster position (col, row); (0, 0) is the top-left corner.
  Eigen::Vector2d MapFromRaster(double col, double row) const {
    return {gt[0] + col * gt[1] + row * gt[2], gt[3] + col * gt[4] + row * gt[5]};
  }
  // Inverse; throws std::domain_error for a degenerate transform.
  Eigen::Vector2d RasterFromMap(double x, double y) const;
  static GeoTransform NorthUp(double left, double top, double pixel_size) {
    return {{left, pixel_size, 0, top, 0, -pixel_size}};
  }
};

struct Raster {
  std::vector<cv::Mat> bands;                 // each single-channel, height x width, same size and type
  std::optional<GeoTransform> geo_transform;  // absent: not georeferenced
  std::string crs_wkt;                        // empty: unknown
  std::vector<std::optional<double>> nodata;  // per band
  std::vector<std::string> band_names;        // per band, may be empty strings

  int width() const { return bands.empty() ? 0 : bands[0].cols; }
  int height() const { return bands.empty() ? 0 : bands[0].rows; }
  // One band of `type` (CV_32F, CV_8U, ...), filled with `fill`.
  static Raster Make(int width, int height, int type, int band_count = 1, double fill = 0.0);
};

}  // namespace wami

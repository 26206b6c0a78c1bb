// Pictures for people: colour-coded heights, hillshade, and point clouds rasterised from above.
// Inputs in metres; outputs 8-bit BGR images ready for WriteImage (PNG).
#pragma once

#include <opencv2/core.hpp>
#include <optional>

#include "wami/scene/point_cloud.h"
#include "wami/scene/raster.h"

namespace wami {

// Heights (CV_32F, NaN = no data) coloured with the Turbo map between the 2nd and 98th percentiles,
// shaded by a hillshade (sun from the north-west, 45 deg up) when `shade` is set. No data is black.
cv::Mat ColourHeights(const cv::Mat& heights, double gsd_m, bool shade = true);
// Band 0 of a DEM raster (its nodata value left black), coloured and shaded as above at its own cell size.
cv::Mat ColourDem(const Raster& dem);
// Signed values (CV_32F) from blue (-range) through white (0) to red (+range); NaN dark grey.
cv::Mat ColourSigned(const cv::Mat& values, double range);
// Grey hillshade of a height raster (CV_32F), sun from the north-west at 45 deg.
cv::Mat Hillshade(const cv::Mat& heights, double gsd_m);
// The highest point per cell of a north-up grid of `gsd_m` over the cloud's bounds (at most
// `max_side` pixels a side), as heights (CV_32F, NaN where empty); one-cell gaps take the highest
// neighbour, so jittered posts give a closed picture.
cv::Mat RasteriseMaxHeight(const PointCloud& cloud, double gsd_m, int max_side = 4096);

}  // namespace wami

#include "wami/scene/raster.h"

#include <cmath>
#include <stdexcept>

namespace wami {

Eigen::Vector2d GeoTransform::RasterFromMap(double x, double y) const {
  const double det = gt[1] * gt[5] - gt[2] * gt[4];
  if (!(std::abs(det) > 0)) throw std::domain_error("degenerate geo-transform");
  const double dx = x - gt[0], dy = y - gt[3];
  return {(gt[5] * dx - gt[2] * dy) / det, (-gt[4] * dx + gt[1] * dy) / det};
}

Raster Raster::Make(int width, int height, int type, int band_count, double fill) {
  Raster r;
  for (int b = 0; b < band_count; ++b) r.bands.emplace_back(height, width, type, cv::Scalar(fill));
  r.nodata.resize(band_count);
  r.band_names.resize(band_count);
  return r;
}

}  // namespace wami

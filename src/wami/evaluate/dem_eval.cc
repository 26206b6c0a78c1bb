#include "wami/evaluate/dem_eval.h"

#include <cmath>

#include "wami/core/error.h"
#include "wami/evaluate/reconstruction_eval.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace {
// Bilinear height of band 0 at map (x, y); NaN where any of the four pixels is nodata.
double Sample(const Raster& r, const cv::Mat& z, double x, double y) {
  const Eigen::Vector2d u = r.geo_transform->RasterFromMap(x, y) - Eigen::Vector2d(0.5, 0.5);
  const int c0 = int(std::floor(u.x())), r0 = int(std::floor(u.y()));
  if (c0 < 0 || r0 < 0 || c0 + 1 >= z.cols || r0 + 1 >= z.rows) return std::nan("");
  const double fx = u.x() - c0, fy = u.y() - r0;
  const double a = z.at<double>(r0, c0), b = z.at<double>(r0, c0 + 1), c = z.at<double>(r0 + 1, c0), d = z.at<double>(r0 + 1, c0 + 1);
  return (1 - fx) * (1 - fy) * a + fx * (1 - fy) * b + (1 - fx) * fy * c + fx * fy * d;  // NaN propagates
}

cv::Mat HeightsWithNaN(const Raster& r) {
  cv::Mat z;
  r.bands.at(0).convertTo(z, CV_64F);
  if (!r.nodata.empty() && r.nodata[0] && std::isfinite(*r.nodata[0])) z.setTo(std::nan(""), z == *r.nodata[0]);
  return z;
}
}  // namespace

DemAccuracy EvaluateDem(const Raster& dem, const Raster& truth, const Raster* classes, const std::optional<Sim3d>& ref_from_model) {
  if (dem.bands.empty() || !dem.geo_transform || truth.bands.empty() || !truth.geo_transform)
    throw Error("evaluate: the DEM and the truth DSM must be georeferenced rasters");
  CommonCrs(dem.crs_wkt, "DEM", truth.crs_wkt, "truth DSM", "evaluate");
  const cv::Mat zd = HeightsWithNaN(dem), zt = HeightsWithNaN(truth);
  const Sim3d T = ref_from_model.value_or(Sim3d());
  const Sim3d inv = T.Inverse();
  DemAccuracy a;
  cv::Mat err(zt.size(), CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  std::vector<double> abs_all, signed_all;
  std::map<int, std::vector<double>> per;
  for (int row = 0; row < zt.rows; ++row)
    for (int col = 0; col < zt.cols; ++col) {
      const double h = zt.at<double>(row, col);
      if (!std::isfinite(h)) continue;
      const Eigen::Vector2d xy = truth.geo_transform->MapFromRaster(col + 0.5, row + 0.5);
      // Where the registered DEM would be at this position: back into the model frame, sample, forward.
      const Eigen::Vector3d q = inv * Eigen::Vector3d(xy.x(), xy.y(), h);
      const double hm = Sample(dem, zd, q.x(), q.y());
      if (!std::isfinite(hm)) continue;
      const double e = (T * Eigen::Vector3d(q.x(), q.y(), hm)).z() - h;
      err.at<float>(row, col) = float(e);
      abs_all.push_back(std::abs(e));
      signed_all.push_back(e);
      if (classes && !classes->bands.empty() && classes->bands[0].size() == zt.size())
        per[int(classes->bands[0].at<std::uint8_t>(row, col))].push_back(std::abs(e));
    }
  if (abs_all.empty()) throw Error("evaluate: the DEM and the truth DSM do not overlap");
  a.abs_error = SummariseDistances(abs_all);
  a.signed_error = SummariseDistances(signed_all);
  for (auto& [c, v] : per) a.by_class[SurfaceClassName(c)] = SummariseDistances(std::move(v));
  a.error_map.bands = {err};
  a.error_map.band_names = {"dem_minus_truth_m"};
  a.error_map.nodata = {std::numeric_limits<double>::quiet_NaN()};
  a.error_map.geo_transform = truth.geo_transform;
  a.error_map.crs_wkt = truth.crs_wkt;
  return a;
}

nlohmann::ordered_json DemAccuracy::ToJson() const {
  nlohmann::ordered_json j;
  j["abs_error"] = abs_error.ToJson();
  j["signed_error"] = signed_error.ToJson();
  for (const auto& [name, s] : by_class) j["by_class"][name] = s.ToJson();
  return j;
}

}  // namespace wami

// 3D-to-2D registration: the model's true ortho against a reference orthophoto by mutual information.
#include <fmt/format.h>
#include <tbb/task_arena.h>

#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/georegister/georegister.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace {

// Band 0 (or the mean of the bands when `mean_of_bands`) of a north-up raster as a BandGrid in a local
// metre frame about `pivot` (CRS units). Nodata and NaN leave the mask at 0.
BandGrid GridOfRaster(const Raster& r, bool mean_of_bands, const Eigen::Vector2d& pivot, double mpu, const std::string& what) {
  if (!r.geo_transform) throw Error("georegister: the " + what + " is not georeferenced (no geo-transform or world file)");
  const auto& gt = r.geo_transform->gt;
  if (gt[2] != 0 || gt[4] != 0 || !(gt[5] < 0) || !(gt[1] > 0))
    throw Error("georegister: the " + what + " is not a north-up raster (rotated or flipped geo-transform)");
  if (std::abs(gt[1] + gt[5]) > 1e-6 * gt[1]) throw Error("georegister: the " + what + " has non-square pixels");
  BandGrid g;
  g.spec.left = (gt[0] - pivot.x()) * mpu;
  g.spec.top = (gt[3] - pivot.y()) * mpu;
  g.spec.spacing = gt[1] * mpu;
  g.spec.cols = r.width();
  g.spec.rows = r.height();
  std::vector<float> v(g.spec.size(), std::numeric_limits<float>::quiet_NaN());
  g.mask.assign(g.spec.size(), 0);
  const std::size_t nb = mean_of_bands ? r.bands.size() : 1;
  std::vector<cv::Mat> f(nb);
  for (std::size_t b = 0; b < nb; ++b) r.bands[b].convertTo(f[b], CV_32F);
  for (int row = 0; row < g.spec.rows; ++row)
    for (int col = 0; col < g.spec.cols; ++col) {
      double sum = 0;
      bool ok = true;
      for (std::size_t b = 0; b < nb && ok; ++b) {
        const float x = f[b].at<float>(row, col);
        ok = std::isfinite(x) && !(r.nodata.size() > b && r.nodata[b] && x == float(*r.nodata[b]));
        sum += x;
      }
      if (!ok) continue;
      const std::size_t i = std::size_t(row) * g.spec.cols + col;
      v[i] = float(sum / nb);
      g.mask[i] = 1;
    }
  g.bands = {std::move(v)};
  return g;
}

}  // namespace

OrthoRegisterReport RegisterOrtho(const OrthoRegisterOptions& o, const Raster& model_ortho, const Raster& reference, int threads) {
  o.Check();
  const auto t_start = std::chrono::steady_clock::now();
  OrthoRegisterReport rep;
  if (model_ortho.bands.empty()) throw Error("georegister: the model ortho has no bands");
  if (reference.bands.empty()) throw Error("georegister: the reference ortho has no bands");
  const std::string crs = CommonCrs(reference.crs_wkt, "reference ortho", model_ortho.crs_wkt, "model ortho", "georegister");
  if (reference.crs_wkt.empty()) rep.warnings.push_back("the reference ortho states no CRS: taken to be the model's");
  rep.metres_per_unit = crs.empty() ? 1.0 : DescribeCrs(crs).metres_per_unit;
  const double mpu = rep.metres_per_unit;
  // Pivot: the centre of the model ortho (CRS units).
  const auto& mg = model_ortho.geo_transform;
  if (!mg) throw Error("georegister: the model ortho is not georeferenced");
  rep.pivot_crs = {mg->gt[0] + 0.5 * model_ortho.width() * mg->gt[1], mg->gt[3] + 0.5 * model_ortho.height() * mg->gt[5]};
  BandGrid model = GridOfRaster(model_ortho, false, rep.pivot_crs, mpu, "model ortho");
  BandGrid ref = GridOfRaster(reference, true, rep.pivot_crs, mpu, "reference ortho");
  rep.reference_pixel_m = ref.spec.spacing;
  // Crop the reference to the model's extent plus the search radius (a large photo costs time only).
  {
    const double margin = o.max_offset_m * 1.2;
    const double x0 = model.spec.left - margin, x1 = model.spec.left + model.spec.cols * model.spec.spacing + margin;
    const double y1 = model.spec.top + margin, y0 = model.spec.top - model.spec.rows * model.spec.spacing - margin;
    const int c0 = std::max(0, int(std::floor((x0 - ref.spec.left) / ref.spec.spacing)));
    const int c1 = std::min(ref.spec.cols, int(std::ceil((x1 - ref.spec.left) / ref.spec.spacing)));
    const int r0 = std::max(0, int(std::floor((ref.spec.top - y1) / ref.spec.spacing)));
    const int r1 = std::min(ref.spec.rows, int(std::ceil((ref.spec.top - y0) / ref.spec.spacing)));
    if (c1 <= c0 || r1 <= r0) throw Error("georegister: the model ortho and the reference ortho do not overlap");
    BandGrid crop;
    crop.spec = ref.spec;
    crop.spec.left += c0 * ref.spec.spacing;
    crop.spec.top -= r0 * ref.spec.spacing;
    crop.spec.cols = c1 - c0;
    crop.spec.rows = r1 - r0;
    crop.bands.assign(1, std::vector<float>(crop.spec.size()));
    crop.mask.assign(crop.spec.size(), 0);
    for (int r = r0; r < r1; ++r)
      for (int c = c0; c < c1; ++c) {
        const std::size_t i = std::size_t(r) * ref.spec.cols + c, j = std::size_t(r - r0) * crop.spec.cols + (c - c0);
        crop.bands[0][j] = ref.bands[0][i];
        crop.mask[j] = ref.mask[i];
      }
    ref = std::move(crop);
  }
  // Both pyramids at matching spacings: the finer raster is halved until it is within 2x of the other.
  std::vector<BandGrid> rp{ref}, mp{model};
  while (mp.back().spec.spacing * 2 <= rp.back().spec.spacing * 1.01) mp.back() = DownsampleMean(mp.back());
  while (rp.back().spec.spacing * 2 <= mp.back().spec.spacing * 1.01) rp.back() = DownsampleMean(rp.back());
  // The finest level used holds at most ~2 M reference cells.
  while (rp.back().spec.size() > 2'000'000) {
    rp.back() = DownsampleMean(rp.back());
    mp.back() = DownsampleMean(mp.back());
  }
  const int levels = PyramidLevels(rp[0].spec.spacing, o.max_offset_m, std::min(rp[0].Valid(), mp[0].Valid()));
  for (int k = 1; k < levels; ++k) {
    rp.push_back(DownsampleMean(rp.back()));
    mp.push_back(DownsampleMean(mp.back()));
  }
  rep.pyramid_levels = levels;
  AlignOptions ao;
  ao.max_offset_m = o.max_offset_m;
  ao.max_rotation_deg = o.max_rotation_deg;
  ao.max_scale_error = o.max_scale_error;
  ao.similarity = o.similarity;
  ao.bins = o.mi_bins;
  ao.finest_level = 0;
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  AlignResult a;
  arena.execute([&] { a = AlignMutualInformation(ao, rp, mp, Eigen::Vector2d::Zero()); });
  if (!(a.metric > 0)) throw Error("georegister: no offset within max_offset_m overlaps the model ortho with the reference ortho");
  rep.transform = a.transform;
  rep.metric = a.metric;
  rep.peak_ratio = a.peak_ratio;
  rep.overlap_pixels = a.overlap_cells;
  if (a.peak_ratio < 1.05) {
    rep.low_confidence = true;
    rep.warnings.push_back(fmt::format("low confidence: the ortho mutual-information peak is not distinct (ratio {:.3f})", a.peak_ratio));
  }
  if (a.overlap_cells < 5000) {
    rep.low_confidence = true;
    rep.warnings.push_back(fmt::format("low confidence: only {} pixels overlap", a.overlap_cells));
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return rep;
}

nlohmann::ordered_json OrthoRegisterReport::ToJson() const {
  nlohmann::ordered_json j;
  j["maps"] = "model ortho -> reference ortho: p_ref = pivot + translation + scale * R(angle) (p_model - pivot), metres in the CRS's axes";
  j["pivot"] = {pivot_crs.x(), pivot_crs.y()};
  j["translation_m"] = {transform.translation.x(), transform.translation.y()};
  j["rotation_deg"] = transform.angle * 180 / M_PI;
  j["scale"] = transform.scale;
  j["reference_pixel_m"] = reference_pixel_m;
  j["mutual_information"] = metric;
  j["peak_ratio"] = std::isfinite(peak_ratio) ? peak_ratio : 1e9;
  j["overlap_pixels"] = overlap_pixels;
  j["pyramid_levels"] = pyramid_levels;
  j["low_confidence"] = low_confidence;
  j["warnings"] = warnings;
  j["seconds"] = seconds;
  return j;
}

}  // namespace wami

#include "wami/evaluate/texture_eval.h"

#include <algorithm>
#include <cmath>

#include "wami/core/error.h"
#include "wami/core/robust_fit.h"
#include "wami/core/statistics.h"
#include "wami/io/raster_io.h"

namespace wami {
namespace {

void Summarise(IntensityComparison* c) {
  c->pixels = c->abs_residual.size();
  if (c->abs_residual.empty()) return;
  double ss = 0, ss_in = 0, n_in = 0;
  for (std::size_t i = 0; i < c->abs_residual.size(); ++i) {
    const double r = c->abs_residual[i];
    ss += r * r;
    if (c->inlier[i]) ss_in += r * r, n_in += 1;
  }
  std::vector<double> s = c->abs_residual;
  std::sort(s.begin(), s.end());
  c->rms = std::sqrt(ss / double(s.size()));
  c->rms_inliers = n_in > 0 ? std::sqrt(ss_in / n_in) : 0;
  c->inlier_fraction = n_in / double(s.size());
  c->median_abs = s[s.size() / 2];
  c->p90_abs = s[s.size() * 9 / 10];
}

}  // namespace

nlohmann::ordered_json IntensityComparison::ToJson() const {
  return {{"pixels", pixels}, {"gain", gain}, {"offset", offset}, {"rms_grey", rms}, {"rms_inliers_grey", rms_inliers},
          {"inlier_fraction", inlier_fraction}, {"median_abs_grey", median_abs}, {"p90_abs_grey", p90_abs}};
}

IntensityComparison CompareIntensities(const std::vector<float>& predicted, const std::vector<float>& observed) {
  WAMI_CHECK(predicted.size() == observed.size());
  IntensityComparison c;
  c.pixels = predicted.size();
  if (predicted.size() < 100) return c;
  RobustLineFit fit = FitLineRobust(predicted, observed, 3, 4, 0.25);
  c.gain = fit.gain, c.offset = fit.offset;
  c.abs_residual = std::move(fit.abs_residual);
  c.inlier = std::move(fit.inlier);
  Summarise(&c);
  return c;
}

IntensityComparison PoolComparisons(const std::vector<IntensityComparison>& parts) {
  IntensityComparison pooled;
  for (const auto& p : parts) {
    pooled.abs_residual.insert(pooled.abs_residual.end(), p.abs_residual.begin(), p.abs_residual.end());
    pooled.inlier.insert(pooled.inlier.end(), p.inlier.begin(), p.inlier.end());
  }
  Summarise(&pooled);
  return pooled;
}

nlohmann::ordered_json EvaluateTrueOrtho(const TexturedModel& model, const std::filesystem::path& truth_ortho,
                                         const std::filesystem::path& classes_path, tbb::task_arena& arena,
                                         RenderedView* rendered) {
  const Raster truth = ReadRaster(truth_ortho);
  if (!truth.geo_transform || truth.bands.empty()) throw FileError(truth_ortho.string(), "not a georeferenced raster");
  const auto& gt = truth.geo_transform->gt;
  if (gt[2] != 0 || gt[4] != 0 || gt[5] != -gt[1]) throw FileError(truth_ortho.string(), "not a north-up raster with square pixels");
  OrthoGrid grid;
  grid.x0 = gt[0] - model.model->origin.x(), grid.y0 = gt[3] - model.model->origin.y(), grid.gsd = gt[1];
  grid.width = truth.width(), grid.height = truth.height();
  Eigen::AlignedBox3f box;
  for (const auto& v : model.model->vertices()) box.extend(v);
  grid.z_top = box.max().z() + 100.0;
  RenderedView view = RenderOrtho(*model.scene, model.surface(), grid, kMeshOnlyLayers, arena);
  cv::Mat t;
  truth.bands[0].convertTo(t, CV_32F);
  std::vector<float> p, o;
  std::vector<std::pair<int, int>> where;
  for (int r = 0; r < t.rows; ++r)
    for (int c = 0; c < t.cols; ++c)
      if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved && std::isfinite(t.at<float>(r, c)))
        p.push_back(view.expected.at<float>(r, c)), o.push_back(t.at<float>(r, c)), where.emplace_back(r, c);
  const IntensityComparison cmp = CompareIntensities(p, o);
  nlohmann::ordered_json j = cmp.ToJson();
  j["covered_fraction"] = double(p.size()) / double(t.total());
  if (!classes_path.empty() && std::filesystem::exists(classes_path) && !cmp.abs_residual.empty()) {
    const Raster classes = ReadRaster(classes_path);
    static const char* kNames[] = {"none", "bare_ground", "paved", "roof_textured", "roof_uniform", "wall", "tree",
                                   "stack", "stadium", "vehicle", "person", "construction"};
    constexpr int kClasses = 12;
    std::vector<std::vector<float>> spread(kClasses), err(kClasses);
    for (std::size_t i = 0; i < where.size(); ++i) {
      const auto [r, c] = where[i];
      const Eigen::Vector2d m = truth.geo_transform->MapFromRaster(c + 0.5, r + 0.5);
      const Eigen::Vector2d cr = classes.geo_transform->RasterFromMap(m.x(), m.y());
      const int cc = int(std::floor(cr.x())), rr = int(std::floor(cr.y()));
      if (cc < 0 || rr < 0 || cc >= classes.width() || rr >= classes.height()) continue;
      const int k = int(classes.bands[0].depth() == CV_8U ? classes.bands[0].at<std::uint8_t>(rr, cc) : 0);
      if (k <= 0 || k >= kClasses) continue;
      spread[k].push_back(view.spread.at<float>(r, c));
      err[k].push_back(float(cmp.abs_residual[i]));
    }
    nlohmann::ordered_json by_class = nlohmann::ordered_json::object();
    for (int k = 1; k < kClasses; ++k)
      if (spread[k].size() >= 50)
        by_class[kNames[k]] = {{"pixels", spread[k].size()}, {"median_spread_grey", Median(spread[k])},
                               {"median_abs_error_grey", Median(err[k])}};
    j["by_class"] = by_class;
  }
  if (rendered) *rendered = std::move(view);
  return j;
}

}  // namespace wami

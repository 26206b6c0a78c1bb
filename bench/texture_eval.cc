// Accuracy of the texture model against simulator truth (numbers for docs/benchmarks.md):
// - held-out frames: the model is built without every STEP-th frame; each held-out frame is rendered from
//   its camera and compared with the real frame after a gain/offset fit, over pixels whose texel was seen;
// - true ortho: rendered on the grid of the simulator's truth ortho (truth/ortho.tif) and compared after
//   a gain/offset fit.
//   build/bin/wami_eval_texture SIM_DIR MESH CAMERAS [STEP] [texture option=value ...]
// Prints log lines, then one JSON object.
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <numeric>

#include "wami/core/error.h"
#include "wami/core/option_fields.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/mesh_io.h"
#include "wami/io/raster_io.h"
#include "wami/texture/texture.h"

namespace {

using namespace wami;

nlohmann::ordered_json ResidualStats(std::vector<double> abs_res, const std::vector<char>& keep) {
  nlohmann::ordered_json j;
  double ss = 0, ss_in = 0, n_in = 0;
  for (std::size_t i = 0; i < abs_res.size(); ++i) {
    ss += abs_res[i] * abs_res[i];
    if (keep[i]) ss_in += abs_res[i] * abs_res[i], n_in += 1;
  }
  std::sort(abs_res.begin(), abs_res.end());
  j["pixels"] = abs_res.size();
  j["rms_grey"] = std::sqrt(ss / double(abs_res.size()));
  j["rms_inliers_grey"] = std::sqrt(ss_in / n_in);
  j["inlier_fraction"] = n_in / double(abs_res.size());
  j["median_abs_grey"] = abs_res[abs_res.size() / 2];
  j["p90_abs_grey"] = abs_res[abs_res.size() * 9 / 10];
  return j;
}

// Robust fit observed = g * predicted + b (inliers: |residual| <= 4 MAD-sigma); residual statistics in
// grey levels. The residuals and inlier flags are appended to *pool.
nlohmann::ordered_json Compare(const std::vector<float>& predicted, const std::vector<float>& observed,
                               std::vector<double>* pool_res = nullptr, std::vector<char>* pool_keep = nullptr) {
  nlohmann::ordered_json j;
  j["pixels"] = predicted.size();
  if (predicted.size() < 100) return j;
  double g = 1, b = 0;
  std::vector<char> keep(predicted.size(), 1);
  std::vector<double> abs_res(predicted.size());
  for (int round = 0; round < 3; ++round) {
    double sx = 0, sy = 0, sxx = 0, sxy = 0, n = 0;
    for (std::size_t i = 0; i < predicted.size(); ++i)
      if (keep[i]) sx += predicted[i], sy += observed[i], sxx += double(predicted[i]) * predicted[i], sxy += double(predicted[i]) * observed[i], n += 1;
    g = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    b = (sy - g * sx) / n;
    for (std::size_t i = 0; i < predicted.size(); ++i) abs_res[i] = std::abs(observed[i] - (g * predicted[i] + b));
    std::vector<double> s = abs_res;
    std::nth_element(s.begin(), s.begin() + s.size() / 2, s.end());
    const double sigma = 1.4826 * s[s.size() / 2];
    for (std::size_t i = 0; i < predicted.size(); ++i) keep[i] = abs_res[i] <= std::max(1.0, 4 * sigma);
  }
  j = ResidualStats(abs_res, keep);
  j["gain"] = g, j["offset"] = b;
  if (pool_res) pool_res->insert(pool_res->end(), abs_res.begin(), abs_res.end()), pool_keep->insert(pool_keep->end(), keep.begin(), keep.end());
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: wami_eval_texture SIM_DIR MESH CAMERAS [STEP] [option=value ...]\n");
    return 2;
  }
  try {
    const Dataset ds = ReadDataset(argv[1]);
    const TriangleMesh mesh = ReadMesh(argv[2]);
    const CameraSet cams = ReadCameraSet(argv[3]);
    const int step = argc > 4 ? std::atoi(argv[4]) : 10;
    TextureOptions options;
    const auto fields = ListFields(options);
    for (int i = 5; i < argc; ++i) {
      const std::string a = argv[i];
      const auto eq = a.find('=');
      bool found = false;
      for (const OptionField& f : fields)
        if (eq != std::string::npos && f.name == a.substr(0, eq)) SetField(f, a.substr(eq + 1), "argument"), found = true;
      if (!found) throw wami::Error("unknown option (name=value): " + a);
    }
    std::vector<std::int64_t> holdout;
    for (const FrameRecord& f : ds.frames)
      if (step > 0 && f.id % step == step / 2 && cams.cam_from_world.count(f.id)) holdout.push_back(f.id);
    TextureReport report;
    const TexturedModel tex = BuildTexture(options, ds, cams, mesh, nullptr, &report, 0, holdout);
    tbb::task_arena arena;
    const RayGrid rays(cams.intrinsics);
    nlohmann::ordered_json out;
    out["texture"] = {{"texels", report.texels}, {"texel_size_m", report.texel_size_m},
                      {"observed_area_fraction", report.observed_area_fraction},
                      {"median_observations", report.median_observations}, {"median_spread_grey", report.median_spread},
                      {"model_bytes", report.model_bytes}, {"accumulate_mpx_per_s", report.megapixels_per_second}};
    std::vector<double> pool_res;
    std::vector<char> pool_keep;
    nlohmann::ordered_json frames = nlohmann::ordered_json::array();
    for (std::int64_t id : holdout) {
      const FrameRecord* rec = nullptr;
      for (const FrameRecord& f : ds.frames)
        if (f.id == id) rec = &f;
      Rigid3d pose = cams.cam_from_world.at(id);
      pose.translation += pose.RotationMatrix() * (tex.model->origin - cams.origin);
      const RenderedView view = RenderPerspective(*tex.scene, tex.surface(), rays, pose, {true, false}, arena);
      cv::Mat img = ReadImage(ds.Resolve(rec->image));
      std::vector<float> p, o;
      for (int r = 0; r < img.rows; ++r)
        for (int c = 0; c < img.cols; ++c)
          if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved)
            p.push_back(view.expected.at<float>(r, c)), o.push_back(float(img.at<std::uint8_t>(r, c)));
      nlohmann::ordered_json j = Compare(p, o, &pool_res, &pool_keep);
      j["frame"] = id;
      if (const char* dump = std::getenv("WAMI_EVAL_DUMP"); dump && j.contains("gain")) {
        // |observed - fitted prediction| x 10 as a picture, for looking at where the model is wrong.
        cv::Mat res(img.size(), CV_8U, cv::Scalar(0));
        const double g = j["gain"], b = j["offset"];
        for (int r = 0; r < img.rows; ++r)
          for (int c = 0; c < img.cols; ++c)
            if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved)
              res.at<std::uint8_t>(r, c) = cv::saturate_cast<std::uint8_t>(10 * std::abs(img.at<std::uint8_t>(r, c) - (g * view.expected.at<float>(r, c) + b)));
        WriteImage(std::filesystem::path(dump) / fmt::format("residual_{}.png", id), res);
      }
      j["covered_fraction"] = double(p.size()) / double(img.total());
      frames.push_back(j);
      spdlog::info("held-out frame {}: rms {:.2f} grey, median |e| {:.2f}", id, j.value("rms_grey", 0.0), j.value("median_abs_grey", 0.0));
    }
    out["held_out_frames"] = frames;
    if (!pool_res.empty()) out["held_out_pooled"] = ResidualStats(pool_res, pool_keep);

    const std::filesystem::path truth_ortho = ds.root / "truth" / "ortho.tif";
    if (std::filesystem::exists(truth_ortho)) {
      const Raster truth = ReadRaster(truth_ortho);
      const auto& gt = truth.geo_transform->gt;
      OrthoGrid grid;
      grid.x0 = gt[0] - tex.model->origin.x(), grid.y0 = gt[3] - tex.model->origin.y(), grid.gsd = gt[1];
      grid.width = truth.width(), grid.height = truth.height();
      grid.z_top = 1e4;
      const RenderedView view = RenderOrtho(*tex.scene, tex.surface(), grid, {true, false}, arena);
      std::vector<float> p, o;
      cv::Mat t;
      truth.bands[0].convertTo(t, CV_32F);
      for (int r = 0; r < t.rows; ++r)
        for (int c = 0; c < t.cols; ++c)
          if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved && std::isfinite(t.at<float>(r, c)))
            p.push_back(view.expected.at<float>(r, c)), o.push_back(t.at<float>(r, c));
      nlohmann::ordered_json j = Compare(p, o);
      j["covered_fraction"] = double(p.size()) / double(t.total());
      // By surface class (truth/classes.tif): the model's spread, and |ortho - truth| after the fit.
      const std::filesystem::path classes_path = ds.root / "truth" / "classes.tif";
      if (std::filesystem::exists(classes_path) && j.contains("gain")) {
        const Raster classes = ReadRaster(classes_path);
        const double g = j["gain"], b = j["offset"];
        const char* names[] = {"none", "bare_ground", "paved", "roof_textured", "roof_uniform", "wall", "tree",
                               "stack", "stadium", "vehicle", "person", "construction"};
        std::vector<std::vector<float>> spread(12), err(12);
        for (int r = 0; r < t.rows; ++r)
          for (int c = 0; c < t.cols; ++c) {
            if (view.mask.at<std::uint8_t>(r, c) != kTexelObserved || !std::isfinite(t.at<float>(r, c))) continue;
            const Eigen::Vector2d m = truth.geo_transform->MapFromRaster(c + 0.5, r + 0.5);
            const Eigen::Vector2d cr = classes.geo_transform->RasterFromMap(m.x(), m.y());
            const int cc = int(cr.x()), rr = int(cr.y());
            if (cc < 0 || rr < 0 || cc >= classes.width() || rr >= classes.height()) continue;
            const int k = classes.bands[0].at<std::uint8_t>(rr, cc);
            if (k >= 12) continue;
            spread[k].push_back(view.spread.at<float>(r, c));
            err[k].push_back(float(std::abs(t.at<float>(r, c) - (g * view.expected.at<float>(r, c) + b))));
          }
        auto median = [](std::vector<float> v) {
          std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
          return double(v[v.size() / 2]);
        };
        nlohmann::ordered_json by_class;
        for (int k = 1; k < 12; ++k)
          if (spread[k].size() >= 50)
            by_class[names[k]] = {{"pixels", spread[k].size()}, {"median_spread_grey", median(spread[k])},
                                  {"median_abs_error_grey", median(err[k])}};
        j["by_class"] = by_class;
      }
      out["true_ortho_vs_truth"] = j;
      if (const char* dump = std::getenv("WAMI_EVAL_DUMP")) WriteImage(std::filesystem::path(dump) / "ortho.png", IntensityPicture(view.expected));
    }
    std::cout << out.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::fprintf(stderr, "wami_eval_texture: %s\n", e.what());
    return 1;
  }
  return 0;
}

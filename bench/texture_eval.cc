// Accuracy of the texture model against simulator truth (numbers for docs/benchmarks.md):
// - held-out frames: the model is built without every STEP-th frame; each held-out frame is rendered from
//   its camera and compared with the real frame after a gain/offset fit, over pixels whose texel was seen;
// - true ortho: rendered on the grid of the simulator's truth ortho (truth/ortho.tif) and compared after
//   a gain/offset fit, also per surface class (truth/classes.tif).
//   build/bin/wami_eval_texture SIM_DIR MESH CAMERAS [STEP] [texture option=value ...]
// Prints log lines, then one JSON object. WAMI_EVAL_DUMP=DIR also writes residual pictures there.
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "option_args.h"
#include "wami/core/error.h"
#include "wami/core/option_fields.h"
#include "wami/evaluate/texture_eval.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/mesh_io.h"

int main(int argc, char** argv) {
  using namespace wami;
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
    for (int i = 5; i < argc; ++i)
      if (!bench::SetOptionArg(options, argv[i])) throw Error(std::string("options are name=value: ") + argv[i]);
    const char* dump = std::getenv("WAMI_EVAL_DUMP");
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
    std::vector<IntensityComparison> parts;
    nlohmann::ordered_json frames = nlohmann::ordered_json::array();
    for (std::int64_t id : holdout) {
      const FrameRecord* rec = nullptr;
      for (const FrameRecord& f : ds.frames)
        if (f.id == id) rec = &f;
      const Rigid3d pose = cams.InWorldAt(cams.cam_from_world.at(id), tex.model->origin);
      const RenderedView view = RenderPerspective(*tex.scene, tex.surface(), rays, pose, {true, false}, arena);
      const cv::Mat img = ReadImage(ds.Resolve(rec->image));
      std::vector<float> p, o;
      std::vector<int> pixel;
      for (int r = 0; r < img.rows; ++r)
        for (int c = 0; c < img.cols; ++c)
          if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved)
            p.push_back(view.expected.at<float>(r, c)), o.push_back(float(img.at<std::uint8_t>(r, c))), pixel.push_back(r * img.cols + c);
      IntensityComparison cmp = CompareIntensities(p, o);
      nlohmann::ordered_json j = cmp.ToJson();
      j["frame"] = id;
      j["covered_fraction"] = double(p.size()) / double(img.total());
      frames.push_back(j);
      spdlog::info("held-out frame {}: rms {:.2f} grey, median |e| {:.2f}", id, cmp.rms, cmp.median_abs);
      if (dump && !cmp.abs_residual.empty()) {  // |residual| x 10, to see where the model is wrong
        cv::Mat res(img.size(), CV_8U, cv::Scalar(0));
        for (std::size_t i = 0; i < pixel.size(); ++i) res.at<std::uint8_t>(pixel[i] / img.cols, pixel[i] % img.cols) = cv::saturate_cast<std::uint8_t>(10 * cmp.abs_residual[i]);
        WriteImage(std::filesystem::path(dump) / fmt::format("residual_{}.png", id), res);
      }
      parts.push_back(std::move(cmp));
    }
    out["held_out_frames"] = frames;
    out["held_out_pooled"] = PoolComparisons(parts).ToJson();
    const std::filesystem::path truth_ortho = ds.root / "truth" / "ortho.tif";
    if (std::filesystem::exists(truth_ortho)) {
      RenderedView view;
      out["true_ortho_vs_truth"] = EvaluateTrueOrtho(tex, truth_ortho, ds.root / "truth" / "classes.tif", arena, &view);
      if (dump) WriteImage(std::filesystem::path(dump) / "ortho.png", IntensityPicture(view.expected));
    }
    std::cout << out.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::fprintf(stderr, "wami_eval_texture: %s\n", e.what());
    return 1;
  }
  return 0;
}

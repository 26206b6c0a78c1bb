// Detection scores against simulator truth (docs/benchmarks.md): the 3D method and the 2D baseline on
// the same frames, Pd per class, false alarms per frame per km^2, near tall structures, an ROC over the
// blob threshold, and the time per frame.
//   build/bin/wami_eval_detect SIM_DIR TEXTURE_DIR CAMERAS [detect option=value ...]
// Detection runs at blobs.threshold 4 here (the ROC's lowest point). Prints log lines, then
// one JSON object. WAMI_EVAL_DUMP=DIR writes the overlays there.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "option_args.h"
#include "wami/core/error.h"
#include "wami/core/option_fields.h"
#include "wami/evaluate/detection_eval.h"
#include "wami/io/dataset_io.h"
#include "wami/io/raster_io.h"
#include "wami/detect/detect.h"

int main(int argc, char** argv) {
  using namespace wami;
  if (argc < 4) {
    std::fprintf(stderr, "usage: wami_eval_detect SIM_DIR TEXTURE_DIR CAMERAS [option=value ...]\n");
    return 2;
  }
  try {
    const Dataset ds = ReadDataset(argv[1]);
    TexturedModel model = LoadTexturedModel(std::filesystem::path(argv[2]) / "texture_model.bin");
    const CameraSet cams = ReadCameraSet(argv[3]);
    const CameraSet truth = ReadCameraSet(ds.root / "truth" / "truth.json");
    const std::vector<TruthMover> movers = ReadMoversCsv(ds.root / "truth" / "movers.csv");
    const Raster dsm = ReadRaster(ds.root / "truth" / "dsm.tif");
    DetectOptions options;
    options.blobs.threshold = 4;
    options.overlay_every = 0;
    options.blobs.max_blobs = 100000;  // score every blob, however noisy the method
    std::vector<std::string> methods = {"3d", "2d"};
    for (int i = 4; i < argc; ++i) {
      const std::string a = argv[i];
      const auto eq = a.find('=');
      if (eq != std::string::npos && a.substr(0, eq) == "methods") {
        methods.clear();
        for (std::size_t p = eq + 1; p < a.size();) {
          const std::size_t q = std::min(a.find(',', p), a.size());
          methods.push_back(a.substr(p, q - p));
          p = q + 1;
        }
        continue;
      }
      if (!bench::SetOptionArg(options, a)) throw Error("options are name=value: " + a);
    }
    const char* dump = std::getenv("WAMI_EVAL_DUMP");
    nlohmann::ordered_json out;
    for (const std::string& method : methods) {
      DetectOptions o = options;
      o.method = method;
      if (dump) o.overlay_every = 10;
      const DetectResult r = Detect(o, ds, cams, &model, dump ? std::filesystem::path(dump) / method : std::filesystem::path(), 0);
      std::vector<std::int64_t> frames;
      for (const FrameReport& f : r.report.frames)
        if (f.skipped.empty()) frames.push_back(f.frame);
      nlohmann::ordered_json s = ScoreDetections(r.detections, movers, truth, ds, frames, dsm);
      s["megapixels_per_second"] = r.report.megapixels_per_second;
      s["seconds_per_frame"] = frames.empty() ? 0 : r.report.seconds / double(frames.size());
      s["render_seconds_per_frame"] = frames.empty() ? 0 : r.report.render_seconds / double(frames.size());
      out[method] = s;
    }
    std::cout << out.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::fprintf(stderr, "wami_eval_detect: %s\n", e.what());
    return 1;
  }
  return 0;
}

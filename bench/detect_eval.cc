// Detection scores against simulator truth (docs/benchmarks.md): the 3D method and the 2D baseline on
// the same frames, Pd per class, false alarms per frame per km^2, near tall structures, an ROC over the
// blob threshold, and the time per frame.
//   build/bin/wami_eval_detect SIM_DIR TEXTURE_DIR CAMERAS [detect option=value ...]
// The per-frame detector runs once, at blobs.threshold 4 (the ROC's lowest point), with neither the
// stationary test nor tracking; then, for each ROC threshold, the candidates above it (and, marked weak,
// those down to track.weak_factor of it, as `wami detect` finds them when tracking) go through what
// `wami detect` runs after the detector with the given options (the stationary test when
// stationary_lookback_s is set, the mover tracker), and are scored: `roc` with tracking,
// `roc_untracked` without it (the weak ones dropped). Thresholds under 4 / track.weak_factor miss
// the weak blobs below 4.
// Prints log lines, then one JSON object. WAMI_EVAL_DUMP=DIR writes the overlays there;
// candidates=DIR/METHOD reads the candidates from DIR/METHOD/detections.csv (and WAMI_EVAL_SAVE=DIR
// writes them there), to tune the tracker without detecting again (a CSV holds neither the camera
// centres nor the occluding-edge flags, so the parallax and uncovering tests do not fire on them).
#include <spdlog/spdlog.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "option_args.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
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
    std::string candidates_dir;
    for (int i = 4; i < argc; ++i) {
      const std::string a = argv[i];
      const auto eq = a.find('=');
      if (eq != std::string::npos && a.substr(0, eq) == "candidates") {
        candidates_dir = a.substr(eq + 1);
        continue;
      }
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
    const char* save = std::getenv("WAMI_EVAL_SAVE");
    std::map<std::int64_t, double> all_times;
    for (const FrameRecord& f : ds.frames) all_times[f.id] = f.time_s;
    nlohmann::ordered_json out;
    for (const std::string& method : methods) {
      DetectOptions o = options;
      o.method = method;
      o.track.enabled = false, o.stationary_lookback_s = 0;
      if (dump) o.overlay_every = 10;
      DetectResult r;
      std::vector<std::int64_t> frames;
      if (!candidates_dir.empty()) {
        const std::filesystem::path dir = std::filesystem::path(candidates_dir) / method;
        r.detections = ReadDetectionsCsv(dir / "detections.csv", ds.origin);
        const nlohmann::json rep = nlohmann::json::parse(ReadFileText(dir / "detect_report.json"));
        for (const auto& f : rep["frames"])
          if (!f.contains("skipped")) frames.push_back(f["frame"].get<std::int64_t>());
      } else {
        r = Detect(o, ds, cams, &model, dump ? std::filesystem::path(dump) / method : std::filesystem::path(), 0);
        for (const FrameReport& f : r.report.frames)
          if (f.skipped.empty()) frames.push_back(f.frame);
        if (save) WriteDetections(std::filesystem::path(save) / method, ds, r);
      }
      std::map<std::int64_t, double> times;
      for (std::int64_t f : frames) times[f] = all_times.at(f);
      DetectionScoreOptions score_options;
      const std::vector<double> thresholds = score_options.roc_thresholds;
      score_options.roc_thresholds.clear();
      nlohmann::ordered_json roc = nlohmann::ordered_json::array(), roc_untracked = nlohmann::ordered_json::array();
      for (double threshold : thresholds) {
        // What the detector would give at this threshold, down to track.weak_factor of it marked weak.
        std::vector<Detection> above;
        for (Detection d : r.detections)
          if (d.score >= options.track.weak_factor * threshold) d.weak = d.score < threshold, above.push_back(d);
        for (bool tracked : {true, false}) {
          DetectOptions c = options;
          c.track.enabled = tracked && options.track.enabled;
          const std::vector<Detection> reported = ConfirmMovers(c, above, times);
          nlohmann::ordered_json s = ScoreDetections(reported, movers, truth, ds, frames, dsm, score_options);
          s["threshold"] = threshold;
          for (const char* k : {"roc", "match_radius_m", "frames", "mean_footprint_km2"}) s.erase(k);
          (tracked ? roc : roc_untracked).push_back(s);
        }
      }
      nlohmann::ordered_json s;
      s["frames"] = frames.size();
      s["megapixels_per_second"] = r.report.megapixels_per_second;
      s["seconds_per_frame"] = frames.empty() ? 0 : r.report.seconds / double(frames.size());
      s["render_seconds_per_frame"] = frames.empty() ? 0 : r.report.render_seconds / double(frames.size());
      s["roc"] = roc;
      s["roc_untracked"] = roc_untracked;
      out[method] = s;
    }
    std::cout << out.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::fprintf(stderr, "wami_eval_detect: %s\n", e.what());
    return 1;
  }
  return 0;
}

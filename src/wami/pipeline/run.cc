#include "wami/pipeline/run.h"

#include <fmt/format.h>

#include <sys/resource.h>
#include <tbb/task_arena.h>

#include <chrono>
#include <functional>
#include <cstdio>

#include "spdlog/spdlog.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"
#include "wami/calibrate/calibrate.h"
#include "wami/evaluate/reconstruction_eval.h"
#include "wami/evaluate/texture_eval.h"
#include "wami/evaluate/detection_eval.h"
#include "wami/evaluate/camera_eval.h"
#include "wami/evaluate/georegister_eval.h"
#include "wami/evaluate/lidar_to_mesh.h"
#include "wami/detect/detect.h"
#include "wami/io/raster_io.h"
#include "wami/reconstruct/reconstruct.h"
#include "wami/georegister/georegister.h"
#include "wami/sensor/geodesy.h"
#include "wami/texture/texture.h"
#include "wami/io/dataset_io.h"
#include "wami/io/ply.h"
#include "wami/pipeline/report.h"
#include "wami/simulate/simulate.h"

#ifndef WAMI_VERSION
#define WAMI_VERSION "unknown"
#endif

namespace wami {

namespace fs = std::filesystem;
using nlohmann::json;
using nlohmann::ordered_json;

namespace {


double PeakMemoryMb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return double(usage.ru_maxrss) / 1024.0;  // Linux reports kilobytes
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

std::optional<json> ReadState(const fs::path& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return std::nullopt;
  try {
    return json::parse(ReadFileText(path));
  } catch (const std::exception&) {
    return std::nullopt;  // a damaged state file only means "recompute"
  }
}

bool UpToDate(const std::optional<json>& state, const std::string& fingerprint, const fs::path& root) {
  if (!state || !state->contains("fingerprint") || (*state)["fingerprint"] != fingerprint) return false;
  for (const auto& output : (*state).value("outputs", json::array())) {
    std::error_code ec;
    if (!fs::exists(root / output.get<std::string>(), ec)) return false;
  }
  return true;
}

// A stage whose outputs are recorded in run_state/<name>.json with the fingerprint of its inputs: when
// they match and every output exists, its summary is read back from `summary_file`; otherwise
// `compute` runs (returning the summary) and the state is written after all of its outputs.
void RunRecordedStage(const fs::path& out, bool force, const json& inputs, const std::vector<std::string>& outputs,
                      const std::string& summary_file, const std::function<ordered_json()>& compute, StageRecord* stage) {
  const std::string fingerprint = Fingerprint(inputs);
  const fs::path state_path = out / "run_state" / (stage->name + ".json");
  if (!force && UpToDate(ReadState(state_path), fingerprint, out)) {
    stage->status = "up to date";
    stage->summary = ordered_json::parse(ReadFileText(out / summary_file));
    return;
  }
  std::error_code ec;
  fs::remove(state_path, ec);
  const auto t = std::chrono::steady_clock::now();
  stage->summary = compute();
  stage->seconds = Seconds(t);
  stage->status = "done";
  WriteFileAtomic(state_path, json{{"fingerprint", fingerprint}, {"inputs", inputs}, {"outputs", outputs},
                                   {"seconds", stage->seconds}}.dump(2) + "\n");
}

// The texture stage's true ortho against the truth ortho, when it has one.
std::optional<ordered_json> TrueOrthoVsTruth(const RunReport& report) {
  for (const StageRecord& s : report.stages)
    if (s.name == "texture" && s.summary.contains("true_ortho_vs_truth")) return s.summary["true_ortho_vs_truth"];
  return std::nullopt;
}

// Fingerprints of the named stages' recorded state (empty for a stage that has none).
json StageFingerprints(const fs::path& out, const std::vector<std::string>& names) {
  json j = json::object();
  for (const std::string& n : names) {
    const std::optional<json> state = ReadState(out / "run_state" / (n + ".json"));
    j[n] = state && state->contains("fingerprint") ? (*state)["fingerprint"] : json("");
  }
  return j;
}

// The georegistration's model -> reference similarity (CRS units) when that stage has one.
std::optional<Sim3d> RegistrationOf(const fs::path& out, const RunReport& report);

// Status of the named stage so far ("" when it has not run).
std::string StageStatus(const RunReport& report, const std::string& name) {
  for (const StageRecord& s : report.stages)
    if (s.name == name) return s.status;
  return "";
}

// Whether the named stage's outputs are current in this run (done now or up to date).
bool Produced(const RunReport& report, const std::string& name) {
  const std::string status = StageStatus(report, name);
  return status == "done" || status == "up to date";
}

std::optional<Sim3d> RegistrationOf(const fs::path& out, const RunReport& report) {
  if (!Produced(report, "georegister") || !fs::exists(out / "georegister" / "transform.json")) return std::nullopt;
  try {
    return ReadSimilarity(out / "georegister" / "transform.json");
  } catch (const Error&) {
    return std::nullopt;  // an unreadable transform: positions stay in the model's frame
  }
}

// Where the detections go on the reference's datum: the georegistration's frame registration
// (georegister_report.json's frame_registration, FrameRegistration: the 3D one's tilt and heights, with the
// 3D-to-2D one's horizontal where that agrees), else transform.json. A detection lies where its camera's
// ray meets the ground, so in the frame of the cameras, which the texture and so the true ortho show; the
// 3D registration aligns the mesh's shape, which a reconstruction carries 0.1-0.5 m from its cameras' frame
// (docs/benchmarks.md, "Against the frame the calibrated imagery puts things in").
struct PositionRegistration {
  Sim3d ref_from_frame;
  bool horizontal_from_ortho = false;
};

std::optional<PositionRegistration> PositionRegistrationOf(const fs::path& out, const RunReport& report) {
  const std::optional<Sim3d> registration = RegistrationOf(out, report);
  if (!registration) return std::nullopt;
  PositionRegistration r{*registration};
  try {
    const json g = json::parse(ReadFileText(out / "georegister" / "georegister_report.json"));
    if (g.contains("frame_registration")) {
      r.ref_from_frame = SimilarityFromJson(g["frame_registration"]);
      r.horizontal_from_ortho = AgreeingOrthoResult(g) != nullptr;
    }
  } catch (const std::exception&) {
    r = PositionRegistration{*registration};  // no readable frame registration: the 3D one alone
  }
  return r;
}

// A stage that failed on bad input: recorded in the report (which is still written), and on stderr.
void MarkFailed(const Error& e, StageRecord* stage, RunReport* report) {
  stage->status = "failed";
  stage->note = e.what();
  report->failures.push_back(stage->name + ": " + std::string(e.what()));
  std::fprintf(stderr, "wami run: stage %s failed: %s\n", stage->name.c_str(), e.what());
}

// One stage of the run: skipped when `skip_note` says why it cannot run; otherwise `body` (which calls
// RunRecordedStage) runs, and bad input (wami::Error) marks the stage failed instead of ending the run.
// The record joins the report in every case.
void RunStage(StageRecord stage, const std::string& skip_note, const std::function<void(StageRecord*)>& body, RunReport* report) {
  if (!skip_note.empty()) {
    stage.status = "skipped";
    stage.note = skip_note;
  } else {
    try {
      body(&stage);
    } catch (const Error& e) {
      MarkFailed(e, &stage, report);
    }
  }
  report->stages.push_back(std::move(stage));
}

// Why the LIDAR stages cannot run on this dataset ("" when they can).
std::string NoLidarNote(const Dataset& dataset) {
  const auto lidar = dataset.products.find("lidar");
  if (lidar == dataset.products.end() || !fs::exists(dataset.Resolve(lidar->second)))
    return "the dataset names no reference LIDAR (products.lidar)";
  return "";
}

// The focal length from the LIDAR's scale (RunOptions::lidar_focal): `first` (the calibration) is
// reconstructed and georegistered in `scratch` (and its true ortho against the dataset's reference ortho,
// whose scale is taken where it is confident: RegistrationScale); when the registration is confident and
// its scale differs from 1 by more than twice its 1-sigma, the calibration runs again with the focal
// length that scale implies (FocalPriorFromRegistration) and replaces `first`. Returns what was found and done.
ordered_json FocalFromLidar(const CalibrateOptions& co, const Dataset& dataset, const fs::path& scratch, int threads,
                            CalibrateResult* first) {
  const auto t0 = std::chrono::steady_clock::now();
  ordered_json j;
  j["focal_first_px"] = first->intrinsics.fx();
  j["applied"] = false;
  // A registration's scale is good to about 5e-4 (docs/calibrate.md): where the images hold the focal
  // length better than that (a wide field of view, as the clif-like preset's 28 deg), the check would
  // cost a reconstruction for nothing.
  const BundleUncertainty& u = first->bundle.uncertainty;
  constexpr double kRegistrationScaleSigma = 5e-4;
  if (u.computed && std::isfinite(u.focal_px) && u.focal_px < kRegistrationScaleSigma * first->intrinsics.fx()) {
    j["note"] = fmt::format("the images hold the focal length to {:.3f} % (1-sigma), better than a registration's scale would",
                            100 * u.focal_px / first->intrinsics.fx());
    j["focal_px"] = first->intrinsics.fx();
    return j;
  }
  WriteCalibration(scratch / "first", dataset, *first);
  // With a reference ortho, the first model's true ortho too (RegistrationScale: its scale is the cameras').
  const auto reference_ortho = dataset.products.find("ortho");
  const bool with_ortho = reference_ortho != dataset.products.end() && fs::exists(dataset.Resolve(reference_ortho->second));
  {  // the reconstruction (its depth maps) and the texture are let go before the calibration runs again
    const CameraSet cams = ReadCameraSet(scratch / "first" / "cameras.json");
    ReconstructResult model = Reconstruct(ReconstructOptions(), dataset, cams, threads);
    TriangleMesh& mesh = model.mesh;
    for (auto& v : mesh.vertices) v += dataset.origin;
    mesh.crs_wkt = ProjectedCrs(dataset.crs).wkt();
    PlyWriteOptions ply;
    ply.float32 = true;
    ply.offset = dataset.origin;
    WritePlyMesh(scratch / "mesh.ply", mesh, ply);
    if (with_ortho) {
      TextureReport tr;
      const TexturedModel textured = BuildTexture(TextureOptions(), dataset, cams, mesh, nullptr, &tr, threads);
      WriteGeoTiff(scratch / "ortho.tif", TrueOrthoRaster(TextureOptions(), textured, threads));
    }
  }
  GeoregisterRequest req;
  req.model = scratch / "mesh.ply";
  req.lidar = dataset.Resolve(dataset.products.at("lidar"));
  req.cameras = scratch / "first" / "cameras.json";
  if (with_ortho) req.model_ortho = scratch / "ortho.tif", req.reference_ortho = dataset.Resolve(reference_ortho->second);
  req.out = scratch / "georegister";
  req.threads = threads;
  try {
    RunGeoregister(GeoregisterOptions(), OrthoRegisterOptions(), req);
  } catch (const Error& e) {
    if (req.model_ortho.empty()) throw;
    spdlog::warn("calibrate: the first model's true ortho did not register ({}): the LIDAR's scale alone", e.what());
    j["ortho_warning"] = e.what();
    req.model_ortho.clear(), req.reference_ortho.clear();
    RunGeoregister(GeoregisterOptions(), OrthoRegisterOptions(), req);
  }
  // The big intermediate files go: the transform and the report say what the check found.
  for (const char* name : {"mesh.ply", "ortho.tif", "georegister/model_registered.ply", "georegister/grid_reference.tif", "georegister/grid_model.tif"})
    fs::remove(scratch / name);
  const RegistrationScale registration = ReadRegistrationScale(req.out);
  const double scale = registration.scale, sigma = registration.scale_sigma;
  j["registration_scale"] = scale;
  j["registration_scale_1sigma"] = sigma;
  j["scale_from"] = registration.source == "3d-to-2d" ? "the true ortho against the reference ortho (the cameras' frame)" : "the mesh against the LIDAR";
  j["registration_scale_3d"] = registration.scale_3d;
  j["low_confidence"] = registration.low_confidence;
  if (registration.low_confidence) {
    j["note"] = "the registration of the first reconstruction is low confidence: the focal length is the images'";
  } else if (!(std::abs(scale - 1) > 2 * sigma)) {
    j["note"] = "the scale is within twice its 1-sigma of 1: the focal length is the images'";
  } else {
    CalibrateOptions again = co;
    FocalPriorFromRegistration(registration, &again.bundle);
    spdlog::info("calibrate: the first reconstruction's {} is at scale {:.5f} (1-sigma {:.5f}) of the reference: again with the focal length "
                 "{:.2f} px instead of {:.2f}",
                 registration.source == "3d-to-2d" ? "true ortho" : "mesh", scale, sigma, again.bundle.focal_prior_px, first->intrinsics.fx());
    *first = Calibrate(again, dataset);
    j["applied"] = true;
    j["focal_1sigma_px"] = again.bundle.focal_prior_px * sigma;  // the adjustment's own 1-sigma is of a held value
    j["note"] = "calibrated again with the focal length held at the first one over the registration's scale";
  }
  j["focal_px"] = first->intrinsics.fx();
  j["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return j;
}

void Announce(int index, int total, const std::string& stage, const std::string& what) {
  std::fprintf(stderr, "wami run [%d/%d] %s: %s\n", index, total, stage.c_str(), what.c_str());
}

}  // namespace

std::string Fingerprint(const json& value) {
  std::uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : value.dump()) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  return fmt::format("{:016x}", h);
}

void RunOptions::Check() const {
  if (out.empty()) throw InvalidOption("run: --out FOLDER is required");
  if (preset.empty() && dataset.empty())
    throw InvalidOption("run: give a DATASET to process, or --preset demo|test|clif to simulate one");
  if (!preset.empty() && !dataset.empty())
    throw InvalidOption("run: give either a DATASET or --preset, not both");
  if (preset.empty() && (!sim_config.empty() || !sim_overrides.empty()))
    throw InvalidOption("run: --config and --seed go to the simulator and need --preset");
  if (threads < 0) throw InvalidOption(fmt::format("run: --threads must be >= 0, got {}", threads));
}

ordered_json RunReport::ToJson() const {
  ordered_json j;
  j["dataset"] = dataset_path;
  j["report"] = report_html;
  j["total_seconds"] = total_seconds;
  j["peak_memory_mb"] = peak_memory_mb;
  ordered_json stages_json = ordered_json::array();
  for (const StageRecord& s : stages)
    stages_json.push_back({{"stage", s.name}, {"status", s.status}, {"seconds", s.seconds}, {"note", s.note},
                           {"summary", s.summary}});
  j["stages"] = stages_json;
  j["failures"] = failures;
  return j;
}

RunReport RunPipeline(const RunOptions& options) {
  options.Check();
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path out = options.out;
  std::error_code ec;
  fs::create_directories(out / "run_state", ec);
  if (ec) throw FileError(out.string(), "cannot create the output folder: " + ec.message());
  RunReport report;
  const int total = (options.preset.empty() ? 1 : 2) + 6;
  int index = 0;

  // 1. The collection: simulated (and kept with its truth under out/sim), or the user's.
  fs::path dataset_path;
  std::optional<fs::path> sim_dir;
  if (!options.preset.empty()) {
    StageRecord stage{"simulate", "", 0, "", ordered_json::object()};
    const SimulateOptions sim = ResolveSimulateOptions(options.preset, options.sim_config, options.sim_overrides);
    SimulateOptions copy = sim;
    const json inputs = {{"stage", "simulate"}, {"version", WAMI_VERSION}, {"options", FieldsToJson(ListFields(copy))}};
    sim_dir = out / "sim";
    dataset_path = *sim_dir;
    Announce(++index, total, "simulate", fmt::format("preset {} seed {}", options.preset, sim.seed));
    RunRecordedStage(out, options.force, inputs, {"sim/dataset.json", "sim/simulate_report.json", "sim/truth/truth.json"},
                     "sim/simulate_report.json",
                     [&] { return Simulate(sim, *sim_dir, options.threads, true).ToJson(); }, &stage);
    report.stages.push_back(stage);
  } else {
    dataset_path = options.dataset;
  }
  report.dataset_path = dataset_path.string();

  // 2. Read and check the collection as every later stage will see it.
  Announce(++index, total, "dataset", dataset_path.string());
  const Dataset dataset = ReadDataset(dataset_path);
  {
    StageRecord stage{"dataset", "done", 0, "", ordered_json::object()};
    const std::vector<std::string> problems = ValidateDataset(dataset);
    stage.summary["name"] = dataset.name;
    stage.summary["frames"] = dataset.frames.size();
    stage.summary["cameras"] = dataset.cameras.size();
    stage.summary["crs"] = dataset.crs;
    // ReadDataset refused every other problem: these are missing files, frames the stages skip.
    stage.summary["missing_files"] = problems;
    if (!problems.empty()) stage.note = fmt::format("{} file(s) missing, skipped by every stage; first: {}", problems.size(), problems.front());
    report.stages.push_back(stage);
  }

  // 3. Calibration.
  {
    StageRecord stage{"calibrate", "", 0, "issue #4: keyframes adjusted, the frames between resected or tracked",
                      ordered_json::object()};
    CalibrateOptions co;
    co.bundle.threads = options.threads > 0 ? options.threads : 2;
    const json inputs = {{"stage", "calibrate"}, {"version", WAMI_VERSION}, {"dataset", DatasetToJson(dataset)},
                         {"keyframe_interval_s", co.keyframe_interval_s}, {"max_features", co.features.max_features},
                         {"max_view_side", co.features.max_side},
                         {"keyframe_view_scale", co.keyframe_view_scale}, {"between_view_side", co.between_view_side}, {"terrain_model", co.terrain_model},
                         {"bootstrap_iterations", co.bootstrap_iterations},
                         {"terrain_cell_m", co.terrain_cell_m},
                         {"search_radius_m", co.matching.search_radius_m}, {"resect_between_keyframes", co.resect_between_keyframes},
                         {"min_resection_points", co.min_resection_points}, {"resection_radius_m", co.resection_radius_m},
                         {"resection_rounds", co.resection_rounds}, {"resection_wide_retry", co.resection_wide_retry},
                         {"track_between_keyframes", co.track_between_keyframes}, {"track_anchors", co.track_anchors},
                         {"track_span", co.track_span}, {"track_radius_m", co.track_radius_m},
                         {"track_max_shift_sigma", co.track_max_shift_sigma}, {"ins_noise_deg", co.ins_noise_deg},
                         {"ins_drift_deg_per_sqrt_s", co.ins_drift_deg_per_sqrt_s}, {"gps_noise_m", co.gps_noise_m},
                         {"gps_drift_m_per_sqrt_s", co.gps_drift_m_per_sqrt_s},
                         {"refine_principal_point", co.bundle.refine_principal_point}, {"refine_rounds", co.refine_rounds},
                         {"weight_iterations", co.weight_iterations}, {"absolute_weights", co.absolute_weights},
                         {"patch_half_size", co.patch_refine.half_size}, {"patch_min_ncc", co.patch_refine.min_ncc},
                         {"k1_sigma", co.bundle.k1_sigma}, {"k2_sigma", co.bundle.k2_sigma}, {"k2_corner_sigma_px", co.bundle.k2_corner_sigma_px}};
    const bool lidar_focal = options.lidar_focal && NoLidarNote(dataset).empty();
    json calibrate_inputs = inputs;
    if (lidar_focal) {
      const fs::path lidar = dataset.Resolve(dataset.products.at("lidar"));
      calibrate_inputs["lidar_focal"] = {lidar.string(), fs::file_size(lidar)};
      const auto ortho = dataset.products.find("ortho");
      if (ortho != dataset.products.end() && fs::exists(dataset.Resolve(ortho->second)))
        calibrate_inputs["lidar_focal_ortho"] = {dataset.Resolve(ortho->second).string(), fs::file_size(dataset.Resolve(ortho->second))};
    }
    Announce(++index, total, "calibrate",
             fmt::format("{} frames{}", dataset.frames.size(),
                         !lidar_focal ? "" : calibrate_inputs.contains("lidar_focal_ortho") ? ", focal length from the reference ortho's scale (or the LIDAR's)"
                                                                                            : ", focal length from the LIDAR's scale"));
    RunStage(stage, "", [&](StageRecord* st) {
      RunRecordedStage(out, options.force, calibrate_inputs, {"calibrate/cameras.json", "calibrate/calibrate_report.json"},
                       "calibrate/calibrate_report.json",
                       [&] {
                         CalibrateResult r = Calibrate(co, dataset);
                         if (lidar_focal) {
                           ordered_json from_lidar;
                           try {
                             from_lidar = FocalFromLidar(co, dataset, out / "calibrate" / "lidar_focal", options.threads, &r);
                           } catch (const Error& e) {  // the check failed: the images' calibration stands
                             spdlog::warn("calibrate: no focal length from the LIDAR: {}", e.what());
                             from_lidar = {{"applied", false}, {"note", std::string("the check failed: ") + e.what()}};
                           }
                           r.lidar_focal = std::move(from_lidar);  // after FocalFromLidar, which may replace r
                         }
                         WriteCalibration(out / "calibrate", dataset, r);
                         return r.ToJson();
                       },
                       st);
    }, &report);
  }

  // 4. Dense reconstruction from the calibrated cameras; on a simulated collection, scored against its truth.
  {
    StageRecord stage{"reconstruct", "", 0, "issue #5: particle-filter depth, fusion, mesh, DEM, DTED", ordered_json::object()};
    const ReconstructOptions ro;
    ReconstructOptions copy = ro;
    Announce(++index, total, "reconstruct", fmt::format("{} reference frames", ro.references));
    // A reconstruction that finds nothing to keep fails its stage; the report is still written.
    RunStage(stage, Produced(report, "calibrate") ? "" : "no calibrated cameras", [&](StageRecord* st) {
      // depth_maps 2: the maps carry their camera and every uncertainty band (older runs reconstruct again).
      const json inputs = {{"stage", "reconstruct"}, {"version", WAMI_VERSION}, {"depth_maps", 2},
                           {"cameras", Fingerprint(json::parse(ReadFileText(out / "calibrate" / "cameras.json")))},
                           {"options", FieldsToJson(ListFields(copy))}};
      RunRecordedStage(out, options.force, inputs,
                       {"reconstruct/mesh.ply", "reconstruct/dem.tif", "reconstruct/cloud.las", "reconstruct/run_summary.json"},
                       "reconstruct/run_summary.json",
                       [&] {
                         const CameraSet cams = ReadCameraSet(out / "calibrate" / "cameras.json");
                         ReconstructResult r = Reconstruct(ro, dataset, cams, options.threads);
                         WriteReconstruction(out / "reconstruct", ro, dataset, r);
                         ordered_json summary = r.report.ToJson();
                         if (sim_dir) {  // evaluation only: the stage itself never saw the truth
                           const TruthSurface truth = ReadTruthSurface(*sim_dir / "truth" / "mesh.ply", dataset.origin);
                           summary["vs_truth"] = EvaluateMesh(r.mesh, r.grid, truth).ToJson();
                         }
                         WriteFileAtomic(out / "reconstruct" / "run_summary.json", summary.dump(2) + "\n");
                         return summary;
                       },
                       st);
    }, &report);
  }

  // 5. The statistical texture model of the mesh from every frame; true ortho and pictures.
  {
    StageRecord stage{"texture", "", 0, "issue #6: per-texel grey-level histograms, true ortho", ordered_json::object()};
    const TextureOptions to;
    TextureOptions copy = to;
    Announce(++index, total, "texture", fmt::format("{} frames", dataset.frames.size()));
    const bool have_mesh = fs::exists(out / "reconstruct" / "mesh.ply") && Produced(report, "reconstruct");
    RunStage(stage, have_mesh ? "" : "no reconstructed mesh", [&](StageRecord* st) {
      const json inputs = {{"stage", "texture"}, {"version", WAMI_VERSION},
                           {"cameras", Fingerprint(json::parse(ReadFileText(out / "calibrate" / "cameras.json")))},
                           {"mesh", Fingerprint(json::parse(ReadFileText(out / "run_state" / "reconstruct.json")))},
                           {"options", FieldsToJson(ListFields(copy))}};
      RunRecordedStage(out, options.force, inputs,
                       {"texture/texture_model.bin", "texture/ortho.tif", "texture/oblique.png", "texture/run_summary.json"},
                       "texture/run_summary.json",
                       [&] {
                         const CameraSet cams = ReadCameraSet(out / "calibrate" / "cameras.json");
                         TextureReport tr;
                         const TexturedModel textured =
                             BuildTexture(to, dataset, cams, ReadPlyMesh(out / "reconstruct" / "mesh.ply"), nullptr, &tr, options.threads);
                         WriteTexture(out / "texture", to, textured, tr, options.threads);
                         ordered_json summary = tr.ToJson();
                         summary.erase("frames");  // per frame: texture/texture_report.json
                         summary["frames_added"] = tr.frames.size();
                         if (sim_dir && fs::exists(*sim_dir / "truth" / "ortho.tif")) {  // evaluation only
                           tbb::task_arena arena(options.threads > 0 ? options.threads : tbb::task_arena::automatic);
                           summary["true_ortho_vs_truth"] = EvaluateTrueOrtho(textured, *sim_dir / "truth" / "ortho.tif",
                                                                              *sim_dir / "truth" / "classes.tif", arena);
                         }
                         WriteFileAtomic(out / "texture" / "run_summary.json", summary.dump(2) + "\n");
                         return summary;
                       },
                       st);
    }, &report);
  }

  // 6. Georegistration of the model to the dataset's reference LIDAR (and its true ortho to the reference
  // ortho); the registered mesh and cameras go beside. On a simulation, scored against the model's best
  // fit to the true surface.
  {
    StageRecord stage{"georegister", "", 0, "issue #7: altitude/std grids + mutual information, 7-DOF refinement", ordered_json::object()};
    const GeoregisterOptions go;
    const OrthoRegisterOptions oo;
    GeoregisterOptions copy = go;
    OrthoRegisterOptions ocopy = oo;
    Announce(++index, total, "georegister", "model vs reference LIDAR");
    const bool have_mesh = fs::exists(out / "reconstruct" / "mesh.ply") && Produced(report, "reconstruct");
    RunStage(stage, have_mesh ? NoLidarNote(dataset) : "no reconstructed mesh", [&](StageRecord* st) {
      GeoregisterRequest req;
      req.model = out / "reconstruct" / "mesh.ply";
      req.lidar = dataset.Resolve(dataset.products.at("lidar"));
      req.cameras = out / "calibrate" / "cameras.json";
      const auto ortho = dataset.products.find("ortho");
      if (ortho != dataset.products.end() && fs::exists(out / "texture" / "ortho.tif") && fs::exists(dataset.Resolve(ortho->second))) {
        req.model_ortho = out / "texture" / "ortho.tif";
        req.reference_ortho = dataset.Resolve(ortho->second);
      }
      req.out = out / "georegister";
      req.threads = options.threads;
      const json inputs = {{"stage", "georegister"}, {"version", WAMI_VERSION},
                           {"mesh", Fingerprint(json::parse(ReadFileText(out / "run_state" / "reconstruct.json")))},
                           {"cameras", Fingerprint(json::parse(ReadFileText(out / "calibrate" / "cameras.json")))},
                           {"lidar", {req.lidar.string(), fs::file_size(req.lidar)}},
                           {"ortho", req.model_ortho.empty() ? "" : req.reference_ortho.string()},
                           {"options", FieldsToJson(ListFields(copy))}, {"ortho_options", FieldsToJson(ListFields(ocopy))}};
      RunRecordedStage(out, options.force, inputs,
                       {"georegister/transform.json", "georegister/georegister_report.json", "georegister/cameras_registered.json",
                        "georegister/run_summary.json"},
                       "georegister/run_summary.json",
                       [&] {
                         ordered_json summary = RunGeoregister(go, oo, req);
                         summary.erase("options");
                         summary.erase("ortho_options");
                         if (sim_dir && fs::exists(*sim_dir / "truth" / "dsm.tif")) {  // evaluation only
                           std::optional<OrthoShift> ortho;
                           if (summary.contains("georegister_2d")) {
                             const auto& g = summary["georegister_2d"];
                             ortho = OrthoShift{{g["translation_m"][0].get<double>(), g["translation_m"][1].get<double>()},
                                                {g["pivot"][0].get<double>(), g["pivot"][1].get<double>(), 0.0}};
                           }
                           std::optional<Sim3d> true_from_frame;  // where the calibrated imagery puts things
                           if (fs::exists(*sim_dir / "truth" / "mesh.ply"))
                             true_from_frame = TrueFromCalibratedFrame(out / "calibrate" / "cameras.json", *sim_dir / "truth" / "truth.json");
                           summary["vs_truth"] = EvaluateGeoregistration(go, req.model, SimilarityFromJson(summary["georegister_3d"]["transform"]),
                                                                         *sim_dir / "truth" / "dsm.tif", ortho, req.threads, true_from_frame,
                                                                         SimilarityFromJson(summary["frame_registration"]));
                         }
                         WriteFileAtomic(out / "georegister" / "run_summary.json", summary.dump(2) + "\n");
                         return summary;
                       },
                       st);
    }, &report);
  }

  // 6. Moving target detection against the textured model; on a simulation, scored against its movers.
  {
    StageRecord stage{"detect", "", 0, "issue #9: 3D change detection against the textured model", ordered_json::object()};
    DetectOptions dop;
    dop.depth_pictures = true;
    DetectOptions copy = dop;
    Announce(++index, total, "detect", fmt::format("{} frames", dataset.frames.size()));
    const bool have_model = fs::exists(out / "texture" / "texture_model.bin") && Produced(report, "texture");
    RunStage(stage, have_model ? "" : "no texture model", [&](StageRecord* st) {
      const json inputs = {{"stage", "detect"}, {"version", WAMI_VERSION},
                           {"cameras", Fingerprint(json::parse(ReadFileText(out / "calibrate" / "cameras.json")))},
                           {"model", Fingerprint(json::parse(ReadFileText(out / "run_state" / "texture.json")))},
                           {"registration", StageFingerprints(out, {"georegister"})},
                           {"options", FieldsToJson(ListFields(copy))}};
      RunRecordedStage(out, options.force, inputs,
                       {"detect/detections.geojson", "detect/detections.csv", "detect/tracks.geojson", "detect/structures.geojson", "detect/run_summary.json"},
                       "detect/run_summary.json",
                       [&] {
                         const CameraSet cams = ReadCameraSet(out / "calibrate" / "cameras.json");
                         TexturedModel model = LoadTexturedModel(out / "texture" / "texture_model.bin", 8, options.threads);
                         DetectResult r = Detect(dop, dataset, cams, &model, out / "detect", options.threads);
                         // Positions on the reference's datum when the model was georegistered (the frame's
                         // GPS datum offset, metres, would be in them otherwise).
                         const std::optional<PositionRegistration> registration = PositionRegistrationOf(out, report);
                         if (registration) {
                           const Sim3d& to_ref = registration->ref_from_frame;
                           for (Detection& d : r.detections) d.world = to_ref * (d.world + dataset.origin) - dataset.origin;
                           for (Track& t : r.tracks)
                             for (Eigen::Vector3d& p : t.points) p = to_ref * (p + dataset.origin) - dataset.origin;
                           for (UnmodelledStructure& u : r.structures)  // at the dataset origin's height: a registration's tilt of 0.01 deg moves x, y by a few cm
                             u.at = (to_ref * Eigen::Vector3d(u.at.x() + dataset.origin.x(), u.at.y() + dataset.origin.y(), dataset.origin.z()) - dataset.origin).head<2>();
                         }
                         WriteDetections(out / "detect", dataset, r);
                         ordered_json summary = r.report.ToJson();
                         summary["positions_georegistered"] = registration.has_value();
                         if (registration)
                           summary["positions_horizontal_from"] = registration->horizontal_from_ortho ? "3d-to-2d (the true ortho against the reference ortho)" : "3d";
                         summary.erase("frames");  // per frame: detect/detect_report.json
                         if (sim_dir && fs::exists(*sim_dir / "truth" / "movers.csv")) {  // evaluation only
                           std::vector<std::int64_t> frames;
                           for (const FrameReport& f : r.report.frames)
                             if (f.skipped.empty()) frames.push_back(f.frame);
                           summary["vs_truth"] = ScoreDetections(r.detections, ReadMoversCsv(*sim_dir / "truth" / "movers.csv"),
                                                                 ReadCameraSet(*sim_dir / "truth" / "truth.json"), dataset, frames,
                                                                 ReadRaster(*sim_dir / "truth" / "dsm.tif"));
                         }
                         WriteFileAtomic(out / "detect" / "run_summary.json", summary.dump(2) + "\n");
                         return summary;
                       },
                       st);
    }, &report);
  }

  // 7. Accuracy against the reference LIDAR: every LIDAR point's distance to the (registered) mesh.
  {
    StageRecord stage{"evaluate", "", 0, "issue #8: LIDAR-to-mesh distances (exact), histogram, error map", ordered_json::object()};
    const LidarToMeshOptions eo;
    LidarToMeshOptions copy = eo;
    Announce(++index, total, "evaluate", "LIDAR-to-mesh distances");
    const bool registered = Produced(report, "georegister");
    const fs::path mesh = registered ? out / "georegister" / "model_registered.ply" : out / "reconstruct" / "mesh.ply";
    const bool have_mesh = fs::exists(mesh) && Produced(report, "reconstruct");
    RunStage(stage, have_mesh ? NoLidarNote(dataset) : "no reconstructed mesh", [&](StageRecord* st) {
      const fs::path lidar_path = dataset.Resolve(dataset.products.at("lidar"));
      const json inputs = {{"stage", "evaluate"}, {"version", WAMI_VERSION},
                           {"mesh", Fingerprint(json::parse(ReadFileText(out / "run_state" / (registered ? "georegister.json" : "reconstruct.json"))))},
                           {"registered", registered}, {"lidar", {lidar_path.string(), fs::file_size(lidar_path)}},
                           {"cameras", Fingerprint(json::parse(ReadFileText(out / "calibrate" / "cameras.json")))},
                           {"scored_cameras", "calibrate/cameras.json"}, {"dem", "reconstruct/dem.tif"},
                           {"stages", StageFingerprints(out, {"reconstruct", "texture", "georegister", "detect"})},
                           {"options", FieldsToJson(ListFields(copy))}};
      RunRecordedStage(out, options.force, inputs,
                       {"evaluate/evaluate_report.json", "evaluate/histogram.png", "evaluate/run_summary.json"},
                       "evaluate/run_summary.json",
                       [&] {
                         EvaluateRequest req;
                         req.mesh = mesh;
                         req.lidar = lidar_path;
                         req.out = out / "evaluate";
                         req.threads = options.threads;
                         if (sim_dir && fs::exists(*sim_dir / "truth" / "truth.json")) {  // evaluation only
                           // The calibration's own accuracy, and beside it the georegistered cameras' (the frame registration's error
                           // in their frame, and their mount as re-estimated in the reference's frame).
                           req.cameras = out / "calibrate" / "cameras.json";
                           req.truth_cameras = *sim_dir / "truth" / "truth.json";
                           req.dataset = dataset_path;  // the INS records: the mount the cameras show relative to them
                           if (registered && fs::exists(out / "georegister" / "cameras_registered.json"))
                             req.registered_cameras = out / "georegister" / "cameras_registered.json";
                         }
                         if (sim_dir && fs::exists(*sim_dir / "truth" / "dsm.tif") && fs::exists(out / "reconstruct" / "dem.tif")) {
                           req.dem = out / "reconstruct" / "dem.tif";
                           req.truth_dsm = *sim_dir / "truth" / "dsm.tif";
                           if (fs::exists(*sim_dir / "truth" / "classes.tif")) req.truth_classes = *sim_dir / "truth" / "classes.tif";
                           if (registered) req.transform = out / "georegister" / "transform.json";
                         }
                         if (sim_dir && fs::exists(*sim_dir / "truth" / "mesh.ply") && fs::is_directory(out / "reconstruct" / "depth")) {
                           req.depth_maps = out / "reconstruct" / "depth";
                           req.truth_mesh = *sim_dir / "truth" / "mesh.ply";
                           if (registered) req.transform = out / "georegister" / "transform.json";
                         }
                         ordered_json summary = RunEvaluate(eo, req);
                         // One place for every score against truth: the other stages' own, gathered.
                         for (const StageRecord& st : report.stages)
                           if (st.summary.contains("vs_truth")) summary["stages_vs_truth"][st.name] = st.summary["vs_truth"];
                         if (TrueOrthoVsTruth(report)) summary["stages_vs_truth"]["texture"] = *TrueOrthoVsTruth(report);
                         WriteFileAtomic(out / "evaluate" / "evaluate_report.json", summary.dump(2) + "\n");
                         summary.erase("options");
                         summary["mesh_registered"] = registered;
                         WriteFileAtomic(out / "evaluate" / "run_summary.json", summary.dump(2) + "\n");
                         return summary;
                       },
                       st);
    }, &report);
  }

  report.total_seconds = Seconds(t0);
  report.peak_memory_mb = PeakMemoryMb();
  report.report_html = WriteRunReport(out, report, dataset, sim_dir);
  report.total_seconds = Seconds(t0);
  WriteFileAtomic(out / "summary.json", report.ToJson().dump(2) + "\n");
  std::fprintf(stderr, "wami run: report %s\n", report.report_html.c_str());
  return report;
}

}  // namespace wami

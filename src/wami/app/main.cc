// The single `wami` binary: one dispatcher, one thin subcommand per stage.
#include <CLI/CLI.hpp>
#include <glog/logging.h>
#include <malloc.h>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <optional>

#include "spdlog/spdlog.h"
#include "wami/app/info.h"
#include "wami/app/json_config.h"
#include "wami/core/error.h"
#include "wami/core/logging.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"
#include "wami/core/progress.h"
#include "wami/calibrate/calibrate.h"
#include "wami/calibrate/import_clif.h"
#include "wami/reconstruct/reconstruct.h"
#include "wami/io/dataset_io.h"
#include "wami/pipeline/run.h"
#include "wami/simulate/simulate.h"
#include "wami/io/mesh_io.h"
#include "wami/evaluate/lidar_to_mesh.h"
#include "wami/georegister/georegister.h"
#include "wami/texture/texture.h"
#include "wami/detect/detect.h"

namespace {

constexpr int kExitUsage = 2;     // bad command line: unknown option, missing file, bad value
constexpr int kExitFailure = 1;   // the work failed (bad input file, ...)

// A boolean flag whose help text states its default (CLI11 shows defaults of valued options only).
CLI::Option* AddFlag(CLI::App* app, const std::string& names, bool& value, const std::string& help) {
  return app->add_flag(names, value, help + " (default: " + (value ? "on" : "off") + ")");
}

// Every field of an options struct as `--dotted.name VALUE`, bound to the field, its default in the help.
template <class Options>
void AddOptionFields(CLI::App* app, Options& options, const std::string& prefix = "") {
  for (const wami::OptionField& f : wami::ListFields(options))
    std::visit([&](auto* p) { app->add_option("--" + prefix + f.name, *p, f.help)->default_str(wami::FieldValueString(f)); },
               f.ref);
}

int RunInfo(const std::vector<std::string>& files, const wami::InfoOptions& options) {
  int status = 0;
  nlohmann::ordered_json all = nlohmann::ordered_json::array();
  // Many files: show progress on stderr (a live line on a terminal, a few log lines otherwise).
  std::optional<wami::Progress> progress;
  if (files.size() >= 20) progress.emplace("wami info", std::int64_t(files.size()), "files");
  for (const auto& file : files) {
    if (progress) progress->Advance();
    try {
      auto summary = wami::SummarizeFile(file, options);
      if (options.json) all.push_back(summary);
      else std::cout << wami::FormatSummary(summary);
    } catch (const wami::Error& e) {
      std::cerr << "wami info: " << e.what() << "\n";
      status = kExitFailure;
    }
  }
  if (options.json) std::cout << (all.size() == 1 ? all[0] : all).dump(2) << "\n";
  return status;
}

// `wami simulate`: preset, then the --config file, then explicit --section.field flags.
struct SimulateCommand {
  std::string preset = "demo";
  std::string config;
  std::string out;
  int threads = 0;
  bool dump_config = false;
  wami::SimulateOptions defaults;  // bound to the flags' help only
  std::vector<std::pair<wami::OptionField, CLI::Option*>> flags;
  std::map<std::string, std::string> values;

  void Register(CLI::App* app) {
    app->add_option("--preset", preset, "demo (60 frames, 1024 x 768, 500 m city), test (tiny), clif (4016 x 2672, ~900 frames)");
    app->add_option("--config", config, "JSON file of simulator options, e.g. {\"orbit\": {\"frames\": 30}}")
        ->check(CLI::ExistingFile);
    app->add_option("--out", out, "output folder (dataset.json, frames/, reference/, truth/)");
    app->add_option("--threads", threads, "worker threads, 0 = all cores");
    AddFlag(app, "--dump-config", dump_config, "print the resolved options as JSON and exit");
    for (const wami::OptionField& f : wami::ListFields(defaults)) {
      CLI::Option* opt = app->add_option("--" + f.name, values[f.name], f.help);
      opt->default_str(wami::FieldValueString(f));
      opt->type_name(std::visit(
          [](auto* p) -> std::string {
            using T = std::remove_pointer_t<decltype(p)>;
            if constexpr (std::is_same_v<T, bool>) return "BOOL";
            else if constexpr (std::is_same_v<T, double>) return "FLOAT";
            else if constexpr (std::is_same_v<T, std::string>) return "TEXT";
            else return "INT";
          },
          f.ref));
      opt->group("Simulator options (defaults of the demo preset; the same names in --config)");
      flags.emplace_back(f, opt);
    }
  }

  int Run() {
    std::vector<std::pair<std::string, std::string>> overrides;
    for (const auto& [field, opt] : flags)
      if (opt->count() > 0) overrides.emplace_back(field.name, values[field.name]);
    wami::SimulateOptions options = wami::ResolveSimulateOptions(preset, config, overrides);
    const auto fields = wami::ListFields(options);
    if (dump_config) {
      std::cout << wami::FieldsToJson(fields).dump(2) << "\n";
      return 0;
    }
    if (out.empty()) throw wami::InvalidOption("simulate: --out FOLDER is required");
    const wami::SimulateReport report = wami::Simulate(options, out, threads, true);
    std::cout << report.ToJson().dump(2) << "\n";
    return 0;
  }
};

}  // namespace

int main(int argc, char** argv) {
#ifdef __GLIBC__
  // Frame-sized buffers (made and freed every frame) are kept in the heap and not handed back to the
  // kernel after each frame: mapped and faulted in anew, they cost detection up to 40 % of its time beside
  // a 1 GB texture model, and calibration a fifth of its CPU time on 4016 x 2672 frames (SIFT's doubled
  // first octave of a 3000 x 3000 ground view is 144 MB a layer: 5.3 M page faults for 16 frames, 0.9 M
  // now). One arena for every thread, because a worker thread's arena cannot hold a block above 64 MB
  // and maps it (measured: no change in reconstruct or detect time). Blocks above 256 MB (models,
  // rasters, filter state) are still mapped on their own and returned when freed.
  mallopt(M_ARENA_MAX, 1);
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
#endif
  CLI::App app{"wami: wide-area motion imagery exploitation (calibrate, reconstruct, texture, georegister,\n"
               "evaluate, detect). Every subcommand's options can also come from --config FILE.json.",
               "wami"};
  app.option_defaults()->always_capture_default();
  app.config_formatter(std::make_shared<wami::JsonConfig>());
  app.set_config("--config", "", "read options from a JSON file: {\"option\": value, \"subcommand\": {...}}");
  app.set_version_flag("--version", std::string(WAMI_VERSION));
  int verbosity = 0;
  bool quiet = false;
  app.add_flag("-v,--verbose", verbosity, "more log output (-vv: trace)");
  app.add_flag("-q,--quiet", quiet, "log only warnings and errors");
  app.require_subcommand(1);
  app.allow_config_extras(CLI::config_extras_mode::error);

  wami::InfoOptions info_options;
  std::vector<std::string> info_files;
  CLI::App* info = app.add_subcommand(
      "info", "summarise files: LAS, PLY, OBJ, GeoTIFF/DTED and other GDAL rasters, images (+ world file),\n"
              "dataset manifests, CRS (.wkt/.prj), KRTD cameras, AFRL POS records, world files");
  info->allow_config_extras(CLI::config_extras_mode::error);
  info->add_option("files", info_files, "files (or dataset folders) to summarise")->required()->check(CLI::ExistingPath);
  AddFlag(info, "--json", info_options.json, "print JSON instead of text");
  AddFlag(info, "--stats,!--no-stats", info_options.stats, "read all data for statistics (else headers only)");

  SimulateCommand simulate_command;
  CLI::App* simulate = app.add_subcommand(
      "simulate", "simulate a CLIF-like WAMI collection with its ground truth (docs/simulator.md)");
  simulate->allow_config_extras(CLI::config_extras_mode::error);
  simulate_command.Register(simulate);

  wami::RunOptions run_options;
  std::string run_seed;
  CLI::App* run = app.add_subcommand(
      "run", "chain the stages over one output folder (resumable: finished stages are not recomputed) and\n"
             "write report.html; with --preset, simulate the collection first");
  run->allow_config_extras(CLI::config_extras_mode::error);
  run->add_option("dataset", run_options.dataset, "dataset folder or dataset.json (or use --preset)");
  run->add_option("--preset", run_options.preset, "simulate first: demo, test or clif");
  run->add_option("--config", run_options.sim_config, "simulator options as JSON (with --preset)")->check(CLI::ExistingFile);
  run->add_option("--seed", run_seed, "simulator seed (with --preset)");
  run->add_option("--out", run_options.out, "output folder");
  AddFlag(run, "--force", run_options.force, "recompute every stage even when up to date");
  run->add_option("--threads", run_options.threads, "worker threads, 0 = all cores");
  run->add_flag("!--no-lidar-focal", run_options.lidar_focal,
                "do not calibrate the focal length from a first reconstruction's scale against the dataset's LIDAR (and reference ortho)");

  wami::ImportOptions import_options;
  std::string import_out;
  CLI::App* import = app.add_subcommand(
      "import", "turn a folder of frames with AFRL POS records (CLIF 2006/2007) into a dataset, checking the\n"
                "POS altitude unit against the imagery's stare geometry (docs/import.md)");
  import->allow_config_extras(CLI::config_extras_mode::error);
  import->add_option("--images", import_options.images, "folder of frames")->required();
  import->add_option("--pos", import_options.pos, "folder of POS records (.txt), named like the frames")->required();
  import->add_option("--out", import_out, "dataset folder to write")->required();
  AddOptionFields(import, import_options);

  wami::CalibrateOptions calibrate_options;
  std::string calibrate_dataset, calibrate_out, calibrate_focal_registration;
  CLI::App* calibrate = app.add_subcommand(
      "calibrate", "refine every frame's camera, the shared intrinsics and the boresight: perspective-corrected\n"
                   "features, guided matching over the whole orbit, bundle adjustment with GPS/INS priors");
  calibrate->allow_config_extras(CLI::config_extras_mode::error);
  calibrate->add_option("dataset", calibrate_dataset, "dataset folder or dataset.json")->required();
  calibrate->add_option("--out", calibrate_out, "output folder (cameras.json, colmap/, calibrate_report.json)")->required();
  calibrate->add_option("--keyframe-interval", calibrate_options.keyframe_interval_s, "seconds between keyframes");
  calibrate->add_option("--ground-z", calibrate_options.ground_z, "terrain plane height (world z); default: from the stare geometry");
  calibrate->add_option("--max-features", calibrate_options.features.max_features, "SIFT features per keyframe");
  calibrate->add_option("--max-view-side", calibrate_options.features.max_side,
                        "ground views (perspective-corrected frames) at most this many pixels a side");
  calibrate->add_option("--between-view-side", calibrate_options.between_view_side,
                        "the frames between keyframes' ground views at most this many pixels a side (0: as the keyframes'); "
                        "smaller is faster on large frames, slightly less accurate");
  calibrate->add_option("--keyframe-view-scale", calibrate_options.keyframe_view_scale,
                        "pixel of the keyframes' ground views, in units of the frame's GSD (finer localises the keypoints better)");
  calibrate->add_option("--bootstrap-iterations", calibrate_options.bootstrap_iterations,
                        "passes of warp -> match -> adjust over the keyframes, each with the cameras and terrain of the last");
  calibrate->add_flag("!--no-terrain-model", calibrate_options.terrain_model,
                      "every pass warps onto the plane ground_z (no terrain model of the last pass's tie points)");
  calibrate->add_option("--terrain-dem", calibrate_options.terrain_dem,
                        "a DEM (GeoTIFF, DTED; the dataset's CRS) every pass warps the views onto, instead of the plane and the tie points' model");
  calibrate->add_option("--terrain-cell", calibrate_options.terrain_cell_m, "terrain model cell, m (the median tie-point height in it)");
  calibrate->add_option("--search-radius", calibrate_options.matching.search_radius_m, "first matching window around the metadata's prediction, m; 0 = from the stare spread");
  calibrate->add_option("--threads", calibrate_options.bundle.threads, "bundle adjustment threads");
  calibrate->add_option("--k1-sigma", calibrate_options.bundle.k1_sigma, "1-sigma of the prior pulling k1 towards the nominal camera's");
  calibrate->add_option("--k2-sigma", calibrate_options.bundle.k2_sigma, "1-sigma of the prior pulling k2 towards the nominal camera's");
  calibrate->add_option("--k2-corner-sigma-px", calibrate_options.bundle.k2_corner_sigma_px,
                        "the k2 prior's 1-sigma is also at most this many pixels of k2's shift of the farthest image corner");
  calibrate->add_option("--focal-prior-px", calibrate_options.bundle.focal_prior_px,
                        "a prior on the focal length, pixels (a lab calibration); with --focal-prior-sigma-px");
  calibrate->add_option("--focal-prior-sigma-px", calibrate_options.bundle.focal_prior_sigma_px,
                        "1-sigma of that prior, pixels; 0 = no prior");
  calibrate->add_option("--focal-from-registration", calibrate_focal_registration,
                        "wami georegister output folder (with --cameras) of a model made with an earlier calibration: its\n"
                        "scale against the LIDAR (its true ortho's against a reference ortho, where that was registered too)\n"
                        "fixes the focal length (f / scale; docs/calibrate.md)");
  calibrate->add_option("--refine-rounds", calibrate_options.refine_rounds,
                        "rounds of aligning the keyframes' tie-point observations on their full-resolution frames, each followed by "
                        "an adjustment; 0 = none");
  calibrate->add_option("--weight-iterations", calibrate_options.weight_iterations,
                        "after each refinement: adjustments with each class of observations weighted by its fit");
  calibrate->add_flag("--absolute-weights", calibrate_options.absolute_weights,
                      "those weights as estimated (plain keypoints 1), not normalised: the images outweigh the GPS/INS priors more");
  calibrate->add_option("--patch-half-size", calibrate_options.patch_refine.half_size, "half side of the aligned patches, pixels");
  calibrate->add_option("--patch-min-ncc", calibrate_options.patch_refine.min_ncc,
                        "an aligned observation is taken at this normalised cross-correlation or more");
  calibrate->add_flag("--refine-principal-point", calibrate_options.bundle.refine_principal_point,
                      "refine the principal point too (in a narrow field of view it trades for the attitude)");
  calibrate->add_option("--ins-noise", calibrate_options.ins_noise_deg, "INS drift model: white attitude noise per record, deg");
  calibrate->add_option("--gps-noise", calibrate_options.gps_noise_m, "GPS drift model: white position noise per record, m");
  calibrate->add_option("--gps-drift", calibrate_options.gps_drift_m_per_sqrt_s,
                        "GPS drift model: random walk of the GPS bias, m per sqrt(s); 0 = records independent");
  calibrate->add_option("--ins-drift", calibrate_options.ins_drift_deg_per_sqrt_s,
                        "INS drift model: attitude random walk, deg per sqrt(s); 0 = records independent");
  calibrate->add_flag("!--interpolate-between-keyframes", calibrate_options.resect_between_keyframes,
                      "frames between keyframes keep the interpolated camera (no resection against the tie points)");
  calibrate->add_option("--min-resection-points", calibrate_options.min_resection_points,
                        "fewest 2D-3D correspondences a frame between keyframes is resected from");
  calibrate->add_flag("!--no-wide-retry", calibrate_options.resection_wide_retry,
                      "a frame between keyframes that finds too few tie points keeps the interpolated camera (no second, wide try)");
  calibrate->add_option("--resection-radius", calibrate_options.resection_radius_m,
                        "matching window of the frames between keyframes around their start camera, m");
  calibrate->add_flag("!--no-tracking", calibrate_options.track_between_keyframes,
                      "frames the resection leaves keep the interpolated camera (no tracking through consecutive frames)");
  calibrate->add_option("--track-anchors", calibrate_options.track_anchors,
                        "solved frames on either side of a stretch of frames left by the resection that anchor its tracking");

  wami::ReconstructOptions reconstruct_options;
  std::string reconstruct_dataset, reconstruct_cameras, reconstruct_out;
  int reconstruct_threads = 0;
  CLI::App* reconstruct = app.add_subcommand(
      "reconstruct", "dense per-pixel 3D by particle filtering over many frames: fused cloud with per-point\n"
                     "uncertainty (LAS, PLY), 2.5D mesh (PLY, OBJ), DEM + uncertainty (GeoTIFF), DTED (docs/reconstruct.md)");
  reconstruct->allow_config_extras(CLI::config_extras_mode::error);
  reconstruct->add_option("dataset", reconstruct_dataset, "dataset folder or dataset.json")->required();
  reconstruct->add_option("--cameras", reconstruct_cameras, "camera file (wami calibrate's cameras.json)")->required();
  reconstruct->add_option("--out", reconstruct_out, "output folder")->required();
  reconstruct->add_option("--threads", reconstruct_threads, "worker threads, 0 = all cores");
  AddOptionFields(reconstruct, reconstruct_options);

  wami::TextureOptions texture_options;
  std::string texture_dataset, texture_cameras, texture_mesh, texture_model, texture_out;
  int texture_threads = 0;
  CLI::App* texture = app.add_subcommand(
      "texture", "statistical texture model of a mesh from every frame (per-texel grey-level histograms after\n"
                 "per-frame gain/offset), true ortho GeoTIFF and pictures (docs/texture.md)");
  texture->allow_config_extras(CLI::config_extras_mode::error);
  texture->add_option("dataset", texture_dataset, "dataset folder or dataset.json")->required();
  texture->add_option("--cameras", texture_cameras, "camera file (wami calibrate's cameras.json)")->required();
  texture->add_option("--mesh", texture_mesh, "mesh in the dataset's CRS (PLY or OBJ; wami reconstruct's mesh.ply)");
  texture->add_option("--model", texture_model, "existing texture_model.bin to add this collection's frames to (instead of --mesh)");
  texture->add_option("--out", texture_out, "output folder")->required();
  texture->add_option("--threads", texture_threads, "worker threads, 0 = all cores");
  AddOptionFields(texture, texture_options);

  wami::DetectOptions detect_options;
  std::string detect_dataset, detect_cameras, detect_out;
  std::vector<std::string> detect_models;
  int detect_threads = 0;
  CLI::App* detect = app.add_subcommand(
      "detect", "moving target detection with 3D parallax mitigation: every frame against the textured model\n"
                "rendered from its camera (or --method 2d: homography + median background baseline);\n"
                "GeoJSON + CSV detections, overlays with red crosshairs (docs/detect.md)");
  detect->allow_config_extras(CLI::config_extras_mode::error);
  detect->add_option("dataset", detect_dataset, "dataset folder or dataset.json")->required();
  detect->add_option("--cameras", detect_cameras, "camera file (wami calibrate's cameras.json)")->required();
  detect->add_option("--model", detect_models,
                     "texture model (wami texture's folder, with its view-sector models if any, or a texture_model.bin); needed by "
                     "--method 3d. Several (models of one scene learned from different directions): each frame is searched with "
                     "the one learned most from its direction")
      ->take_all();
  std::string detect_structures;
  detect->add_option("--structures", detect_structures,
                     "structures.geojson of an earlier wami detect run: the tall structures the model lacks, known from the first frame");
  detect->add_option("--out", detect_out, "output folder")->required();
  detect->add_option("--threads", detect_threads, "worker threads, 0 = all cores");
  AddOptionFields(detect, detect_options);

  wami::RenderRequest render_request;
  std::string render_camera;
  wami::GeoregisterOptions georegister_options;
  wami::OrthoRegisterOptions ortho_register_options;
  wami::GeoregisterRequest georegister_request;
  CLI::App* georegister = app.add_subcommand(
      "georegister", "register a model (cloud or mesh) to LIDAR: altitude/std grids, mutual information coarse to fine,\n"
                     "altitude, robust 7-DOF refinement; and/or its true ortho to a reference orthophoto (docs/georegister.md)");
  georegister->allow_config_extras(CLI::config_extras_mode::error);
  georegister->add_option("--model", georegister_request.model, "model to register: .ply/.las cloud or .ply/.obj mesh (wami reconstruct's)");
  georegister->add_option("--lidar", georegister_request.lidar, "reference LIDAR (.las or .ply) in a projected CRS");
  georegister->add_option("--cameras", georegister_request.cameras, "camera file (wami.cameras) to move with the model");
  georegister->add_option("--model-ortho", georegister_request.model_ortho, "the model's true ortho GeoTIFF (wami texture's ortho.tif) for 3D-to-2D");
  georegister->add_option("--reference-ortho", georegister_request.reference_ortho, "reference orthophoto (GeoTIFF, or JPEG/PNG with a world file)");
  georegister->add_option("--out", georegister_request.out, "output folder")->required();
  georegister->add_option("--threads", georegister_request.threads, "worker threads, 0 = all cores");
  AddOptionFields(georegister, georegister_options);
  AddOptionFields(georegister, ortho_register_options, "ortho.");

  wami::LidarToMeshOptions evaluate_options;
  wami::EvaluateRequest evaluate_request;
  CLI::App* evaluate = app.add_subcommand(
      "evaluate", "LIDAR-to-mesh accuracy: every LIDAR point's distance to the mesh (exact, or the paper's 3-nearest-vertex\n"
                  "facet), statistics, histogram CSV/PNG, error map GeoTIFF/PNG, points with distances as LAS; against simulator\n"
                  "truth: cameras, DEM, depth uncertainty's calibration (docs/evaluate.md)");
  evaluate->allow_config_extras(CLI::config_extras_mode::error);
  evaluate->add_option("--mesh", evaluate_request.mesh, "mesh (PLY/OBJ), e.g. wami georegister's model_registered.ply");
  evaluate->add_option("--lidar", evaluate_request.lidar, "reference LIDAR (.las or .ply) in the mesh's CRS");
  evaluate->add_option("--cameras", evaluate_request.cameras, "estimated cameras (wami.cameras) to score against --truth-cameras");
  evaluate->add_option("--truth-cameras", evaluate_request.truth_cameras, "the simulator's truth/truth.json (its truth/mesh.ply gives the points)");
  evaluate->add_option("--registered-cameras", evaluate_request.registered_cameras,
                       "with --cameras and --truth-cameras: georegistered cameras (wami georegister's cameras_registered.json) scored the same way");
  evaluate->add_option("--dataset", evaluate_request.dataset, "dataset folder or dataset.json: --cameras' centres against its GPS fixes");
  evaluate->add_option("--dem", evaluate_request.dem, "DEM GeoTIFF to score against --truth-dsm (wami reconstruct's dem.tif)");
  evaluate->add_option("--truth-dsm", evaluate_request.truth_dsm, "the simulator's truth/dsm.tif");
  evaluate->add_option("--truth-classes", evaluate_request.truth_classes, "the simulator's truth/classes.tif (per-class statistics)");
  evaluate->add_option("--depth-maps", evaluate_request.depth_maps, "wami reconstruct's depth/ folder: its uncertainty's calibration against --truth-mesh");
  evaluate->add_option("--truth-mesh", evaluate_request.truth_mesh, "the simulator's truth/mesh.ply");
  evaluate->add_option("--transform", evaluate_request.transform, "wami georegister's transform.json, applied to the DEM and depth maps first");
  evaluate->add_option("--model", evaluate_request.model, "the unregistered model (wami reconstruct's mesh.ply): scores --transform against --truth-dsm");
  evaluate->add_option("--detections", evaluate_request.detections, "wami detect's output folder (detections.csv, detect_report.json)");
  evaluate->add_option("--truth-movers", evaluate_request.truth_movers, "the simulator's truth/movers.csv (its collection around it)");
  evaluate->add_flag("--score-nearest-first", evaluate_request.score_nearest_first,
                     "detections: match nearest pairs first over all movers, standing ones too (the scoring before 2026-12-24; default: targets first)");
  evaluate->add_option("--out", evaluate_request.out, "output folder")->required();
  evaluate->add_option("--threads", evaluate_request.threads, "worker threads, 0 = all cores");
  AddOptionFields(evaluate, evaluate_options);

  CLI::App* render = app.add_subcommand(
      "render", "render the textured model to a camera (expected grey, spread, range, normal, mask) or as a\n"
                "true ortho GeoTIFF (docs/texture.md)");
  render->add_option("model", render_request.model, "texture_model.bin or the folder holding it")->required();
  render->add_option("--cameras", render_request.cameras, "camera file (wami.cameras) holding the view");
  render->add_option("--camera,--frame", render_camera,
                     "frame id of the camera in --cameras to render, or a camera file (wami.cameras) holding one camera");
  AddFlag(render, "--ortho", render_request.ortho, "render a true orthophoto instead of a camera view");
  render->add_option("--gsd", render_request.gsd_m, "ortho pixel size, m (0 = the texel size)");
  render->add_option("--out", render_request.out, "output folder")->required();
  render->add_option("--threads", render_request.threads, "worker threads, 0 = all cores");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::string message = e.what();
    for (char& c : message)
      if (c == '\n') c = ' ';
    std::string command = "wami";
    for (const CLI::App* sub : app.get_subcommands()) command += " " + sub->get_name();
    std::cerr << command << ": error: " << message << " (see '" << command << " --help')\n";
    return kExitUsage;
  }
  wami::ConfigureLogging(quiet ? -1 : verbosity);
  // Ceres logs through glog: its solver's step retries and rank notes are not the user's business
  // (they reach the report as convergence and uncertainty fields); -v shows them.
  FLAGS_logtostderr = true;
  FLAGS_minloglevel = verbosity > 0 ? google::GLOG_WARNING : google::GLOG_ERROR;
  google::InitGoogleLogging(argv[0]);

  try {
    if (*info) {
      info_options.Check();
      return RunInfo(info_files, info_options);
    }
    if (*simulate) return simulate_command.Run();
    if (*calibrate) {
      const wami::Dataset ds = wami::ReadDataset(calibrate_dataset);
      if (!calibrate_focal_registration.empty())
        spdlog::info("calibrate: focal length {:.2f} px from the registration in {}",
                     wami::FocalPriorFromRegistration(wami::ReadRegistrationScale(calibrate_focal_registration), &calibrate_options.bundle),
                     calibrate_focal_registration);
      const wami::CalibrateResult result = wami::Calibrate(calibrate_options, ds);
      wami::WriteCalibration(calibrate_out, ds, result);
      std::cout << result.ToJson().dump(2) << "\n";
      return 0;
    }
    if (*reconstruct) {
      reconstruct_options.Check();
      const wami::Dataset ds = wami::ReadDataset(reconstruct_dataset);
      const wami::CameraSet cams = wami::ReadCameraSet(reconstruct_cameras);
      wami::ReconstructResult result = wami::Reconstruct(reconstruct_options, ds, cams, reconstruct_threads);
      wami::WriteReconstruction(reconstruct_out, reconstruct_options, ds, result);
      std::cout << result.report.ToJson().dump(2) << "\n";
      return 0;
    }
    if (*texture) {
      texture_options.Check();
      if (texture_mesh.empty() == texture_model.empty()) throw wami::InvalidOption("texture: give exactly one of --mesh and --model");
      const wami::Dataset ds = wami::ReadDataset(texture_dataset);
      const wami::CameraSet cams = wami::ReadCameraSet(texture_cameras);
      std::unique_ptr<wami::TextureModel> existing;
      wami::TriangleMesh mesh;
      if (!texture_model.empty()) existing = std::make_unique<wami::TextureModel>(wami::TextureModel::Load(texture_model));
      else mesh = wami::ReadMesh(texture_mesh);
      if (texture_options.view_sectors != 0 && existing) throw wami::InvalidOption("texture: view_sectors needs --mesh (it builds new models)");
      wami::TextureReport report;
      const wami::TexturedModel textured =
          wami::BuildTexture(texture_options, ds, cams, mesh, std::move(existing), &report, texture_threads);
      wami::WriteViewSectors(texture_options, ds, cams, mesh, texture_out, &report, texture_threads);
      wami::WriteTexture(texture_out, texture_options, textured, report, texture_threads);
      std::cout << report.ToJson().dump(2) << "\n";
      return 0;
    }
    if (*detect) {
      detect_options.Check();
      if (detect_options.method == "3d" && detect_models.empty()) throw wami::InvalidOption("detect: --method 3d needs --model (wami texture's output)");
      const wami::Dataset ds = wami::ReadDataset(detect_dataset);
      const wami::CameraSet cams = wami::ReadCameraSet(detect_cameras);
      if (!detect_structures.empty()) detect_options.known_structures = wami::ReadStructuresGeoJson(detect_structures, ds);
      std::vector<wami::DetectModel> models;
      for (const std::string& m : detect_models)
        for (const std::filesystem::path& p : wami::TextureModelFiles(m)) models.push_back(wami::DetectModel::FromFile(p));
      const wami::DetectResult result = wami::Detect(detect_options, ds, cams, std::move(models), detect_out, detect_threads);
      wami::WriteDetections(detect_out, ds, result);
      nlohmann::ordered_json summary = result.report.ToJson();
      summary.erase("frames");  // per frame: detect_report.json
      std::cout << summary.dump(2) << "\n";
      return 0;
    }
    if (*georegister) {
      nlohmann::ordered_json summary = wami::RunGeoregister(georegister_options, ortho_register_options, georegister_request);
      summary.erase("options");
      summary.erase("ortho_options");
      std::cout << summary.dump(2) << "\n";
      return 0;
    }
    if (*evaluate) {
      nlohmann::ordered_json summary = wami::RunEvaluate(evaluate_options, evaluate_request);
      summary.erase("options");
      std::cout << summary.dump(2) << "\n";
      return 0;
    }
    if (*render) {
      if (!render_camera.empty()) {
        const bool is_id = render_camera.find_first_not_of("-0123456789") == std::string::npos;
        if (is_id) render_request.frame = std::stoll(render_camera);
        else if (render_request.cameras.empty()) render_request.cameras = render_camera;
        else throw wami::InvalidOption("render: --camera names a file and --cameras another; give one");
      }
      std::cout << wami::RenderToFiles(render_request).dump(2) << "\n";
      return 0;
    }
    if (*import) {
      const wami::ImportReport report = wami::ImportPosCollection(import_options, import_out);
      std::cout << report.ToJson().dump(2) << "\n";
      return 0;
    }
    if (*run) {
      if (!run_seed.empty()) run_options.sim_overrides.emplace_back("seed", run_seed);
      const wami::RunReport report = wami::RunPipeline(run_options);
      std::cout << report.ToJson().dump(2) << "\n";
      return report.failures.empty() ? 0 : kExitFailure;
    }
  } catch (const wami::InvalidOption& e) {
    std::cerr << "wami: invalid option: " << e.what() << "\n";
    return kExitUsage;
  } catch (const wami::Error& e) {
    std::cerr << "wami: " << e.what() << "\n";
    return kExitFailure;
  } catch (const std::bad_alloc&) {
    std::cerr << "wami: out of memory\n";
    return kExitFailure;
  } catch (const std::exception& e) {
    std::cerr << "wami: unexpected error: " << e.what() << "\n";
    return kExitFailure;
  }
  return 0;
}

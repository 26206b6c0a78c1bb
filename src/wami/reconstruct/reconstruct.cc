#include "wami/reconstruct/reconstruct.h"

#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <set>

#include "spdlog/fmt/fmt.h"
#include "spdlog/spdlog.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/progress.h"
#include "wami/core/random.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/obj.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/reconstruct/depth_map_io.h"
#include "wami/sensor/geodesy.h"
#include "wami/sensor/stare.h"

namespace wami {

void ReconstructOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("reconstruct: " + what); };
  if (references < 1) fail(fmt::format("references must be >= 1, got {}", references));
  if (max_neighbours < 1) fail(fmt::format("max_neighbours must be >= 1, got {}", max_neighbours));
  if (!(max_baseline_deg > 0 && max_baseline_deg < 180)) fail("max_baseline_deg must be in (0, 180)");
  if (!(min_baseline_deg >= 0 && min_baseline_deg < max_baseline_deg)) fail("min_baseline_deg must be in [0, max_baseline_deg)");
  if (!(scale > 0 && scale <= 1)) fail(fmt::format("scale must be in (0, 1], got {}", scale));
  if (!(smoothing_sigma_px >= 0 && smoothing_sigma_px <= 10)) fail("smoothing_sigma_px must be in [0, 10]");
  if (!std::isnan(ground_z) && !std::isfinite(ground_z)) fail("ground_z must be finite or NaN");
  filter.Check();
  fusion.Check();
  surface.Check();
}

nlohmann::ordered_json ReconstructReport::ToJson() const {
  nlohmann::ordered_json j;
  j["ground_z"] = ground_z;
  nlohmann::ordered_json refs = nlohmann::ordered_json::array();
  for (const auto& r : references)
    refs.push_back({{"frame", r.frame_id}, {"neighbours", r.neighbours}, {"baselines_deg", r.baselines_deg},
                    {"informed_fraction", r.informed_fraction}, {"seconds", r.seconds}});
  j["references"] = refs;
  j["warnings"] = warnings;
  j["fusion"] = {{"candidates", fusion.candidates}, {"dropped_uncertain", fusion.uncertain},
                 {"dropped_inconsistent", fusion.inconsistent}, {"kept", fusion.kept}};
  j["points"] = points;
  j["mesh_vertices"] = mesh_vertices;
  j["mesh_faces"] = mesh_faces;
  j["dem_size"] = {dem_cols, dem_rows};
  j["dted_file"] = dted_file;
  j["input_megapixels"] = input_megapixels;
  j["megapixels_per_second"] = megapixels_per_second;
  j["filter_state_mb_per_reference"] = peak_filter_bytes / 1e6;
  j["seconds"] = {{"filter", filter_seconds}, {"fusion", fusion_seconds}, {"surface", surface_seconds},
                  {"total", total_seconds}};
  return j;
}

namespace {

struct Usable {
  std::size_t index;  // into dataset.frames
  Rigid3d pose;
};

}  // namespace

ReconstructResult Reconstruct(const ReconstructOptions& options, const Dataset& ds, const CameraSet& cameras,
                              int threads) {
  options.Check();
  const auto t_start = std::chrono::steady_clock::now();
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  ReconstructResult result;
  ReconstructReport& report = result.report;

  std::vector<Usable> usable;
  for (const FrameWithCamera& f : FramesWithCameras(ds, cameras, "reconstruct", &report.warnings))
    usable.push_back({f.index, f.cam_from_world});
  if (usable.size() < 2) throw Error(fmt::format("reconstruct: {} frames with cameras; at least 2 are needed", usable.size()));

  double ground_z = options.ground_z;
  if (std::isnan(ground_z) && cameras.terrain_z) {
    ground_z = *cameras.terrain_z;
    spdlog::info("reconstruct: terrain prior plane z = {:.1f} m (calibration's tie points)", ground_z);
  }
  if (std::isnan(ground_z)) {
    std::vector<Rigid3d> poses;
    double mean_z = 0;
    for (const Usable& u : usable) poses.push_back(u.pose), mean_z += u.pose.Inverse().translation.z();
    mean_z /= double(usable.size());
    const StareFit fit = FitStareGround(poses, -500, std::min(4000.0, mean_z - 300));
    if (!std::isfinite(fit.spread_m))
      throw Error("reconstruct: the cameras do not look down at a common ground; give --ground-z");
    ground_z = fit.ground_z;
    spdlog::info("reconstruct: terrain prior plane z = {:.1f} m (aim points within {:.0f} m RMS)", ground_z, fit.spread_m);
  }
  report.ground_z = ground_z;

  // Reference frames spread evenly; their neighbours by viewing angle about the reference's aim point.
  const int ref_count = std::min<int>(options.references, int(usable.size()));
  std::vector<std::size_t> refs;
  for (int k = 0; k < ref_count; ++k) refs.push_back(std::min(usable.size() - 1, std::size_t((k + 0.5) * usable.size() / ref_count)));
  refs.erase(std::unique(refs.begin(), refs.end()), refs.end());
  struct Plan {
    std::size_t ref;
    std::vector<std::pair<double, std::size_t>> frames;  // angle (deg), usable index
  };
  std::vector<Plan> plans;
  std::int64_t total_updates = 0;
  for (std::size_t r : refs) {
    Plan plan{r, {}};
    const auto aim = AimPoint(usable[r].pose, ground_z);
    if (!aim) {
      report.warnings.push_back(fmt::format("reference frame {} does not look down; skipped", ds.frames[usable[r].index].id));
      continue;
    }
    const Eigen::Vector3d to_ref = (usable[r].pose.Inverse().translation - *aim).normalized();
    std::vector<std::pair<double, std::size_t>> candidates;
    for (std::size_t f = 0; f < usable.size(); ++f) {
      if (f == r) continue;
      const Eigen::Vector3d xc = usable[f].pose * *aim;
      if (xc.z() <= 0) continue;
      const auto px = cameras.intrinsics.Project(xc);
      if (!px || !cameras.intrinsics.InImage(*px)) continue;  // the frame does not see the reference's centre
      const double angle = RadToDeg(std::acos(std::clamp(to_ref.dot((usable[f].pose.Inverse().translation - *aim).normalized()), -1.0, 1.0)));
      if (angle >= options.min_baseline_deg && angle <= options.max_baseline_deg) candidates.emplace_back(angle, f);
    }
    std::sort(candidates.begin(), candidates.end());
    if (candidates.empty()) {
      report.warnings.push_back(fmt::format("reference frame {} has no usable neighbours within {} deg; skipped",
                                            ds.frames[usable[r].index].id, options.max_baseline_deg));
      spdlog::warn("reconstruct: {}", report.warnings.back());
      continue;
    }
    if (int(candidates.size()) <= options.max_neighbours) {
      plan.frames = candidates;
    } else {  // spread evenly over the angles, keeping the order
      for (int k = 0; k < options.max_neighbours; ++k)
        plan.frames.push_back(candidates[std::size_t(std::lround(double(k) * (candidates.size() - 1) / (options.max_neighbours - 1)))]);
      plan.frames.erase(std::unique(plan.frames.begin(), plan.frames.end()), plan.frames.end());
    }
    total_updates += std::int64_t(plan.frames.size());
    plans.push_back(std::move(plan));
  }
  if (plans.empty()) throw Error("reconstruct: no reference frame has usable neighbours");

  std::map<std::size_t, MatchView> cache;
  std::set<std::size_t> unreadable;  // frames whose image did not read: skipped wherever they were planned
  auto view_of = [&](std::size_t f) -> const MatchView* {
    auto it = cache.find(f);
    if (it != cache.end()) return &it->second;
    if (unreadable.count(f)) return nullptr;
    const FrameRecord& rec = ds.frames[usable[f].index];
    cv::Mat image;
    try {
      image = ReadImage(ds.Resolve(rec.image));
    } catch (const Error& e) {
      unreadable.insert(f);
      report.warnings.push_back(fmt::format("frame {}: skipped: {}", rec.id, e.what()));
      spdlog::warn("reconstruct: {}", report.warnings.back());
      return nullptr;
    }
    return &cache.emplace(f, MakeMatchView(image, cameras.intrinsics, usable[f].pose, rec.id, options.scale,
                                           options.smoothing_sigma_px)).first->second;
  };

  Progress progress("reconstruct", total_updates, "frames");
  std::vector<cv::Mat> ref_images;
  const auto t_filter = std::chrono::steady_clock::now();
  for (const Plan& plan : plans) {
    const auto t_ref = std::chrono::steady_clock::now();
    // Keep only the views this reference needs.
    for (auto it = cache.begin(); it != cache.end();) {
      const bool needed = it->first == plan.ref ||
                          std::any_of(plan.frames.begin(), plan.frames.end(), [&](const auto& f) { return f.second == it->first; });
      it = needed ? std::next(it) : cache.erase(it);
    }
    ReferenceReport rr;
    rr.frame_id = ds.frames[usable[plan.ref].index].id;
    bool estimated = false;
    arena.execute([&] {
      const MatchView* ref_view = view_of(plan.ref);
      if (!ref_view) {
        for (std::size_t i = 0; i < plan.frames.size(); ++i) progress.Advance();
        return;
      }
      DepthFilter filter(options.filter, *ref_view, ground_z, Hash(std::uint64_t(options.seed), std::uint64_t(rr.frame_id)));
      report.peak_filter_bytes = std::max(report.peak_filter_bytes, double(filter.StateBytes()));
      double informed = 0;
      for (const auto& [angle, f] : plan.frames) {
        progress.Advance();
        const MatchView* view = view_of(f);
        if (!view) continue;
        const FrameUpdateStats st = filter.Update(*view);
        informed += st.informed_fraction;
        report.input_megapixels += double(view->width()) * view->height() / 1e6;
        rr.neighbours.push_back(view->frame_id);
        rr.baselines_deg.push_back(angle);
      }
      if (rr.neighbours.empty()) return;
      rr.informed_fraction = informed / double(rr.neighbours.size());
      result.depth_maps.push_back(filter.Estimate());
      ref_images.push_back(ref_view->image);
      estimated = true;
    });
    if (!estimated) {
      report.warnings.push_back(fmt::format("reference frame {}: no depth map (its image or all its neighbours' did not read)", rr.frame_id));
      continue;
    }
    rr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_ref).count();
    report.references.push_back(std::move(rr));
  }
  progress.Finish();
  cache.clear();
  if (result.depth_maps.empty()) throw Error("reconstruct: no depth map: no reference frame's image, or none of its neighbours', could be read");
  report.filter_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_filter).count();
  report.megapixels_per_second = report.input_megapixels / std::max(1e-9, report.filter_seconds);

  const auto t_fusion = std::chrono::steady_clock::now();
  FusionOptions fusion = options.fusion;
  fusion.pixel_sigma_px = options.filter.pixel_sigma_px;
  arena.execute([&] { result.cloud = FuseDepthMaps(fusion, result.depth_maps, ref_images, &report.fusion); });
  report.fusion_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_fusion).count();
  report.points = result.cloud.size();
  if (result.cloud.empty()) throw Error("reconstruct: no point survived fusion (frames without texture or cameras that disagree)");

  const auto t_surface = std::chrono::steady_clock::now();
  result.grid = GridCloud(options.surface, result.cloud);
  result.mesh = MeshFromGrid(result.grid);
  report.surface_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_surface).count();
  report.mesh_vertices = result.mesh.vertices.size();
  report.mesh_faces = result.mesh.faces.size();
  report.dem_cols = result.grid.cols;
  report.dem_rows = result.grid.rows;
  report.total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  spdlog::info("reconstruct: {} points, mesh {} vertices / {} faces, {:.2f} input Mpx/s", report.points,
               report.mesh_vertices, report.mesh_faces, report.megapixels_per_second);
  return result;
}

void WriteReconstruction(const std::filesystem::path& out, const ReconstructOptions& options, const Dataset& ds,
                         ReconstructResult& result) {
  std::error_code ec;
  std::filesystem::create_directories(out / "depth", ec);
  if (ec) throw FileError(out.string(), "cannot create the folder: " + ec.message());
  const ProjectedCrs crs(ds.crs);
  const std::string wkt = crs.wkt();
  const Eigen::Vector3d origin = ds.origin;

  // Cloud: CRS coordinates in LAS (1.4, extra bytes for the uncertainty) and float32 + offset in PLY.
  PointCloud cloud = result.cloud;
  for (auto& p : cloud.xyz) p += origin;
  cloud.crs_wkt = wkt;
  WriteLas(out / "cloud.las", cloud);
  PlyWriteOptions ply;
  ply.float32 = true;
  ply.offset = origin;
  WritePlyPointCloud(out / "cloud.ply", cloud, ply);
  cloud = PointCloud();

  TriangleMesh mesh = result.mesh;
  for (auto& v : mesh.vertices) v += origin;
  mesh.crs_wkt = wkt;
  WritePlyMesh(out / "mesh.ply", mesh, ply);
  WriteObjMesh(out / "mesh.obj", mesh);

  WriteGeoTiff(out / "dem.tif", DemRaster(result.grid, origin, wkt));
  WriteGeoTiff(out / "dem_le90.tif", UncertaintyRaster(result.grid, origin, wkt));
  if (options.dted) {
    try {
      result.report.dted_file = WriteDtedTile(out, result.grid, origin, ds.crs);
    } catch (const Error& e) {
      result.report.warnings.push_back(std::string("no DTED tile: ") + e.what());
      spdlog::warn("reconstruct: no DTED tile: {}", e.what());
    }
  }
  // Per reference: the posterior's mode and its uncertainty, with the camera that reads them.
  for (const DepthMap& m : result.depth_maps) WriteDepthMap(out / "depth", m, origin, wkt);
  WriteFileAtomic(out / "reconstruct_report.json", result.report.ToJson().dump(2) + "\n");
}

}  // namespace wami

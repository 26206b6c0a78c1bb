#include "wami/calibrate/calibrate.h"

#include "wami/geometry/point_sets.h"

#include <fmt/format.h>

#include <tbb/parallel_for.h>

#include <atomic>
#include <chrono>
#include <map>
#include <numeric>

#include "spdlog/spdlog.h"
#include "wami/calibrate/navigation.h"
#include "wami/core/error.h"
#include "wami/core/progress.h"
#include "wami/core/statistics.h"
#include "wami/core/file_util.h"
#include "wami/io/cameras_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/geodesy.h"

namespace wami {

void CalibrateOptions::Check() const {
  if (!(keyframe_interval_s >= 0)) throw InvalidOption(fmt::format("calibrate: keyframe_interval_s must be >= 0, got {}", keyframe_interval_s));
  features.Check();
  if (!(keyframe_view_scale >= 0.25 && keyframe_view_scale <= 4))
    throw InvalidOption(fmt::format("calibrate: keyframe_view_scale must be in [0.25, 4], got {}", keyframe_view_scale));
  MatchOptions m = matching;
  if (m.search_radius_m == 0) m.search_radius_m = 60;  // 0 = automatic
  m.Check();
  bundle.Check();
  if (!(gps_sigma_m >= 0) || !(attitude_sigma_deg >= 0)) throw InvalidOption("calibrate: prior sigmas must be >= 0");
  if (!(ins_noise_deg >= 0 && ins_noise_deg < 10) || !(ins_drift_deg_per_sqrt_s >= 0 && ins_drift_deg_per_sqrt_s < 10))
    throw InvalidOption("calibrate: ins_noise_deg and ins_drift_deg_per_sqrt_s must be in [0, 10)");
  if (ins_drift_deg_per_sqrt_s > 0 && !(ins_noise_deg > 0))
    throw InvalidOption("calibrate: the INS drift model (ins_drift_deg_per_sqrt_s > 0) needs ins_noise_deg > 0");
  if (!(gps_noise_m >= 0 && gps_noise_m < 100) || !(gps_drift_m_per_sqrt_s >= 0 && gps_drift_m_per_sqrt_s < 100))
    throw InvalidOption("calibrate: gps_noise_m and gps_drift_m_per_sqrt_s must be in [0, 100)");
  if (gps_drift_m_per_sqrt_s > 0 && !(gps_noise_m > 0))
    throw InvalidOption("calibrate: the GPS drift model (gps_drift_m_per_sqrt_s > 0) needs gps_noise_m > 0");
  if (min_track_length < 2) throw InvalidOption("calibrate: min_track_length must be >= 2");
  if (!(resection_radius_m > 0)) throw InvalidOption(fmt::format("calibrate: resection_radius_m must be > 0, got {}", resection_radius_m));
  if (resection_rounds < 1) throw InvalidOption(fmt::format("calibrate: resection_rounds must be >= 1, got {}", resection_rounds));
  if (min_resection_points < 6) throw InvalidOption(fmt::format("calibrate: min_resection_points must be >= 6, got {}", min_resection_points));
  if (track_anchors < 1) throw InvalidOption(fmt::format("calibrate: track_anchors must be >= 1, got {}", track_anchors));
  if (!(track_max_shift_sigma > 0))
    throw InvalidOption(fmt::format("calibrate: track_max_shift_sigma must be > 0, got {}", track_max_shift_sigma));
  if (!(track_radius_m > 0)) throw InvalidOption(fmt::format("calibrate: track_radius_m must be > 0, got {}", track_radius_m));
  if (track_span < 1) throw InvalidOption(fmt::format("calibrate: track_span must be >= 1, got {}", track_span));
  if (bootstrap_iterations < 1 || bootstrap_iterations > 10)
    throw InvalidOption(fmt::format("calibrate: bootstrap_iterations must be in [1, 10], got {}", bootstrap_iterations));
  if (!(bootstrap_radius_m > 0)) throw InvalidOption(fmt::format("calibrate: bootstrap_radius_m must be > 0, got {}", bootstrap_radius_m));
  if (!(terrain_cell_m >= 1 && terrain_cell_m <= 1000))
    throw InvalidOption(fmt::format("calibrate: terrain_cell_m must be in [1, 1000], got {}", terrain_cell_m));
  if (refine_rounds < 0 || refine_rounds > 5) throw InvalidOption(fmt::format("calibrate: refine_rounds must be in [0, 5], got {}", refine_rounds));
  if (between_view_side != 0 && (between_view_side < 64 || between_view_side > 20000))
    throw InvalidOption(fmt::format("calibrate: between_view_side must be 0 or in [64, 20000], got {}", between_view_side));
  if (weight_iterations < 0 || weight_iterations > 5)
    throw InvalidOption(fmt::format("calibrate: weight_iterations must be in [0, 5], got {}", weight_iterations));
  patch_refine.Check();
}

namespace {

struct UnionFind {
  std::vector<int> parent;
  explicit UnionFind(int n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) { return parent[x] == x ? x : parent[x] = Find(parent[x]); }
  void Join(int a, int b) { parent[Find(a)] = Find(b); }
};

// Per frame of `bp`: the observations within `outlier_px` and their reprojection RMS.
struct FrameFit {
  std::vector<int> kept;
  std::vector<double> rms_px;
};
FrameFit FitPerFrame(const BundleProblem& bp, const std::vector<double>& residuals, double outlier_px) {
  FrameFit fit{std::vector<int>(bp.frames.size(), 0), std::vector<double>(bp.frames.size(), 0.0)};
  for (std::size_t o = 0; o < residuals.size(); ++o)
    if (residuals[o] <= outlier_px) ++fit.kept[bp.observations[o].frame], fit.rms_px[bp.observations[o].frame] += residuals[o] * residuals[o];
  for (std::size_t i = 0; i < bp.frames.size(); ++i) fit.rms_px[i] = fit.kept[i] > 0 ? std::sqrt(fit.rms_px[i] / fit.kept[i]) : 0;
  return fit;
}

// The terrain model of an adjustment's tie points: those with two or more observations within
// outlier_px (a point the adjustment rejected says nothing about the terrain), inside the keyframes'
// ground footprint, and within max(50 m, 10 robust sigmas) of the points' median height: nearly
// parallel rays (frames close together on the orbit) put a few points kilometres off, up to the cameras.
TerrainModel TerrainOfTiePoints(const BundleProblem& bp, double outlier_px, double cell_m, const Eigen::AlignedBox2d& footprint) {
  const std::vector<double> residuals = bp.ResidualsPx();
  std::vector<int> good(bp.points.size(), 0);
  for (std::size_t o = 0; o < residuals.size(); ++o)
    if (residuals[o] <= outlier_px) ++good[bp.observations[o].point];
  std::vector<Eigen::Vector3d> points;
  for (std::size_t p = 0; p < bp.points.size(); ++p)
    if (good[p] >= 2 && footprint.contains(bp.points[p].head<2>())) points.push_back(bp.points[p]);
  if (points.empty()) return {};
  std::vector<double> z;
  for (const auto& x : points) z.push_back(x.z());
  const double median = Median(z);
  for (double& v : z) v = std::abs(v - median);
  const double reach = std::max(50.0, 10 * 1.4826 * Median(z));
  std::erase_if(points, [&](const Eigen::Vector3d& x) { return std::abs(x.z() - median) > reach; });
  return TerrainFromPoints(points, cell_m);
}

// A stretch of frames the resection left, with the solved frames on either side: every frame matched
// to its next `span` frames, the matches chained into tracks, and one local bundle adjustment of the
// stretch's poses (under their GPS/INS priors about `start`) and the tracks' points, with the solved
// frames (`start[i].fixed`) held where they are and the intrinsics and boresight as the full-orbit
// adjustment left them. What each frame of the stretch got: its pose, the observations it kept and their
// RMS (frames the adjustment does not tie to the solved ones: kept == 0).
struct StretchFrame {
  BundleFrame solved;
  int kept = 0;
  double rms_px = 0;
};

std::vector<StretchFrame> TrackStretch(const CalibrateOptions& options, const Dataset& ds, const BundleProblem& model,
                                       const GroundFeatureOptions& fo, const TerrainModel& terrain, const MatchOptions& mo,
                                       const std::vector<int>& window,
                                       const std::vector<BundleFrame>& start, const std::vector<AttitudeLink>& links,
                                       const std::vector<CentreLink>& centre_links, std::vector<std::string>* unreadable) {
  const int w = int(window.size());
  std::vector<StretchFrame> out(w);
  const Eigen::Matrix3d body_from_camera = model.BodyFromCamera();
  std::vector<GroundFeatures> features(w);
  tbb::parallel_for(0, w, [&](int i) {
    if (!(*unreadable)[i].empty()) return;  // known not to read: not tried again
    try {
      features[i] = DetectGroundFeatures(ReadImage(ds.Resolve(ds.frames[window[i]].image)), model.intrinsics,
                                         CamFromWorld(start[i], body_from_camera), fo, &terrain);
    } catch (const std::exception& e) {
      (*unreadable)[i] = e.what();  // no features: the frame takes no part, its neighbours match past it
    }
  });
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < w; ++i)
    for (int j = i + 1; j < std::min(w, i + 1 + options.track_span); ++j) pairs.emplace_back(i, j);
  std::vector<PairMatches> matches(pairs.size());
  tbb::parallel_for(std::size_t(0), pairs.size(), [&](std::size_t p) {
    matches[p] = MatchGroundFeatures(features[pairs[p].first], features[pairs[p].second], mo);
  });
  std::vector<int> offset(w + 1, 0);
  for (int i = 0; i < w; ++i) offset[i + 1] = offset[i] + int(features[i].size());
  UnionFind uf(offset[w]);
  for (std::size_t p = 0; p < pairs.size(); ++p)
    for (const auto& [a, b] : matches[p].matches) uf.Join(offset[pairs[p].first] + a, offset[pairs[p].second] + b);
  std::map<int, std::vector<std::pair<int, int>>> groups;  // root -> (window frame, feature)
  for (int i = 0; i < w; ++i)
    for (int a = 0; a < int(features[i].size()); ++a) groups[uf.Find(offset[i] + a)].push_back({i, a});

  BundleProblem local;
  local.intrinsics = model.intrinsics;
  local.body_from_camera_nominal = model.body_from_camera_nominal;
  local.boresight = model.boresight;
  local.frames = start;
  local.attitude_links = links;
  local.centre_links = centre_links;
  std::vector<Rigid3d> cams(w);
  for (int i = 0; i < w; ++i) cams[i] = CamFromWorld(start[i], body_from_camera);
  for (const auto& [root, members] : groups) {
    if (members.size() < 2) continue;
    std::vector<char> seen(w, 0);
    bool conflict = false, free = false;
    for (const auto& [i, a] : members) conflict |= seen[i]++ > 0, free |= !start[i].fixed;
    if (conflict || !free) continue;
    std::vector<Eigen::Vector3d> centres, dirs;
    for (const auto& [i, a] : members) {
      const Eigen::Matrix3d wc = cams[i].RotationMatrix().transpose();
      centres.push_back(-(wc * cams[i].translation));
      dirs.push_back(wc * model.intrinsics.Unproject(features[i].pixel[a]));
    }
    const auto x = TriangulateRays(centres, dirs);
    if (!x) continue;
    bool behind = false;  // near-parallel rays of a wrong match can meet behind a camera
    for (const auto& [i, a] : members) behind |= (cams[i] * *x).z() <= 0;
    if (behind) continue;
    const int p = int(local.points.size());
    local.points.push_back(*x);
    for (const auto& [i, a] : members) local.observations.push_back({i, p, features[i].pixel[a]});
  }
  if (int(local.observations.size()) < 2 * options.min_resection_points) return out;
  BundleOptions bo = options.bundle;
  bo.refine_focal = bo.refine_principal_point = bo.refine_distortion = bo.refine_boresight = false;
  bo.threads = 1;
  AdjustBundle(bo, &local);

  // Kept: within outlier_px. The stretch counts only where enough of its points are also seen, and
  // explained, by a solved frame: otherwise its poses float on their priors.
  const std::vector<double> r = local.ResidualsPx();
  std::vector<char> seen_fixed(local.points.size(), 0), seen_free(local.points.size(), 0);
  for (std::size_t o = 0; o < r.size(); ++o) {
    if (r[o] > options.bundle.outlier_px) continue;
    const BundleObservation& ob = local.observations[o];
    (start[ob.frame].fixed ? seen_fixed : seen_free)[ob.point] = 1;
  }
  int tied = 0;
  for (std::size_t p = 0; p < local.points.size(); ++p) tied += seen_fixed[p] && seen_free[p];
  if (tied < options.min_resection_points) return out;
  const FrameFit fit = FitPerFrame(local, r, options.bundle.outlier_px);
  for (int i = 0; i < w; ++i) {
    if (start[i].fixed) continue;
    out[i] = {local.frames[i], fit.kept[i], fit.rms_px[i]};
  }
  return out;
}

}  // namespace

const char* CameraSourceName(CameraSource source) {
  switch (source) {
    case CameraSource::kKeyframe: return "keyframe";
    case CameraSource::kResected: return "resected";
    case CameraSource::kTracked: return "tracked";
    case CameraSource::kInterpolated: return "interpolated";
    case CameraSource::kNone: break;
  }
  return "none";
}

CalibrateResult Calibrate(const CalibrateOptions& options, const Dataset& ds) {
  options.Check();
  if (ds.frames.size() < 2) throw Error("calibrate: needs at least 2 frames");
  const ProjectedCrs crs(ds.crs);
  CalibrateResult result;
  const CameraRecord* camera = ds.FindCamera(ds.frames[0].camera_id);
  if (!camera) throw Error("calibrate: frame 0 has no camera record");
  const Eigen::Matrix3d mount = camera->mount.BodyFromCamera();

  // Keyframes: frames with GPS/INS whose image reads (an unreadable one passes the turn to the next).
  result.source.assign(ds.frames.size(), CameraSource::kNone);
  for (const FrameRecord& f : ds.frames) result.frame_ids.push_back(f.id);
  result.unreadable.assign(ds.frames.size(), std::string());
  double last = -1e300;
  for (int k = 0; k < int(ds.frames.size()); ++k) {
    if (!ds.frames[k].gps_ins) continue;
    if (ds.frames[k].time_s - last >= options.keyframe_interval_s - 1e-9) {
      try {
        ReadImage(ds.Resolve(ds.frames[k].image));
      } catch (const std::exception& e) {
        result.unreadable[k] = e.what();
        spdlog::warn("calibrate: frame {} skipped: {}", ds.frames[k].id, e.what());
        continue;
      }
      result.keyframes.push_back(k);
      last = ds.frames[k].time_s;
    }
  }
  const int n = int(result.keyframes.size());
  if (n < 2) throw Error("calibrate: fewer than 2 keyframes with GPS/INS metadata");
  const auto t_start = std::chrono::steady_clock::now();

  // Every frame's GPS position in the world frame (zero where it has no record).
  std::vector<Eigen::Vector3d> gps(ds.frames.size(), Eigen::Vector3d::Zero());
  for (std::size_t k = 0; k < ds.frames.size(); ++k)
    if (ds.frames[k].gps_ins) gps[k] = crs.ProjectedFromGeodetic(ds.frames[k].gps_ins->position) - ds.origin;

  BundleProblem bp;
  bp.intrinsics = camera->intrinsics;
  bp.distortion_prior_mean = {camera->intrinsics.params[camera_param::kK1], camera->intrinsics.params[camera_param::kK2]};
  bp.body_from_camera_nominal = mount;
  // Keyframe cameras from the metadata, and their priors.
  std::vector<Rigid3d> meta(n);
  double mean_height = 0;
  for (int i = 0; i < n; ++i) {
    const GpsInsRecord& nav = *ds.frames[result.keyframes[i]].gps_ins;
    BundleFrame bf;
    bf.world_from_body_ins = WorldFromBodyIns(nav, crs);
    bf.gps_centre = gps[result.keyframes[i]];
    bf.centre = bf.gps_centre;
    bf.gps_sigma_m = options.gps_sigma_m > 0 ? options.gps_sigma_m : (nav.position_sigma_m.maxCoeff() > 0 ? nav.position_sigma_m.maxCoeff() : 3.0);
    bf.attitude_sigma_rad = options.attitude_sigma_deg > 0 ? DegToRad(options.attitude_sigma_deg)
                            : (nav.attitude_sigma_rad.maxCoeff() > 0 ? nav.attitude_sigma_rad.maxCoeff() : DegToRad(0.3));
    bp.frames.push_back(bf);
    meta[i] = bp.CamFromWorld(i);  // no corrections yet: GPS/INS through the nominal mount
    mean_height += bf.gps_centre.z() / n;
  }
  const bool drift_model = options.ins_drift_deg_per_sqrt_s > 0;
  const double ins_white = DegToRad(options.ins_noise_deg), ins_walk = DegToRad(options.ins_drift_deg_per_sqrt_s);
  // The drift model's links between consecutive entries of `frames` (dataset frame indices, in time
  // order), none looser than the record sigma of the earlier frame (`record_sigma(i)`).
  auto consecutive_links = [&](const std::vector<int>& frames, const auto& record_sigma) {
    std::vector<AttitudeLink> links;
    if (drift_model)
      for (int i = 0; i + 1 < int(frames.size()); ++i)
        links.push_back({i, i + 1,
                         std::min(DriftLinkSigma(ins_white, ins_walk, ds.frames[frames[i + 1]].time_s - ds.frames[frames[i]].time_s),
                                  record_sigma(i))});
    return links;
  };
  // The GPS drift model's links, likewise: none looser than the two records' own priors allow.
  const bool gps_drift_model = options.gps_drift_m_per_sqrt_s > 0;
  auto consecutive_centre_links = [&](const std::vector<int>& frames, const auto& record_sigma) {
    std::vector<CentreLink> links;
    if (gps_drift_model)
      for (int i = 0; i + 1 < int(frames.size()); ++i)
        links.push_back({i, i + 1, gps[frames[i + 1]] - gps[frames[i]],
                         std::min(DriftLinkSigma(options.gps_noise_m, options.gps_drift_m_per_sqrt_s,
                                               ds.frames[frames[i + 1]].time_s - ds.frames[frames[i]].time_s),
                                  std::sqrt(2.0) * record_sigma(i))});
    return links;
  };
  bp.attitude_links = consecutive_links(result.keyframes, [&](int i) { return bp.frames[i].attitude_sigma_rad; });
  bp.centre_links = consecutive_centre_links(result.keyframes, [&](int i) { return bp.frames[i].gps_sigma_m; });
  // The terrain plane: given, or where the metadata cameras' axes meet (persistent stare). How tightly
  // they meet also says how far off the metadata is: the first matching window.
  const StareFit fit = FitStareGround(meta, -500, std::min(4000.0, mean_height - 300));
  result.ground_z = options.ground_z;
  if (!std::isfinite(result.ground_z)) {
    if (!std::isfinite(fit.spread_m)) throw Error("calibrate: the metadata cameras do not look at the ground; give --ground-z");
    result.ground_z = fit.ground_z;
  }
  double first_radius = options.matching.search_radius_m;
  if (first_radius == 0) first_radius = std::max(60.0, std::isfinite(fit.spread_m) ? 2 * fit.spread_m : 60.0);
  spdlog::info("calibrate: ground plane z = {:.0f} m; the metadata's aim points spread {:.0f} m RMS; first matching window {:.0f} m",
               result.ground_z, fit.spread_m, first_radius);
  GroundFeatureOptions fo = options.features;
  fo.ground_z = result.ground_z;
  GroundFeatureOptions keyframe_fo = fo;
  keyframe_fo.gsd_scale = options.keyframe_view_scale;
  GroundFeatureOptions between_fo = fo;  // the frames between keyframes
  if (options.between_view_side > 0) between_fo.max_side = options.between_view_side;
  std::vector<Rigid3d> cams = meta;
  Camera intrinsics = camera->intrinsics;
  BundleProblem previous;
  CalibrateResult previous_result;
  // The accepted pass's keyframe features and, per feature, its tie point (-1: none), for the frames
  // between keyframes.
  std::vector<GroundFeatures> kept_features;
  std::vector<std::vector<int>> kept_point_of;
  double metadata_rms = 0;  // reprojection RMS with the metadata cameras (the first pass's start)
  double features_seconds = 0, matching_seconds = 0, bundle_seconds = 0;  // over every pass
  TerrainModel terrain;  // empty: the plane ground_z
  if (!options.terrain_dem.empty()) {
    const Raster dem = ReadRaster(options.terrain_dem);
    CommonCrs(ds.crs, "dataset", dem.crs_wkt, "terrain DEM", "calibrate");
    terrain = TerrainFromRaster(dem, ds.origin, "calibrate: " + options.terrain_dem);
    // A fine DEM is a surface model, walls and all: warped onto it, the views stretch every wall across
    // the ground beside it. Its median per terrain cell is what the views share, as with the tie points.
    if (terrain.cell < options.terrain_cell_m) terrain = CoarsenTerrain(terrain, options.terrain_cell_m);
    spdlog::info("calibrate: every pass warps onto the DEM {} ({} x {} cells of {:.1f} m, z {:.0f} to {:.0f} m)", options.terrain_dem,
                 terrain.cols, terrain.rows, terrain.cell, terrain.Min() + ds.origin.z(), terrain.Max() + ds.origin.z());
  }
  TerrainModel kept_terrain;  // the one the accepted pass's features were found on
  Eigen::AlignedBox2d footprint;  // of the last pass's keyframe features on the ground
  // The last adjustment's fit, its k2 prior where the corner bound tightened it, and what it determined.
  auto log_adjustment = [&](const std::string& stage) {
    spdlog::info("calibrate {}: bundle adjustment {:.1f} -> {:.2f} px RMS over {} observations ({} dropped), {:.1f} s", stage,
                 result.bundle.initial_rms_px, result.bundle.final_rms_px, result.bundle.observations, result.bundle.dropped,
                 result.bundle.seconds);
    if (options.bundle.refine_distortion && result.bundle.k2_sigma < options.bundle.k2_sigma)
      spdlog::info("calibrate {}: k2 prior 1-sigma {:.3f} ({} px of k2's shift of the farthest image corner; k2_sigma {})", stage,
                   result.bundle.k2_sigma, options.bundle.k2_corner_sigma_px, options.bundle.k2_sigma);
    if (const BundleUncertainty& u = result.bundle.uncertainty; u.computed)
      spdlog::info("calibrate {}: focal {:.1f} +- {:.1f} px ({:.3f} %), boresight 1-sigma ({:.4f}, {:.4f}, {:.4f}) deg, covariance {:.1f} s",
                   stage, bp.intrinsics.fx(), u.focal_px, 100 * u.focal_px / bp.intrinsics.fx(), RadToDeg(u.boresight_rad.x()),
                   RadToDeg(u.boresight_rad.y()), RadToDeg(u.boresight_rad.z()), u.seconds);
  };
  for (int pass = 0; pass < options.bootstrap_iterations; ++pass) {
    // Perspective correction and matching with the cameras of the last pass, onto the terrain its tie
    // points found.
    if (pass > 0 && options.terrain_model && options.terrain_dem.empty()) {
      terrain = TerrainOfTiePoints(previous, options.bundle.outlier_px, options.terrain_cell_m, footprint);
      if (!terrain.empty())
        spdlog::info("calibrate pass {}: terrain model of the last pass's tie points, {} x {} cells of {:.0f} m, z {:.0f} to {:.0f} m",
                     pass + 1, terrain.cols, terrain.rows, terrain.cell, terrain.Min(), terrain.Max());
    }
    std::vector<GroundFeatures> features(n);
    result.features = 0;
    auto t_stage = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) {
      features[i] = DetectGroundFeatures(ReadImage(ds.Resolve(ds.frames[result.keyframes[i]].image)), intrinsics, cams[i], keyframe_fo,
                                         &terrain);
      result.features += int(features[i].size());
    }
    features_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_stage).count();
    t_stage = std::chrono::steady_clock::now();
    MatchOptions mo = options.matching;
    mo.search_radius_m = first_radius;
    if (pass > 0)
      mo.search_radius_m = std::min(mo.search_radius_m, std::max(options.bootstrap_radius_m, mo.search_radius_m / 4));
    std::vector<Eigen::AlignedBox2d> boxes(n);
    for (int i = 0; i < n; ++i)
      for (const auto& g : features[i].ground) boxes[i].extend(g);
    footprint.setEmpty();
    for (const auto& b : boxes) footprint.extend(b);
    std::vector<int> offset(n + 1, 0);
    for (int i = 0; i < n; ++i) offset[i + 1] = offset[i] + int(features[i].size());
    UnionFind uf(offset[n]);
    result.pairs_tried = result.pairs_matched = result.matches = result.loop_pairs = 0;
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j) {
        if (!boxes[i].intersects(boxes[j])) continue;
        ++result.pairs_tried;
        const PairMatches m = MatchGroundFeatures(features[i], features[j], mo);
        if (m.matches.empty()) continue;
        ++result.pairs_matched;
        result.matches += int(m.matches.size());
        if (j - i > n / 2) ++result.loop_pairs;
        for (const auto& [a, b] : m.matches) uf.Join(offset[i] + a, offset[j] + b);
      }
    matching_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_stage).count();
    // Tracks: one feature per keyframe at most; triangulated from the current cameras.
    bp.points.clear();
    bp.observations.clear();
    std::vector<std::vector<int>> point_of(n);
    for (int i = 0; i < n; ++i) point_of[i].assign(features[i].size(), -1);
    std::map<int, std::vector<std::pair<int, int>>> groups;  // root -> (keyframe, feature)
    for (int i = 0; i < n; ++i)
      for (int a = 0; a < int(features[i].size()); ++a) groups[uf.Find(offset[i] + a)].push_back({i, a});
    for (const auto& [root, members] : groups) {
      if (int(members.size()) < options.min_track_length) continue;
      std::vector<int> seen(n, 0);
      bool conflict = false;
      for (const auto& [i, a] : members) conflict |= seen[i]++ > 0;
      if (conflict) continue;
      std::vector<Eigen::Vector3d> centres, dirs;
      for (const auto& [i, a] : members) {
        const Eigen::Matrix3d wc = cams[i].RotationMatrix().transpose();
        centres.push_back(-(wc * cams[i].translation));
        dirs.push_back(wc * intrinsics.Unproject(features[i].pixel[a]));
      }
      const auto x = TriangulateRays(centres, dirs);
      if (!x) continue;
      if (pass > 0) {  // refined cameras: a track they cannot explain is a wrong one
        bool bad = false;
        for (const auto& [i, a] : members) {
          const auto px = intrinsics.Project(cams[i] * *x);
          bad |= !px || (*px - features[i].pixel[a]).norm() > options.bundle.coarse_loss_px;
        }
        if (bad) continue;
      }
      const int p = int(bp.points.size());
      bp.points.push_back(*x);
      for (const auto& [i, a] : members) {
        bp.observations.push_back({i, p, features[i].pixel[a]});
        point_of[i][a] = p;
      }
    }
    if (pass > 0 && bp.observations.size() < previous.observations.size() / 2) {
      // The refined cameras found much less than the last pass: keep the last pass.
      spdlog::warn("calibrate pass {}: only {} observations (last pass {}); keeping the last pass", pass + 1,
                   bp.observations.size(), previous.observations.size());
      bp = previous;
      result = previous_result;
      break;
    }
    result.tracks = int(bp.points.size());
    if (result.tracks < 10)
      throw Error(fmt::format("calibrate: only {} tracks across {} keyframes (pass {}); cannot adjust", result.tracks, n, pass + 1));
    spdlog::info("calibrate pass {}: {} keyframes, {} features, {}/{} pairs matched ({} closing the loop), {} matches, {} tracks",
                 pass + 1, n, result.features, result.pairs_matched, result.pairs_tried, result.loop_pairs, result.matches,
                 result.tracks);
    result.bundle = AdjustBundle(options.bundle, &bp);
    bundle_seconds += result.bundle.seconds;
    if (pass == 0) metadata_rms = result.bundle.initial_rms_px;
    log_adjustment(fmt::format("pass {}", pass + 1));
    for (int i = 0; i < n; ++i) cams[i] = bp.CamFromWorld(i);
    intrinsics = bp.intrinsics;
    previous = bp;
    previous_result = result;
    kept_features = std::move(features);
    kept_terrain = terrain;
    kept_point_of = std::move(point_of);
  }
  // The tie points' observations aligned on the keyframes' own pixels, and the keyframes adjusted again,
  // each class of observations weighted by how closely it fits (variance components).
  std::vector<cv::Mat> images;  // the keyframes', while the frames between them are aligned on them too
  if (options.refine_rounds > 0) {
    const auto t_refine = std::chrono::steady_clock::now();
    images.resize(n);
    tbb::parallel_for(0, n, [&](int i) { images[i] = ReadImage(ds.Resolve(ds.frames[result.keyframes[i]].image)); });
    result.patch_refine_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_refine).count();
    for (int round = 0; round < options.refine_rounds; ++round) {
      for (BundleObservation& o : bp.observations) o.weight = 1;
      result.patch_refine = RefineObservations(options.patch_refine, images, &bp);
      const PatchRefineSummary& pr = result.patch_refine;
      result.patch_refine_seconds += pr.seconds;
      spdlog::info("calibrate refinement {}: {} of {} observations of {} tie points aligned on the keyframes (median shift {:.2f} px), {:.1f} s",
                   round + 1, pr.refined, pr.observations, pr.points, pr.median_shift_px, pr.seconds);
      for (int w = 0; w <= options.weight_iterations; ++w) {
        if (w > 0) {
          result.class_weights = ClassWeights(bp.ResidualsPx(), pr.observation_class, options.bundle.outlier_px, !options.absolute_weights);
          for (std::size_t o = 0; o < bp.observations.size(); ++o) bp.observations[o].weight = result.class_weights[pr.observation_class[o]];
          spdlog::info("calibrate refinement {}: weights of the plain keypoints {:.2f}, the references {:.2f}, the aligned by match "
                       "{:.2f} / {:.2f} / {:.2f} / {:.2f}",
                       round + 1, result.class_weights[kPlainObservation], result.class_weights[kReferenceObservation],
                       result.class_weights[kAlignedObservation],
                       result.class_weights[kAlignedObservation + 1], result.class_weights[kAlignedObservation + 2],
                       result.class_weights[kAlignedObservation + 3]);
        }
        // The covariance only after the last adjustment: it is what the report keeps, and it costs seconds.
        BundleOptions bo = options.bundle;
        bo.uncertainty &= round + 1 == options.refine_rounds && w == options.weight_iterations;
        result.bundle = AdjustBundle(bo, &bp);
        bundle_seconds += result.bundle.seconds;
        log_adjustment(fmt::format("refinement {}", round + 1));
      }
    }
  }
  result.bundle.initial_rms_px = metadata_rms;
  result.features_seconds = features_seconds, result.matching_seconds = matching_seconds, result.bundle_seconds = bundle_seconds;
  const std::vector<double> keyframe_residuals = bp.ResidualsPx();
  {
    // Track lengths, and the loop closure: the tracks whose keyframes lie more than half the orbit apart
    // (seen at its start and again at its end), with their reprojection RMS.
    std::vector<int> length(bp.points.size(), 0), lo(bp.points.size(), n), hi(bp.points.size(), -1);
    for (const BundleObservation& o : bp.observations)
      ++length[o.point], lo[o.point] = std::min(lo[o.point], o.frame), hi[o.point] = std::max(hi[o.point], o.frame);
    result.track_length_histogram.assign(11, 0);
    for (int l : length) ++result.track_length_histogram[std::min(l, 10)];
    std::vector<double> lengths(length.begin(), length.end());
    if (!lengths.empty()) result.track_length_median = Median(lengths), result.track_length_max = *std::max_element(length.begin(), length.end());
    const std::vector<double>& r = keyframe_residuals;
    double sum2 = 0;
    std::vector<char> loop(bp.points.size(), 0);
    for (std::size_t p = 0; p < bp.points.size(); ++p) loop[p] = hi[p] - lo[p] > n / 2;
    for (std::size_t o = 0; o < r.size(); ++o)
      if (loop[bp.observations[o].point] && r[o] <= options.bundle.outlier_px) sum2 += r[o] * r[o], ++result.loop_observations;
    result.loop_tracks = int(std::count(loop.begin(), loop.end(), 1));
    result.loop_rms_px = result.loop_observations > 0 ? std::sqrt(sum2 / result.loop_observations) : 0;
  }
  // The tie points as adjusted, with the keyframe observations that fit them; grey values from the
  // keyframes' images where the refinement read them.
  {
    std::vector<TiePoint>& tp = result.tie_points;
    tp.assign(bp.points.size(), TiePoint{});
    std::vector<double> sum2(bp.points.size(), 0.0), grey(bp.points.size(), 0.0);
    for (std::size_t o = 0; o < bp.observations.size(); ++o) {
      const BundleObservation& ob = bp.observations[o];
      if (!(keyframe_residuals[o] <= options.bundle.outlier_px)) continue;
      tp[ob.point].observations.push_back({result.keyframes[ob.frame], ob.pixel});
      sum2[ob.point] += keyframe_residuals[o] * keyframe_residuals[o];
      if (!images.empty()) {
        const cv::Mat& im = images[ob.frame];
        const int x = std::clamp(int(std::lround(ob.pixel.x())), 0, im.cols - 1), y = std::clamp(int(std::lround(ob.pixel.y())), 0, im.rows - 1);
        grey[ob.point] += im.at<std::uint8_t>(y, x);
      }
    }
    std::size_t kept = 0;
    for (std::size_t p = 0; p < tp.size(); ++p) {
      const double m = double(tp[p].observations.size());
      if (m < 2) continue;
      tp[p].xyz = bp.points[p];
      tp[p].rms_px = std::sqrt(sum2[p] / m);
      tp[p].intensity = images.empty() ? -1.0 : grey[p] / m;
      if (kept != p) tp[kept] = std::move(tp[p]);  // (a self-move would empty its observations)
      ++kept;
    }
    tp.resize(kept);
  }
  // The terrain the tracks found (the automatically computed terrain model's first term): later stages'
  // prior, better than the stare plane when the camera does not stare (one camera of an array).
  if (!bp.points.empty()) {
    std::vector<double> z;
    for (const auto& x : bp.points) z.push_back(x.z());
    result.terrain_z = Median(std::move(z));
  }
  result.intrinsics = bp.intrinsics;
  result.body_from_camera = bp.BodyFromCamera();
  // The frames between keyframes are matched to the accepted pass's keyframe features, so they are
  // warped onto the same terrain: ground positions on two different models would disagree where the
  // models do.
  terrain = kept_terrain;
  if (!terrain.empty()) {
    result.terrain_cells = terrain.measured;
    result.terrain_cell_m = terrain.cell;
    result.terrain_min_z = terrain.Min(), result.terrain_max_z = terrain.Max();
  }

  // Every frame: keyframes from the adjustment; the others start from their metadata with the
  // corrections (attitude; centre minus GPS) of the nearest frames on either side that have a camera of
  // their own, interpolated in time, and are then resected against the tie points. Round after round
  // the frames resected become anchors for the rest, so the resection walks outwards from the keyframes.
  const int frames = int(ds.frames.size());
  result.cam_from_world.resize(frames);
  result.frame_points.assign(frames, 0);
  result.frame_rms_px.assign(frames, 0.0);
  {
    const FrameFit fit = FitPerFrame(bp, keyframe_residuals, options.bundle.outlier_px);
    for (int i = 0; i < n; ++i) result.frame_points[result.keyframes[i]] = fit.kept[i], result.frame_rms_px[result.keyframes[i]] = fit.rms_px[i];
  }
  std::vector<BundleFrame> state(frames);  // the frames with a camera of their own: as solved
  std::vector<char> anchored(frames, 0);
  std::vector<Eigen::Vector3d> anchor_delta(frames, Eigen::Vector3d::Zero()), anchor_shift(frames, Eigen::Vector3d::Zero());
  for (int i = 0; i < n; ++i) {
    const int k = result.keyframes[i];
    anchored[k] = 1;
    result.source[k] = CameraSource::kKeyframe;
    state[k] = bp.frames[i];
    anchor_delta[k] = bp.frames[i].attitude_correction;
    anchor_shift[k] = bp.frames[i].centre - bp.frames[i].gps_centre;
  }
  // A keyframe that kept fewer tie points than a resection needs holds only its GPS/INS: no anchor for
  // the frames around it, and tracked with them (it keeps its adjusted camera if that fails).
  std::vector<int> weak_keyframes;
  for (int i = 0; i < n; ++i)
    if (result.frame_points[result.keyframes[i]] < options.min_resection_points) weak_keyframes.push_back(result.keyframes[i]);
  if (n - int(weak_keyframes.size()) < 2) weak_keyframes.clear();  // nothing better to anchor on
  for (int k : weak_keyframes) anchored[k] = 0;
  result.weak_keyframes = int(weak_keyframes.size());

  // The start of frame k (a frame with GPS/INS) from its nearest anchors.
  std::vector<BundleFrame> start(frames);
  auto set_start = [&](int k) {
    int lo = k, hi = k;
    while (lo >= 0 && !anchored[lo]) --lo;
    while (hi < frames && !anchored[hi]) ++hi;
    if (lo < 0) lo = hi;
    if (hi >= frames) hi = lo;
    const double t0 = ds.frames[lo].time_s, t1 = ds.frames[hi].time_s;
    const double w = t1 > t0 ? std::clamp((ds.frames[k].time_s - t0) / (t1 - t0), 0.0, 1.0) : 0.0;
    BundleFrame& bf = start[k];
    bf.world_from_body_ins = WorldFromBodyIns(*ds.frames[k].gps_ins, crs);
    bf.attitude_correction = (1 - w) * anchor_delta[lo] + w * anchor_delta[hi];
    bf.gps_centre = gps[k] + (1 - w) * anchor_shift[lo] + w * anchor_shift[hi];
    bf.centre = bf.gps_centre;
    bf.gps_sigma_m = bp.frames[0].gps_sigma_m;
    bf.attitude_sigma_rad = bp.frames[0].attitude_sigma_rad;
    // The INS error between two anchors is a random walk pinned at both (a Brownian bridge); beyond the
    // last anchor it walks freely. Plus the white noise of the frame and of the anchors. The GPS bias
    // likewise, about the anchors' interpolated shift.
    const double t = ds.frames[k].time_s;
    const double var = std::max(0.0, lo == hi ? std::abs(t - t0) : (t - t0) * (t1 - t) / (t1 - t0));
    if (drift_model) bf.attitude_sigma_rad = std::min(bf.attitude_sigma_rad, DriftLinkSigma(ins_white, ins_walk, var));
    if (gps_drift_model)
      bf.gps_sigma_m = std::min(bf.gps_sigma_m, DriftLinkSigma(options.gps_noise_m, options.gps_drift_m_per_sqrt_s, var));
    result.cam_from_world[k] = CamFromWorld(bf, result.body_from_camera);
  };
  std::vector<int> pending;             // frames between keyframes, with GPS/INS
  std::vector<std::vector<int>> neighbours(frames);  // their keyframes, nearest in time first (indices into result.keyframes)
  for (int i = 0; i < n; ++i) result.cam_from_world[result.keyframes[i]] = bp.CamFromWorld(i);
  for (int k = 0; k < frames; ++k) {
    if (!ds.frames[k].gps_ins || result.source[k] == CameraSource::kKeyframe || !result.unreadable[k].empty()) continue;
    const auto it = std::lower_bound(result.keyframes.begin(), result.keyframes.end(), k);
    const int hi = std::min<int>(int(it - result.keyframes.begin()), n - 1);
    // The keyframes on either side, then the next ones out (for the wide second try).
    for (int key : {hi - 1, hi, hi - 2, hi + 1})
      if (key >= 0 && key < n && std::find(neighbours[k].begin(), neighbours[k].end(), key) == neighbours[k].end())
        neighbours[k].push_back(key);
    set_start(k);
    pending.push_back(k);
    result.source[k] = CameraSource::kInterpolated;
  }
  result.between_frames = int(pending.size());
  if (options.resect_between_keyframes && !pending.empty() && !kept_features.empty()) {
    const auto t_resect = std::chrono::steady_clock::now();
    MatchOptions mo = options.matching;
    mo.search_radius_m = options.resection_radius_m;
    MatchOptions wide = options.matching;
    wide.search_radius_m = first_radius;
    std::vector<ResectionSummary> outcome(frames);
    std::atomic<std::int64_t> aligned_between = 0, tried_between = 0;  // correspondences aligned on their reference, and all
    for (int round = 0; round < options.resection_rounds && !pending.empty(); ++round) {
      if (round > 0)
        for (int k : pending) set_start(k);
      std::vector<char> resected(frames, 0);
      std::vector<BundleFrame> solved(frames);
      Progress progress(fmt::format("calibrate: frames between keyframes, round {}", round + 1), std::int64_t(pending.size()), "frames");
      tbb::parallel_for(std::size_t(0), pending.size(), [&](std::size_t b) {
        const int k = pending[b];
        GroundFeatures mine;
        cv::Mat image;
        try {
          image = ReadImage(ds.Resolve(ds.frames[k].image));
          mine = DetectGroundFeatures(image, bp.intrinsics, result.cam_from_world[k], between_fo, &terrain);
        } catch (const std::exception& e) {
          result.unreadable[k] = e.what();  // one frame per task: no race
          progress.Advance();
          return;
        }
        std::vector<Eigen::Vector3d> points;
        std::vector<Eigen::Vector2d> pixels;
        std::vector<int> point_ids;
        std::vector<char> taken(bp.points.size(), 0);
        auto match = [&](const MatchOptions& window, std::size_t keyframes) {
          for (std::size_t j = 0; j < std::min(keyframes, neighbours[k].size()); ++j) {
            const int key = neighbours[k][j];
            const PairMatches m = MatchGroundFeatures(mine, kept_features[key], window);
            for (const auto& [a, f] : m.matches) {
              const int p = kept_point_of[key][f];
              if (p < 0 || taken[p]) continue;
              taken[p] = 1;
              points.push_back(bp.points[p]);
              pixels.push_back(mine.pixel[a]);
              point_ids.push_back(p);
            }
          }
        };
        match(mo, 2);
        // Too few: the start may be farther off than the window (the metadata's own spread), or the two
        // keyframes hold few tie points here: the first pass's window over four keyframes.
        if (options.resection_wide_retry && int(points.size()) < options.min_resection_points &&
            wide.search_radius_m > mo.search_radius_m) {
          points.clear(), pixels.clear(), point_ids.clear();
          std::fill(taken.begin(), taken.end(), 0);
          match(wide, 4);
        }
        if (int(points.size()) >= options.min_resection_points) {
          // Each keypoint aligned on its tie point's reference (the keyframes' refinement), weighted as there.
          std::vector<double> weights(points.size(), 1.0);
          if (!images.empty())
            for (std::size_t i = 0; i < points.size(); ++i) {
              const int ref = result.patch_refine.reference[point_ids[i]];
              if (ref < 0) continue;
              const BundleObservation& r = bp.observations[ref];
              Eigen::Vector2d predicted;
              Eigen::Matrix2d a;
              if (!PlaneInducedMap(bp.intrinsics, result.cam_from_world[result.keyframes[r.frame]], result.cam_from_world[k],
                                   points[i].z(), r.pixel, &predicted, &a))
                continue;
              // About the keypoint: this frame's camera is only its start.
              const PatchAlignment al = AlignPatch(images[r.frame], r.pixel, image, pixels[i], a, options.patch_refine);
              if (!al.ok || (al.pixel - pixels[i]).norm() > options.patch_refine.max_shift_px) continue;
              pixels[i] = al.pixel;
              weights[i] = result.class_weights[AlignedObservationClass(al.ncc, options.patch_refine)];
              ++aligned_between;
            }
          tried_between += std::int64_t(points.size());
          BundleFrame bf = start[k];
          const ResectionSummary r = ResectFrame(options.bundle, bp, start[k].attitude_correction, points, pixels, &bf, &weights);
          if (r.kept >= options.min_resection_points && r.final_rms_px <= options.bundle.outlier_px) {
            outcome[k] = r;
            solved[k] = bf;
            resected[k] = 1;
          }
        }
        progress.Advance();
      });
      progress.Finish();
      std::vector<int> left;
      for (int k : pending) {
        if (!resected[k]) {
          left.push_back(k);
          continue;
        }
        result.cam_from_world[k] = CamFromWorld(solved[k], result.body_from_camera);
        result.source[k] = CameraSource::kResected;
        result.frame_points[k] = outcome[k].kept;
        result.frame_rms_px[k] = outcome[k].final_rms_px;
        state[k] = solved[k];
        anchored[k] = 1;
        anchor_delta[k] = solved[k].attitude_correction;
        anchor_shift[k] = solved[k].centre - gps[k];
        ++result.resected;
      }
      spdlog::info("calibrate: round {}: {} of {} frames resected", round + 1, pending.size() - left.size(), pending.size());
      const bool worth_another = left.size() < 0.95 * double(pending.size());  // a round that adds little ends them
      pending = std::move(left);
      if (!worth_another) break;
    }
    std::vector<double> counts, rms;
    for (int k = 0; k < frames; ++k)
      if (outcome[k].kept > 0) counts.push_back(outcome[k].kept), rms.push_back(outcome[k].final_rms_px);
    if (!counts.empty()) result.resection_median_points = Median(counts), result.resection_median_rms_px = Median(rms);
    result.resection_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_resect).count();
    result.resection_aligned = aligned_between, result.resection_correspondences = tried_between;
    if (!images.empty())
      spdlog::info("calibrate: frames between keyframes: {} of {} correspondences aligned on their tie points' references", aligned_between.load(),
                   tried_between.load());
    spdlog::info("calibrate: {} of {} frames between keyframes resected against the tie points (median {:.0f} points, {:.2f} px RMS), "
                 "{} interpolated; {:.1f} s",
                 result.resected, result.between_frames, result.resection_median_points, result.resection_median_rms_px,
                 pending.size(), result.resection_seconds);
  }
  const bool tracking = options.resect_between_keyframes && options.track_between_keyframes;
  if (tracking) {
    pending.insert(pending.end(), weak_keyframes.begin(), weak_keyframes.end());
    std::sort(pending.begin(), pending.end());
  }
  if (tracking && !pending.empty()) {
    // Stretches of frames the resection left: tracked through consecutive frames from the solved ones.
    const auto t_track = std::chrono::steady_clock::now();
    MatchOptions mo = options.matching;
    mo.search_radius_m = options.track_radius_m;
    std::vector<double> counts, rms;
    Progress progress("calibrate: tracking the frames left", std::int64_t(pending.size()), "frames");
    // Stretches with solved frames on both sides first; then the rest (at the ends of the collection, or
    // whose first try failed), anchored also by what the first phase tracked: one solved frame alone
    // leaves the stretch's scale to the GPS prior. Within a phase every stretch sees the cameras solved
    // before it began, whatever the order.
    std::vector<char> counted(frames, 0);
    double max_shift = 0;  // of the frames taken, in GPS sigmas
    for (int phase = 0; phase < 2 && !pending.empty(); ++phase) {
      for (int k : pending) set_start(k);
      std::vector<std::pair<int, int>> runs;  // first, last frame
      for (int k : pending) {
        if (!runs.empty() && runs.back().second == k - 1) runs.back().second = k;
        else runs.emplace_back(k, k);
      }
      for (const auto& [first, last] : runs) {
        // The solved frames next to the stretch (past frames whose image does not read), nearest first.
        auto anchors_from = [&](int k, int step) {
          std::vector<int> found;
          for (; k >= 0 && k < frames && int(found.size()) < options.track_anchors; k += step) {
            if (!result.unreadable[k].empty()) continue;
            if (!anchored[k]) break;
            found.push_back(k);
          }
          return found;
        };
        const std::vector<int> before = anchors_from(first - 1, -1), after = anchors_from(last + 1, +1);
        std::vector<int> window(before.rbegin(), before.rend());
        for (int k = first; k <= last; ++k) window.push_back(k);
        window.insert(window.end(), after.begin(), after.end());
        const bool both_sides = !before.empty() && !after.empty();
        if (phase == 0 && !both_sides) continue;
        for (int k = first; k <= last; ++k)
          if (!counted[k]) counted[k] = 1, progress.Advance();
        if (before.empty() && after.empty()) continue;  // no solved frame next to it
        std::vector<BundleFrame> begin;
        for (int k : window) {
          BundleFrame bf = anchored[k] ? state[k] : start[k];
          bf.fixed = anchored[k];
          bf.attitude_prior = bf.attitude_correction;
          begin.push_back(bf);
        }
        std::vector<std::string> bad;
        for (int k : window) bad.push_back(result.unreadable[k]);
        const std::vector<AttitudeLink> links = consecutive_links(window, [&](int) { return bp.frames[0].attitude_sigma_rad; });
        const std::vector<CentreLink> centre_links = consecutive_centre_links(window, [&](int) { return bp.frames[0].gps_sigma_m; });
        const std::vector<StretchFrame> got = TrackStretch(options, ds, bp, between_fo, terrain, mo, window, begin, links, centre_links, &bad);
        for (std::size_t i = 0; i < window.size(); ++i)
          if (!bad[i].empty()) result.unreadable[window[i]] = bad[i];
        ++result.stretches;
        for (std::size_t i = 0; i < window.size(); ++i) {
          const int k = window[i];
          if (anchored[k] || got[i].kept < options.min_resection_points || got[i].rms_px > options.bundle.outlier_px) continue;
          // A centre pulled far beyond its GPS prior: the tracks and the anchors disagree (a wrong track
          // or a badly placed anchor), so the frame is not taken.
          const double shift = (got[i].solved.centre - begin[i].gps_centre).norm();
          if (shift > options.track_max_shift_sigma * begin[i].gps_sigma_m) {
            ++result.tracking_rejected;
            spdlog::warn("calibrate: frame {} tracked {:.1f} m from its GPS prior ({:.1f} m sigma): kept interpolated", k, shift,
                         begin[i].gps_sigma_m);
            continue;
          }
          max_shift = std::max(max_shift, shift / begin[i].gps_sigma_m);
          BundleFrame bf = got[i].solved;
          bf.fixed = false;
          result.cam_from_world[k] = CamFromWorld(bf, result.body_from_camera);
          result.source[k] = CameraSource::kTracked;
          result.frame_points[k] = got[i].kept;
          result.frame_rms_px[k] = got[i].rms_px;
          state[k] = bf;
          ++result.tracked;
          counts.push_back(got[i].kept);
          rms.push_back(got[i].rms_px);
        }
      }
      std::vector<int> left;
      for (int k : pending) {
        if (result.source[k] != CameraSource::kTracked) {
          left.push_back(k);
          continue;
        }
        anchored[k] = 1;
        anchor_delta[k] = state[k].attitude_correction;
        anchor_shift[k] = state[k].centre - gps[k];
      }
      pending = std::move(left);
    }
    progress.Finish();
    if (!counts.empty()) result.tracking_median_points = Median(counts), result.tracking_median_rms_px = Median(rms);
    result.tracking_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_track).count();
    spdlog::info("calibrate: {} stretches of frames left by the resection ({} weak keyframes among them); {} of their frames tracked "
                 "(median {:.0f} points, {:.2f} px RMS, centres within {:.1f} GPS sigmas of their priors), {} rejected, {} left; {:.1f} s",
                 result.stretches, result.weak_keyframes, result.tracked, result.tracking_median_points, result.tracking_median_rms_px,
                 max_shift, result.tracking_rejected, pending.size(), result.tracking_seconds);
  }
  // Frames whose image does not read get no camera (listed in the report); the rest are interpolated
  // between the nearest anchors; a weak keyframe keeps its adjusted camera.
  for (int k = 0; k < frames; ++k)
    if (!result.unreadable[k].empty()) {
      spdlog::warn("calibrate: frame {} skipped: {}", ds.frames[k].id, result.unreadable[k]);
      result.source[k] = CameraSource::kNone;
    }
  pending.erase(std::remove_if(pending.begin(), pending.end(), [&](int k) { return !result.unreadable[k].empty(); }), pending.end());
  for (int i = 0; i < n; ++i) {
    const int k = result.keyframes[i];
    if (result.source[k] == CameraSource::kKeyframe) result.cam_from_world[k] = bp.CamFromWorld(i);
  }
  for (int k : pending)
    if (result.source[k] != CameraSource::kKeyframe) set_start(k);
  // Centres against the GPS.
  std::vector<int> own;
  for (int k = 0; k < frames; ++k)
    if (result.source[k] == CameraSource::kKeyframe || result.source[k] == CameraSource::kResected ||
        result.source[k] == CameraSource::kTracked)
      own.push_back(k);
  if (own.size() >= 3) {
    Eigen::Matrix3Xd centres(3, own.size()), fixes(3, own.size());
    for (std::size_t i = 0; i < own.size(); ++i) {
      const Rigid3d& c = result.cam_from_world[own[i]];
      centres.col(i) = -(c.RotationMatrix().transpose() * c.translation);
      fixes.col(i) = gps[own[i]];
    }
    const PointSetAgreement g = ComparePointSets(centres, fixes);
    result.gps_offset_m = g.mean_offset;
    result.gps_rms_m = g.RmsAboutMean();
    result.gps_max_m = g.MaxAboutMean();
    result.gps_rms_after_similarity_m = g.RmsAfterSimilarity();
    spdlog::info("calibrate: camera centres - GPS: mean ({:.1f}, {:.1f}, {:.1f}) m, {:.2f} m RMS about it (max {:.2f}), "
                 "{:.2f} m RMS after the best similarity",
                 result.gps_offset_m.x(), result.gps_offset_m.y(), result.gps_offset_m.z(), result.gps_rms_m, result.gps_max_m,
                 result.gps_rms_after_similarity_m);
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return result;
}

nlohmann::ordered_json CalibrateResult::ToJson() const {
  nlohmann::ordered_json j;
  j["keyframes"] = keyframes.size();
  j["ground_z"] = ground_z;
  j["terrain_z"] = terrain_z;
  j["terrain_model"] = {{"cells_measured", terrain_cells}, {"cell_m", terrain_cell_m}, {"min_z", terrain_min_z}, {"max_z", terrain_max_z},
                        {"note", "the ground the last views were warped onto (world frame, like ground_z): the median tie-point height per cell, "
                                 "or the DEM's with terrain_dem; no cells: the plane ground_z"}};
  j["features"] = features;
  j["pairs_tried"] = pairs_tried;
  j["pairs_matched"] = pairs_matched;
  j["loop_closing_pairs"] = loop_pairs;
  j["matches"] = matches;
  j["tracks"] = tracks;
  j["tie_points_written"] = tie_points.size();
  // Frames named by their dataset id, as cameras.json names them.
  auto id = [&](std::size_t k) { return k < frame_ids.size() ? frame_ids[k] : std::int64_t(k); };
  std::vector<std::int64_t> interpolated;
  for (std::size_t k = 0; k < source.size(); ++k)
    if (source[k] == CameraSource::kInterpolated) interpolated.push_back(id(k));
  j["between_keyframes"] = {{"frames", between_frames}, {"resected", resected}, {"median_points", resection_median_points},
                            {"correspondences_aligned", resection_aligned}, {"correspondences", resection_correspondences},
                            {"median_rms_px", resection_median_rms_px}, {"seconds", resection_seconds},
                            {"stretches_tracked", stretches}, {"tracked", tracked}, {"tracked_median_points", tracking_median_points},
                            {"tracked_median_rms_px", tracking_median_rms_px}, {"tracking_seconds", tracking_seconds},
                            {"weak_keyframes", weak_keyframes}, {"tracking_rejected", tracking_rejected},
                            {"interpolated", interpolated.size()}, {"interpolated_frames", interpolated}};
  nlohmann::ordered_json histogram = nlohmann::ordered_json::object();
  for (std::size_t l = 2; l < track_length_histogram.size(); ++l)
    histogram[l + 1 < track_length_histogram.size() ? std::to_string(l) : std::to_string(l) + "+"] = track_length_histogram[l];
  j["track_lengths"] = {{"median", track_length_median}, {"max", track_length_max}, {"histogram", histogram},
                        {"note", "keyframes per tie point in the full-orbit adjustment"}};
  j["loop_closure"] = {{"tracks", loop_tracks}, {"observations", loop_observations}, {"rms_px", loop_rms_px},
                       {"note", "tie points seen by keyframes more than half the orbit apart, their reprojection RMS"}};
  j["patch_refine"] = {{"points", patch_refine.points}, {"observations", patch_refine.observations}, {"refined", patch_refine.refined},
                       {"median_shift_px", patch_refine.median_shift_px}, {"seconds", patch_refine_seconds},
                       {"weights", {{"plain", class_weights[kPlainObservation]}, {"reference", class_weights[kReferenceObservation]},
                                    {"aligned_by_match_band", std::vector<double>(class_weights.begin() + kAlignedObservation, class_weights.end())}}},
                       {"note", "the last round: tie points with a textured reference observation, their other keyframe observations "
                                "tried, those aligned on the full-resolution frames and taken, and how far they moved"}};
  j["stage_seconds"] = {{"features", features_seconds}, {"matching", matching_seconds}, {"bundle", bundle_seconds},
                        {"patch_refine", patch_refine_seconds}, {"between_keyframes", resection_seconds}, {"tracking", tracking_seconds}, {"total", seconds}};
  j["centres_vs_gps"] = {{"mean_offset_m", {gps_offset_m.x(), gps_offset_m.y(), gps_offset_m.z()}},
                          {"rms_about_mean_m", gps_rms_m}, {"max_about_mean_m", gps_max_m},
                          {"rms_after_similarity_m", gps_rms_after_similarity_m},
                          {"note", "frames with a camera of their own: keyframes, resected, tracked"}};
  j["bundle"] = {{"initial_rms_px", bundle.initial_rms_px}, {"final_rms_px", bundle.final_rms_px},
                 {"observations", bundle.observations}, {"dropped", bundle.dropped}, {"iterations", bundle.iterations},
                 {"converged", bundle.converged}, {"seconds", bundle.seconds}, {"k2_prior_sigma", bundle.k2_sigma}};
  {
    const BundleUncertainty& u = bundle.uncertainty;
    auto num = [](double v) { return std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json(nullptr); };
    j["bundle"]["uncertainty"] = {
        {"computed", u.computed}, {"focal_px", num(u.focal_px)}, {"focal_percent", num(100.0 * u.focal_px / intrinsics.fx())},
        {"k1", num(u.k1)}, {"k2", num(u.k2)},
        {"boresight_deg", {num(RadToDeg(u.boresight_rad.x())), num(RadToDeg(u.boresight_rad.y())), num(RadToDeg(u.boresight_rad.z()))}},
        {"seconds", u.seconds},
        {"note", "1-sigma from the final keyframe adjustment's covariance, observation noise = its RMS; "
                 "features whose position depends on the view bias the estimate beyond it"}};
  }
  j["intrinsics"] = CameraToJson(intrinsics);
  nlohmann::ordered_json per_frame = nlohmann::ordered_json::array();
  for (std::size_t k = 0; k < source.size(); ++k)
    if (source[k] != CameraSource::kNone)
      per_frame.push_back({{"frame", id(k)}, {"source", CameraSourceName(source[k])}, {"points", frame_points[k]},
                           {"rms_px", frame_rms_px[k]}});
  j["frames"] = per_frame;
  nlohmann::ordered_json skipped = nlohmann::ordered_json::array();
  for (std::size_t k = 0; k < source.size(); ++k)
    if (!unreadable[k].empty()) skipped.push_back({{"frame", id(k)}, {"reason", unreadable[k]}});
    else if (source[k] == CameraSource::kNone) skipped.push_back({{"frame", id(k)}, {"reason", "no GPS/INS record"}});
  j["skipped_frames"] = skipped;
  j["seconds"] = seconds;
  if (!lidar_focal.is_null()) j["lidar_focal"] = lidar_focal;
  return j;
}

RegistrationScale ReadRegistrationScale(const std::filesystem::path& folder) {
  RegistrationScale r;
  r.transform = folder / "transform.json";
  const std::filesystem::path cameras = folder / "cameras_registered.json";
  try {
    const auto t = nlohmann::json::parse(ReadFileText(r.transform));
    r.scale = t.at("scale").get<double>();
    r.low_confidence = t.value("low_confidence", false);
    if (t.contains("uncertainty_1sigma")) r.scale_sigma = t["uncertainty_1sigma"].value("scale_error", 0.0);
  } catch (const nlohmann::json::exception& e) {
    throw FileError(r.transform.string(), std::string("not a wami.similarity transform: ") + e.what());
  }
  try {
    r.focal_px = nlohmann::json::parse(ReadFileText(cameras)).at("intrinsics").at("params").at(0).get<double>();
  } catch (const nlohmann::json::exception& e) {
    throw FileError(cameras.string(), std::string("not a wami.cameras file: ") + e.what());
  }
  r.scale_3d = r.scale;
  const std::filesystem::path report = folder / "georegister_report.json";
  if (std::filesystem::exists(report)) {
    try {
      const auto g = nlohmann::json::parse(ReadFileText(report));
      if (const nlohmann::json* o = AgreeingOrthoResult(g))
        r.scale = o->at("scale").get<double>(), r.scale_sigma = kOrthoScaleSigma, r.low_confidence = false, r.source = "3d-to-2d";
    } catch (const nlohmann::json::exception& e) {
      throw FileError(report.string(), std::string("not a wami georegister report: ") + e.what());
    }
  }
  if (!(r.scale > 0.9 && r.scale < 1.1)) throw FileError(r.transform.string(), fmt::format("scale {} is no focal length correction", r.scale));
  if (!(r.focal_px > 0)) throw FileError(cameras.string(), fmt::format("focal length {} px", r.focal_px));
  return r;
}

double FocalPriorFromRegistration(const RegistrationScale& registration, BundleOptions* bundle) {
  if (registration.low_confidence)
    throw FileError(registration.transform.string(), "the registration is flagged low confidence: its scale cannot calibrate the focal length");
  bundle->focal_prior_px = registration.focal_px / registration.scale;
  bundle->focal_prior_sigma_px = 1e-5 * bundle->focal_prior_px;  // held: the images' own pull on it is the bias corrected
  return bundle->focal_prior_px;
}

void WriteCalibration(const std::filesystem::path& out, const Dataset& ds, const CalibrateResult& r) {
  nlohmann::ordered_json j;
  j["schema"] = "wami.cameras";
  j["version"] = 1;
  j["crs"] = ds.crs;
  j["origin"] = {ds.origin.x(), ds.origin.y(), ds.origin.z()};
  j["frame_note"] = "world = CRS coordinates - origin; cam_from_world maps world to camera (x right, y down, z forward)";
  j["intrinsics"] = CameraToJson(r.intrinsics);
  if (std::isfinite(r.terrain_z)) j["terrain_z"] = r.terrain_z;
  const Eigen::Matrix3d& b = r.body_from_camera;
  j["body_from_camera"] = {{b(0, 0), b(0, 1), b(0, 2)}, {b(1, 0), b(1, 1), b(1, 2)}, {b(2, 0), b(2, 1), b(2, 2)}};
  nlohmann::ordered_json frames = nlohmann::ordered_json::array();
  std::vector<std::pair<std::string, Rigid3d>> colmap;
  std::vector<int> colmap_index(ds.frames.size(), -1);
  for (std::size_t k = 0; k < ds.frames.size(); ++k) {
    if (!ds.frames[k].gps_ins || (k < r.source.size() && r.source[k] == CameraSource::kNone)) continue;
    colmap_index[k] = int(colmap.size());
    const bool key = std::binary_search(r.keyframes.begin(), r.keyframes.end(), int(k));
    frames.push_back({{"frame", ds.frames[k].id}, {"image", ds.frames[k].image}, {"keyframe", key},
                      {"source", k < r.source.size() ? CameraSourceName(r.source[k]) : "interpolated"},
                      {"cam_from_world", PoseToJson(r.cam_from_world[k])}});
    colmap.emplace_back(ds.frames[k].image, r.cam_from_world[k]);
  }
  j["frames"] = frames;
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) throw FileError(out.string(), "cannot create the folder: " + ec.message());
  // KRTD files (MAP-Tk / TeleSculptor), one per frame, named after its image.
  std::filesystem::create_directories(out / "krtd", ec);
  if (ec) throw FileError((out / "krtd").string(), "cannot create the folder: " + ec.message());
  for (const auto& [image, pose] : colmap)
    WriteKrtd(out / "krtd" / (std::filesystem::path(image).stem().string() + ".krtd"), r.intrinsics, pose);
  // The tie points: CRS coordinates in LAS (1.4, extra bytes), float32 about the origin in PLY, the world
  // frame in the COLMAP model (as its poses).
  std::vector<ColmapPoint> colmap_points;
  PointCloud cloud;
  ScalarField track_length{"track_length", {}}, rms{"reprojection_rms_px", {}};
  const bool grey = !r.tie_points.empty() && r.tie_points.front().intensity >= 0;
  for (const TiePoint& t : r.tie_points) {
    ColmapPoint c;
    c.xyz = t.xyz;
    c.error_px = t.rms_px;
    if (grey) c.rgb.fill(std::uint8_t(std::clamp(std::lround(t.intensity), 0L, 255L)));
    for (const auto& [frame, pixel] : t.observations)
      if (frame >= 0 && frame < int(colmap_index.size()) && colmap_index[frame] >= 0) c.track.push_back({colmap_index[frame], pixel});
    colmap_points.push_back(std::move(c));
    cloud.xyz.push_back(t.xyz + ds.origin);
    if (grey) cloud.intensity.push_back(std::uint16_t(std::clamp(std::lround(t.intensity * 256), 0L, 65535L)));
    track_length.values.push_back(float(t.observations.size()));
    rms.values.push_back(float(t.rms_px));
  }
  cloud.scalars = {std::move(track_length), std::move(rms)};
  cloud.crs_wkt = ds.crs.empty() ? std::string() : ProjectedCrs(ds.crs).wkt();
  WriteLas(out / "points.las", cloud);
  PlyWriteOptions ply;
  ply.float32 = true;
  ply.offset = ds.origin;
  WritePlyPointCloud(out / "points.ply", cloud, ply);
  WriteColmapText(out / "colmap", r.intrinsics, colmap,
                  fmt::format("World frame: {} minus ({:.3f}, {:.3f}, {:.3f}); wami calibrate", ds.crs, ds.origin.x(),
                              ds.origin.y(), ds.origin.z()),
                  colmap_points);
  WriteFileAtomic(out / "calibrate_report.json", r.ToJson().dump(2) + "\n");
  WriteFileAtomic(out / "cameras.json", j.dump(1) + "\n");
}

}  // namespace wami

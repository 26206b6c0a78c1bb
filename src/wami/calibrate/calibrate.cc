#include "wami/calibrate/calibrate.h"

#include <fmt/format.h>

#include <tbb/parallel_for.h>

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
#include "wami/sensor/geodesy.h"

namespace wami {

void CalibrateOptions::Check() const {
  if (!(keyframe_interval_s >= 0)) throw InvalidOption(fmt::format("calibrate: keyframe_interval_s must be >= 0, got {}", keyframe_interval_s));
  features.Check();
  MatchOptions m = matching;
  if (m.search_radius_m == 0) m.search_radius_m = 60;  // 0 = automatic
  m.Check();
  bundle.Check();
  if (!(gps_sigma_m >= 0) || !(attitude_sigma_deg >= 0)) throw InvalidOption("calibrate: prior sigmas must be >= 0");
  if (min_track_length < 2) throw InvalidOption("calibrate: min_track_length must be >= 2");
  if (!(resection_radius_m > 0)) throw InvalidOption(fmt::format("calibrate: resection_radius_m must be > 0, got {}", resection_radius_m));
  if (resection_rounds < 1) throw InvalidOption(fmt::format("calibrate: resection_rounds must be >= 1, got {}", resection_rounds));
  if (min_resection_points < 6) throw InvalidOption(fmt::format("calibrate: min_resection_points must be >= 6, got {}", min_resection_points));
}

namespace {

struct UnionFind {
  std::vector<int> parent;
  explicit UnionFind(int n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) { return parent[x] == x ? x : parent[x] = Find(parent[x]); }
  void Join(int a, int b) { parent[Find(a)] = Find(b); }
};

}  // namespace

CalibrateResult Calibrate(const CalibrateOptions& options, const Dataset& ds) {
  options.Check();
  if (ds.frames.size() < 2) throw Error("calibrate: needs at least 2 frames");
  const ProjectedCrs crs(ds.crs);
  CalibrateResult result;
  const CameraRecord* camera = ds.FindCamera(ds.frames[0].camera_id);
  if (!camera) throw Error("calibrate: frame 0 has no camera record");
  const Eigen::Matrix3d mount = camera->mount.BodyFromCamera();

  // Keyframes.
  double last = -1e300;
  for (int k = 0; k < int(ds.frames.size()); ++k) {
    if (!ds.frames[k].gps_ins) continue;
    if (ds.frames[k].time_s - last >= options.keyframe_interval_s - 1e-9) {
      result.keyframes.push_back(k);
      last = ds.frames[k].time_s;
    }
  }
  const int n = int(result.keyframes.size());
  if (n < 2) throw Error("calibrate: fewer than 2 keyframes with GPS/INS metadata");
  const auto t_start = std::chrono::steady_clock::now();

  BundleProblem bp;
  bp.intrinsics = camera->intrinsics;
  bp.body_from_camera_nominal = mount;
  // Keyframe cameras from the metadata, and their priors.
  std::vector<Rigid3d> meta(n);
  double mean_height = 0;
  for (int i = 0; i < n; ++i) {
    const GpsInsRecord& nav = *ds.frames[result.keyframes[i]].gps_ins;
    BundleFrame bf;
    bf.world_from_body_ins = WorldFromBodyIns(nav, crs);
    bf.gps_centre = crs.ProjectedFromGeodetic(nav.position) - ds.origin;
    bf.centre = bf.gps_centre;
    bf.gps_sigma_m = options.gps_sigma_m > 0 ? options.gps_sigma_m : (nav.position_sigma_m.maxCoeff() > 0 ? nav.position_sigma_m.maxCoeff() : 3.0);
    bf.attitude_sigma_rad = options.attitude_sigma_deg > 0 ? DegToRad(options.attitude_sigma_deg)
                            : (nav.attitude_sigma_rad.maxCoeff() > 0 ? nav.attitude_sigma_rad.maxCoeff() : DegToRad(0.3));
    bp.frames.push_back(bf);
    meta[i] = bp.CamFromWorld(i);  // no corrections yet: GPS/INS through the nominal mount
    mean_height += bf.gps_centre.z() / n;
  }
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
  std::vector<Rigid3d> cams = meta;
  Camera intrinsics = camera->intrinsics;
  BundleProblem previous;
  CalibrateResult previous_result;
  // The accepted pass's keyframe features and, per feature, its tie point (-1: none), for the frames
  // between keyframes.
  std::vector<GroundFeatures> kept_features;
  std::vector<std::vector<int>> kept_point_of;
  double metadata_rms = 0;  // reprojection RMS with the metadata cameras (the first pass's start)
  for (int pass = 0; pass < options.bootstrap_iterations; ++pass) {
    // Perspective correction and matching with the cameras of the last pass.
    std::vector<GroundFeatures> features(n);
    result.features = 0;
    for (int i = 0; i < n; ++i) {
      features[i] = DetectGroundFeatures(ReadImage(ds.Resolve(ds.frames[result.keyframes[i]].image)), intrinsics, cams[i], fo);
      result.features += int(features[i].size());
    }
    MatchOptions mo = options.matching;
    mo.search_radius_m = first_radius;
    if (pass > 0)
      mo.search_radius_m = std::min(mo.search_radius_m, std::max(options.bootstrap_radius_m, mo.search_radius_m / 4));
    std::vector<Eigen::AlignedBox2d> boxes(n);
    for (int i = 0; i < n; ++i)
      for (const auto& g : features[i].ground) boxes[i].extend(g);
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
    if (pass == 0) metadata_rms = result.bundle.initial_rms_px;
    spdlog::info("calibrate pass {}: bundle adjustment {:.1f} -> {:.2f} px RMS over {} observations ({} dropped), {:.1f} s",
                 pass + 1, result.bundle.initial_rms_px, result.bundle.final_rms_px, result.bundle.observations,
                 result.bundle.dropped, result.bundle.seconds);
    for (int i = 0; i < n; ++i) cams[i] = bp.CamFromWorld(i);
    intrinsics = bp.intrinsics;
    previous = bp;
    previous_result = result;
    kept_features = std::move(features);
    kept_point_of = std::move(point_of);
  }
  result.bundle.initial_rms_px = metadata_rms;
  // The terrain the tracks found (the automatically computed terrain model's first term): later stages'
  // prior, better than the stare plane when the camera does not stare (one camera of an array).
  if (!bp.points.empty()) {
    std::vector<double> z;
    for (const auto& x : bp.points) z.push_back(x.z());
    result.terrain_z = Median(std::move(z));
  }
  result.intrinsics = bp.intrinsics;
  result.body_from_camera = bp.BodyFromCamera();

  // Every frame: keyframes from the adjustment; the others start from their metadata with the
  // corrections (attitude; centre minus GPS) of the nearest frames on either side that have a camera of
  // their own, interpolated in time, and are then resected against the tie points. Round after round
  // the frames resected become anchors for the rest, so the resection walks outwards from the keyframes.
  const int frames = int(ds.frames.size());
  result.cam_from_world.resize(frames);
  std::vector<char> anchored(frames, 0);
  std::vector<Eigen::Vector3d> anchor_delta(frames, Eigen::Vector3d::Zero()), anchor_shift(frames, Eigen::Vector3d::Zero());
  std::vector<Eigen::Vector3d> gps(frames, Eigen::Vector3d::Zero());
  for (int k = 0; k < frames; ++k)
    if (ds.frames[k].gps_ins) gps[k] = crs.ProjectedFromGeodetic(ds.frames[k].gps_ins->position) - ds.origin;
  for (int i = 0; i < n; ++i) {
    const int k = result.keyframes[i];
    anchored[k] = 1;
    anchor_delta[k] = bp.frames[i].attitude_correction;
    anchor_shift[k] = bp.frames[i].centre - bp.frames[i].gps_centre;
  }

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
    result.cam_from_world[k] = CamFromWorld(bf, result.body_from_camera);
  };
  std::vector<int> pending;             // frames between keyframes, with GPS/INS
  std::vector<std::vector<int>> neighbours(frames);  // their keyframes, nearest in time first (indices into result.keyframes)
  for (int i = 0; i < n; ++i) result.cam_from_world[result.keyframes[i]] = bp.CamFromWorld(i);
  for (int k = 0; k < frames; ++k) {
    if (!ds.frames[k].gps_ins || anchored[k]) continue;
    const auto it = std::lower_bound(result.keyframes.begin(), result.keyframes.end(), k);
    const int hi = std::min<int>(int(it - result.keyframes.begin()), n - 1);
    // The keyframes on either side, then the next ones out (for the wide second try).
    for (int key : {hi - 1, hi, hi - 2, hi + 1})
      if (key >= 0 && key < n && std::find(neighbours[k].begin(), neighbours[k].end(), key) == neighbours[k].end())
        neighbours[k].push_back(key);
    set_start(k);
    pending.push_back(k);
  }
  result.between_frames = int(pending.size());
  if (options.resect_between_keyframes && !pending.empty() && !kept_features.empty()) {
    const auto t_resect = std::chrono::steady_clock::now();
    MatchOptions mo = options.matching;
    mo.search_radius_m = options.resection_radius_m;
    MatchOptions wide = options.matching;
    wide.search_radius_m = first_radius;
    std::vector<ResectionSummary> outcome(frames);
    for (int round = 0; round < options.resection_rounds && !pending.empty(); ++round) {
      if (round > 0)
        for (int k : pending) set_start(k);
      std::vector<char> resected(frames, 0);
      std::vector<BundleFrame> solved(frames);
      Progress progress(fmt::format("calibrate: frames between keyframes, round {}", round + 1), std::int64_t(pending.size()), "frames");
      tbb::parallel_for(std::size_t(0), pending.size(), [&](std::size_t b) {
        const int k = pending[b];
        const GroundFeatures mine =
            DetectGroundFeatures(ReadImage(ds.Resolve(ds.frames[k].image)), bp.intrinsics, result.cam_from_world[k], fo);
        std::vector<Eigen::Vector3d> points;
        std::vector<Eigen::Vector2d> pixels;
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
            }
          }
        };
        match(mo, 2);
        // Too few: the start may be farther off than the window (the metadata's own spread), or the two
        // keyframes hold few tie points here: the first pass's window over four keyframes.
        if (options.resection_wide_retry && int(points.size()) < options.min_resection_points &&
            wide.search_radius_m > mo.search_radius_m) {
          points.clear(), pixels.clear();
          std::fill(taken.begin(), taken.end(), 0);
          match(wide, 4);
        }
        if (int(points.size()) >= options.min_resection_points) {
          BundleFrame bf = start[k];
          const ResectionSummary r = ResectFrame(options.bundle, bp, start[k].attitude_correction, points, pixels, &bf);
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
    for (int k : pending) set_start(k);  // the rest: interpolated between the nearest anchors
    std::vector<double> counts, rms;
    for (int k = 0; k < frames; ++k)
      if (outcome[k].kept > 0) counts.push_back(outcome[k].kept), rms.push_back(outcome[k].final_rms_px);
    if (!counts.empty()) result.resection_median_points = Median(counts), result.resection_median_rms_px = Median(rms);
    result.resection_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_resect).count();
    spdlog::info("calibrate: {} of {} frames between keyframes resected against the tie points (median {:.0f} points, {:.2f} px RMS), "
                 "{} interpolated; {:.1f} s",
                 result.resected, result.between_frames, result.resection_median_points, result.resection_median_rms_px,
                 pending.size(), result.resection_seconds);
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return result;
}

nlohmann::ordered_json CalibrateResult::ToJson() const {
  nlohmann::ordered_json j;
  j["keyframes"] = keyframes.size();
  j["ground_z"] = ground_z;
  j["terrain_z"] = terrain_z;
  j["features"] = features;
  j["pairs_tried"] = pairs_tried;
  j["pairs_matched"] = pairs_matched;
  j["loop_closing_pairs"] = loop_pairs;
  j["matches"] = matches;
  j["tracks"] = tracks;
  j["between_keyframes"] = {{"frames", between_frames}, {"resected", resected}, {"median_points", resection_median_points},
                            {"median_rms_px", resection_median_rms_px}, {"seconds", resection_seconds}};
  j["bundle"] = {{"initial_rms_px", bundle.initial_rms_px}, {"final_rms_px", bundle.final_rms_px},
                 {"observations", bundle.observations}, {"dropped", bundle.dropped}, {"iterations", bundle.iterations},
                 {"converged", bundle.converged}, {"seconds", bundle.seconds}};
  j["intrinsics"] = CameraToJson(intrinsics);
  j["seconds"] = seconds;
  return j;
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
  for (std::size_t k = 0; k < ds.frames.size(); ++k) {
    if (!ds.frames[k].gps_ins) continue;
    const bool key = std::binary_search(r.keyframes.begin(), r.keyframes.end(), int(k));
    frames.push_back({{"frame", ds.frames[k].id}, {"image", ds.frames[k].image}, {"keyframe", key},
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
  WriteColmapText(out / "colmap", r.intrinsics, colmap,
                  fmt::format("World frame: {} minus ({:.3f}, {:.3f}, {:.3f}); wami calibrate", ds.crs, ds.origin.x(),
                              ds.origin.y(), ds.origin.z()));
  WriteFileAtomic(out / "calibrate_report.json", r.ToJson().dump(2) + "\n");
  WriteFileAtomic(out / "cameras.json", j.dump(1) + "\n");
}

}  // namespace wami

#include "wami/evaluate/detection_eval.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/evaluate/lidar_to_mesh.h"
#include "wami/core/statistics.h"
#include "wami/core/text.h"

namespace wami {

std::vector<TruthMover> ReadMoversCsv(const std::filesystem::path& path) {
  std::istringstream in(ReadFileText(path));
  std::string line;
  std::getline(in, line);
  if (line.rfind("frame,id,class,x,y,z,u,v,visible_fraction,moving,parked", 0) != 0)
    throw FileError(path.string(), "not a movers.csv (unexpected header)");
  std::vector<TruthMover> out;
  int row = 1;
  while (std::getline(in, line)) {
    ++row;
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
    if (f.size() < 11) throw FileError(path.string(), fmt::format("row {}: {} fields, expected at least 11", row, f.size()));
    try {
      TruthMover m;
      m.frame = std::stoll(f[0]), m.id = std::stoi(f[1]), m.cls = f[2];
      m.xyz = {std::stod(f[3]), std::stod(f[4]), std::stod(f[5])};
      m.u = std::stod(f[6]), m.v = std::stod(f[7]), m.visible = std::stod(f[8]);
      m.moving = f[9] == "1", m.parked = f[10] == "1";
      if (f.size() > 12) m.speed_mps = std::stod(f[12]);
      out.push_back(m);
    } catch (const std::exception&) {
      throw FileError(path.string(), fmt::format("row {}: not numbers where numbers belong", row));
    }
  }
  return out;
}

namespace {

struct Relief {
  cv::Mat tall;  // CV_8U: 1 where within tall_radius of relief > tall_relief
  GeoTransform gt;
  bool empty() const { return tall.empty(); }
  bool At(double x, double y) const {
    const Eigen::Vector2d cr = gt.RasterFromMap(x, y);
    const int c = int(std::floor(cr.x())), r = int(std::floor(cr.y()));
    return c >= 0 && r >= 0 && c < tall.cols && r < tall.rows && tall.at<std::uint8_t>(r, c);
  }
};

Relief TallMask(const Raster& dsm, const DetectionScoreOptions& o) {
  Relief rel;
  if (dsm.bands.empty() || !dsm.geo_transform) return rel;
  cv::Mat h;
  dsm.bands[0].convertTo(h, CV_32F);
  cv::patchNaNs(h, -1e4);  // nodata never makes relief: it is replaced by the local minimum below
  const double cell = std::abs(dsm.geo_transform->gt[1]);
  const int k = 2 * int(std::ceil(o.tall_radius_m / cell)) + 1;
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k));
  cv::Mat hi, lo;
  cv::dilate(h, hi, kernel);
  cv::Mat h_for_min = h.clone();
  h_for_min.setTo(1e4, h < -9e3);
  cv::erode(h_for_min, lo, kernel);
  rel.tall = (hi - lo) > o.tall_relief_m;
  rel.tall.convertTo(rel.tall, CV_8U, 1.0 / 255);
  rel.gt = *dsm.geo_transform;
  return rel;
}

double MedianHeight(const Raster& dsm) {
  std::vector<float> v;
  if (dsm.bands.empty()) return 0;
  cv::Mat h;
  dsm.bands[0].convertTo(h, CV_32F);
  for (int r = 0; r < h.rows; r += 7)
    for (int c = 0; c < h.cols; c += 7)
      if (std::isfinite(h.at<float>(r, c))) v.push_back(h.at<float>(r, c));
  return v.empty() ? 0 : Median(std::move(v));
}

// Ground footprint of a frame, km^2: its image corners on the plane z = ground (world frame).
double FootprintKm2(const Camera& cam, const Rigid3d& pose, double ground_z) {
  const Eigen::Matrix3d wfc = pose.RotationMatrix().transpose();
  const Eigen::Vector3d c = pose.Inverse().translation;
  std::vector<Eigen::Vector2d> p;
  for (auto [u, v] : {std::pair{-0.5, -0.5}, {cam.width - 0.5, -0.5}, {cam.width - 0.5, cam.height - 0.5}, {-0.5, cam.height - 0.5}}) {
    const Eigen::Vector3d d = wfc * cam.Unproject(Eigen::Vector2d(u, v));
    if (d.z() >= -1e-6) return 0;
    p.push_back((c + (ground_z - c.z()) / d.z() * d).head<2>());
  }
  double a = 0;
  for (std::size_t i = 0; i < 4; ++i) a += p[i].x() * p[(i + 1) % 4].y() - p[(i + 1) % 4].x() * p[i].y();
  return std::abs(a) / 2 / 1e6;
}

}  // namespace

nlohmann::ordered_json ScoreDetections(const std::vector<Detection>& detections, const std::vector<TruthMover>& movers,
                                       const CameraSet& truth, const Dataset& ds, const std::vector<std::int64_t>& frames,
                                       const Raster& dsm, const DetectionScoreOptions& o, std::vector<DetectionOutcome>* outcomes_out) {
  std::map<std::int64_t, std::vector<const TruthMover*>> by_frame;
  for (const TruthMover& m : movers) by_frame[m.frame].push_back(&m);
  std::map<std::int64_t, std::vector<const Detection*>> dets_by_frame;
  for (const Detection& d : detections) dets_by_frame[d.frame].push_back(&d);
  // Per mover, the times of the frames it moves on, to tell a standing mover from one just stopping.
  std::map<std::int64_t, double> frame_time;
  for (const FrameRecord& f : ds.frames) frame_time[f.id] = f.time_s;
  std::map<int, std::vector<double>> moving_times;
  for (const TruthMover& m : movers)
    if (const auto t = frame_time.find(m.frame); m.moving && t != frame_time.end()) moving_times[m.id].push_back(t->second);
  for (auto& [id, times] : moving_times) std::sort(times.begin(), times.end());
  const auto standing = [&](const TruthMover& m) {
    if (m.parked) return true;
    const auto t = frame_time.find(m.frame);
    if (m.moving || t == frame_time.end()) return false;  // without frame times only parked movers stand
    const auto it = moving_times.find(m.id);
    if (it == moving_times.end()) return true;
    const auto next = std::lower_bound(it->second.begin(), it->second.end(), t->second - o.still_window_s);
    return next == it->second.end() || *next > t->second + o.still_window_s;
  };
  const Relief relief = TallMask(dsm, o);
  const double ground_z = MedianHeight(dsm) - truth.origin.z();

  // Per detection: matched target class, "ignored", or false alarm; per target: its best detection score.
  std::vector<DetectionOutcome> outcomes;
  struct Target {
    std::string cls;
    double best_score = 0;  // 0: missed
    double speed_mps = 0;
  };
  std::vector<Target> targets;
  double area_km2 = 0;
  std::map<std::string, std::map<std::string, int>> confusion;  // truth class -> detected class -> count
  for (std::int64_t f : frames) {
    const auto pose_it = truth.cam_from_world.find(f);
    if (pose_it == truth.cam_from_world.end()) continue;
    const Rigid3d& pose = pose_it->second;
    const Eigen::Vector3d centre = pose.Inverse().translation;
    area_km2 += FootprintKm2(truth.intrinsics, pose, ground_z);
    const auto& ms = by_frame[f];
    const auto& ds_f = dets_by_frame[f];
    struct Pair {
      double dist;
      std::size_t d, m;
    };
    // Match radius per mover, in pixels at its ground sample distance.
    std::vector<double> radius(ms.size());
    for (std::size_t j = 0; j < ms.size(); ++j) {
      const double gsd = (ms[j]->xyz - truth.origin - centre).norm() / truth.intrinsics.fx();
      radius[j] = std::max(3.0, (ms[j]->cls == "vehicle" ? o.vehicle_radius_m : o.dismount_radius_m) / gsd);
    }
    std::vector<Pair> pairs;
    for (std::size_t j = 0; j < ms.size(); ++j)
      for (std::size_t i = 0; i < ds_f.size(); ++i) {
        const double dist = std::hypot(ds_f[i]->u - ms[j]->u, ds_f[i]->v - ms[j]->v);
        if (dist <= radius[j]) pairs.push_back({dist, i, j});
      }
    std::vector<bool> is_target(ms.size());
    for (std::size_t j = 0; j < ms.size(); ++j) {
      const TruthMover& m = *ms[j];
      is_target[j] = m.moving && m.visible >= o.min_visible && m.u >= 0 && m.v >= 0 && m.u < truth.intrinsics.width &&
                     m.v < truth.intrinsics.height;
    }
    // Nearest pairs first; with targets_first, every pair with a target before any other.
    std::sort(pairs.begin(), pairs.end(), [&](const Pair& a, const Pair& b) {
      if (o.targets_first && is_target[a.m] != is_target[b.m]) return bool(is_target[a.m]);
      return a.dist < b.dist;
    });
    std::vector<int> det_match(ds_f.size(), -1), mover_match(ms.size(), -1);
    for (const Pair& p : pairs)
      if (det_match[p.d] < 0 && mover_match[p.m] < 0) det_match[p.d] = int(p.m), mover_match[p.m] = int(p.d);
    for (std::size_t j = 0; j < ms.size(); ++j) {
      const TruthMover& m = *ms[j];
      if (!is_target[j]) continue;
      Target t{m.cls, 0, m.speed_mps};
      if (mover_match[j] >= 0) {
        t.best_score = ds_f[std::size_t(mover_match[j])]->score;
        ++confusion[m.cls][ds_f[std::size_t(mover_match[j])]->cls];
      }
      targets.push_back(t);
    }
    for (std::size_t i = 0; i < ds_f.size(); ++i) {
      DetectionOutcome oc{ds_f[i], "false_alarm"};
      if (det_match[i] >= 0) {
        const TruthMover& m = *ms[std::size_t(det_match[i])];
        const bool target = is_target[std::size_t(det_match[i])];  // a hit is a target's, as Pd counts them
        oc.on_standing = !target && standing(m);
        oc.outcome = target ? "hit" : oc.on_standing ? "false_alarm" : "ignored";
        oc.mover = m.id;
      } else {
        // A second blob of a mover (a split, its shadow) is no clutter alarm: ignored, and counted apart.
        for (std::size_t j = 0; j < ms.size() && oc.outcome == "false_alarm"; ++j)
          if (std::hypot(ds_f[i]->u - ms[j]->u, ds_f[i]->v - ms[j]->v) <= 2 * radius[j]) oc.outcome = "extra";
      }
      if (oc.outcome == "false_alarm" && !relief.empty()) {
        const Eigen::Vector3d p = ds_f[i]->world + ds.origin;
        oc.near_tall = relief.At(p.x(), p.y());
      }
      outcomes.push_back(std::move(oc));
    }
  }
  auto summarise = [&](double threshold) {
    int tv = 0, td = 0, hv = 0, hd = 0, fa = 0, fa_tall = 0, fa_standing = 0, hits = 0, hits_interpolated = 0, hits_guided = 0, hits_faint = 0, near_movers = 0;
    const auto found = [threshold](const Target& t) { return t.best_score >= threshold && t.best_score > 0; };
    for (const Target& t : targets) {
      const bool hit = found(t);
      if (t.cls == "vehicle") ++tv, hv += hit;
      else ++td, hd += hit;
    }
    for (const DetectionOutcome& oc : outcomes) {
      if (oc.detection->score < threshold) continue;
      if (oc.outcome == "hit") ++hits, hits_interpolated += oc.detection->interpolated, hits_guided += oc.detection->for_track >= 0,
                                 hits_faint += oc.detection->faint;
      if (oc.outcome == "extra") ++near_movers;
      if (oc.outcome == "false_alarm") ++fa, fa_tall += oc.near_tall, fa_standing += oc.on_standing;
    }
    const double n_frames = std::max<double>(1, double(frames.size()));
    const double recall = (tv + td) > 0 ? double(hv + hd) / (tv + td) : 0;
    const double precision = (hits + fa) > 0 ? double(hits) / (hits + fa) : 0;
    nlohmann::ordered_json j;
    j["threshold"] = threshold;
    j["vehicle_targets"] = tv, j["dismount_targets"] = td;
    j["pd_vehicle"] = tv ? double(hv) / tv : 0;
    j["pd_dismount"] = td ? double(hd) / td : 0;
    j["false_alarms"] = fa;
    j["false_alarms_per_frame"] = fa / n_frames;
    j["false_alarms_per_frame_per_km2"] = area_km2 > 0 ? fa / area_km2 : 0;
    j["false_alarms_near_tall"] = fa_tall;
    j["false_alarms_on_standing"] = fa_standing;  // of false_alarms: on parked or standing movers
    j["extra_blobs_near_movers"] = near_movers;
    j["hits_interpolated"] = hits_interpolated;  // targets found by a track's interpolated position (no blob)
    j["hits_guided"] = hits_guided;  // targets found by a track's guided search (a faint change, no blob)
    j["hits_faint"] = hits_faint;    // targets found by a fast track's faint candidate (blobs.faint_snr: no blob)
    j["precision"] = precision, j["recall"] = recall;
    j["f1"] = precision + recall > 0 ? 2 * precision * recall / (precision + recall) : 0;
    // Pd against speed: where the misses of slow movers (stopping, pulling away) lie.
    nlohmann::ordered_json by_speed = nlohmann::ordered_json::array();
    for (const char* cls : {"vehicle", "dismount"})
      for (std::size_t b = 0; b <= o.speed_bins_mps.size(); ++b) {
        const double lo = b == 0 ? 0 : o.speed_bins_mps[b - 1];
        const double hi = b == o.speed_bins_mps.size() ? std::numeric_limits<double>::infinity() : o.speed_bins_mps[b];
        int n = 0, hit = 0;
        for (const Target& t : targets)
          if (t.cls == cls && t.speed_mps >= lo && t.speed_mps < hi) ++n, hit += found(t);
        if (n == 0) continue;
        nlohmann::ordered_json row;
        row["class"] = cls, row["min_speed_mps"] = lo;
        if (std::isfinite(hi)) row["max_speed_mps"] = hi;
        row["targets"] = n, row["pd"] = double(hit) / n;
        by_speed.push_back(row);
      }
    j["pd_by_speed"] = by_speed;
    return j;
  };
  if (outcomes_out) *outcomes_out = outcomes;
  nlohmann::ordered_json out = summarise(0);
  // Where the hits say their targets are against where they are (CRS): the detections' reported positions
  // (wami detect's, at the targets' centres, moved by a georegistration where one ran) against the movers'.
  {
    std::map<std::pair<std::int64_t, int>, const TruthMover*> mover_at;
    for (const TruthMover& m : movers) mover_at[{m.frame, m.id}] = &m;
    nlohmann::ordered_json geo;
    for (const char* cls : {"vehicle", "dismount"}) {
      std::vector<double> horizontal, vertical;
      for (const DetectionOutcome& oc : outcomes) {
        if (oc.outcome != "hit") continue;
        const auto it = mover_at.find({oc.detection->frame, oc.mover});
        if (it == mover_at.end() || it->second->cls != cls) continue;
        const Eigen::Vector3d d = oc.detection->world + ds.origin - it->second->xyz;
        horizontal.push_back(d.head<2>().norm()), vertical.push_back(std::abs(d.z()));
      }
      if (horizontal.empty()) continue;
      geo[cls] = {{"horizontal_m", SummariseDistances(horizontal).ToJson()}, {"vertical_abs_m", SummariseDistances(vertical).ToJson()}};
    }
    geo["note"] = "hits' positions (CRS, after any georegistration) against their movers' true positions; horizontal p90 is the CE90";
    out["geolocation"] = geo;
  }
  out["frames"] = frames.size();
  out["mean_footprint_km2"] = frames.empty() ? 0 : area_km2 / double(frames.size());
  out["match_radius_m"] = {{"vehicle", o.vehicle_radius_m}, {"dismount", o.dismount_radius_m}};
  out["targets_first"] = o.targets_first;
  out["confusion"] = confusion;
  nlohmann::ordered_json roc = nlohmann::ordered_json::array();
  for (double t : o.roc_thresholds) roc.push_back(summarise(t));
  out["roc"] = roc;
  return out;
}

std::string DetectionOutcomesCsv(const std::vector<DetectionOutcome>& outcomes) {
  std::string csv = "frame,u,v,score,class,track,outcome,mover,near_tall,on_standing\n";
  for (const DetectionOutcome& o : outcomes) {
    const Detection& d = *o.detection;
    csv += fmt::format("{},{:.2f},{:.2f},{:.2f},{},{},{},{},{},{}\n", d.frame, d.u, d.v, d.score, d.cls, d.track, o.outcome, o.mover,
                       int(o.near_tall), int(o.on_standing));
  }
  return csv;
}

}  // namespace wami

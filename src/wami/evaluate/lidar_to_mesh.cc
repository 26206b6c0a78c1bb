#include "wami/evaluate/lidar_to_mesh.h"

#include <fmt/format.h>
#include <nanoflann.hpp>
#include <spdlog/spdlog.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"
#include "wami/detect/detect.h"
#include "wami/calibrate/navigation.h"
#include "wami/evaluate/camera_eval.h"
#include "wami/evaluate/dem_eval.h"
#include "wami/evaluate/detection_eval.h"
#include "wami/evaluate/georegister_eval.h"
#include "wami/evaluate/reconstruction_eval.h"
#include "wami/georegister/georegister.h"
#include "wami/io/quicklook.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/mesh_io.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/raycast/ray_scene.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace {

// Mesh vertices for nanoflann.
struct VertexCloud {
  const std::vector<Eigen::Vector3f>* v;
  std::size_t kdtree_get_point_count() const { return v->size(); }
  float kdtree_get_pt(std::size_t i, std::size_t d) const { return (*v)[i][int(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};
using VertexTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, VertexCloud>, VertexCloud, 3>;

}  // namespace

void LidarToMeshOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("evaluate: " + what); };
  if (method != "exact" && method != "three_nearest") fail("method must be exact or three_nearest, got '" + method + "'");
  if (!(max_distance_m > 0)) fail(fmt::format("max_distance_m must be > 0, got {}", max_distance_m));
  if (!(histogram_bin_m > 0)) fail(fmt::format("histogram_bin_m must be > 0, got {}", histogram_bin_m));
  if (!(histogram_max_m > histogram_bin_m && histogram_max_m / histogram_bin_m <= 100000))
    fail("histogram_max_m must exceed histogram_bin_m (and hold at most 100000 bins)");
  if (!(error_map_cell_m > 0)) fail(fmt::format("error_map_cell_m must be > 0, got {}", error_map_cell_m));
}

DistanceSummary SummariseDistances(std::vector<double> v) {
  DistanceSummary s;
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  s.count = v.size();
  if (v.empty()) return s;
  double sum = 0, sum2 = 0;
  s.max = v[0];
  for (double x : v) sum += x, sum2 += x * x, s.max = std::max(s.max, x);
  s.mean = sum / v.size();
  s.rmse = std::sqrt(sum2 / v.size());
  // Interpolated quantiles from the order statistics they need, selected in increasing rank (each
  // selection partitions what is left: linear time, where a sort of millions of distances is not).
  const double qs[] = {0.16, 0.5, 0.84, 0.90, 0.95};
  std::vector<std::size_t> ranks;
  for (double q : qs) {
    const std::size_t i = std::size_t(q * double(v.size() - 1));
    ranks.push_back(i);
    if (i + 1 < v.size()) ranks.push_back(i + 1);
  }
  std::sort(ranks.begin(), ranks.end());
  ranks.erase(std::unique(ranks.begin(), ranks.end()), ranks.end());
  std::size_t from = 0;  // v[0, from) holds the ranks placed so far, each in its place
  for (std::size_t r : ranks) {
    std::nth_element(v.begin() + from, v.begin() + r, v.end());
    from = r + 1;
  }
  auto quantile = [&](double q) {
    const double pos = q * double(v.size() - 1);
    const std::size_t i = std::size_t(pos);
    const double f = pos - double(i);
    return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
  };
  s.p16 = quantile(0.16);
  s.median = s.p50 = quantile(0.5);
  s.p84 = quantile(0.84);
  s.p90 = quantile(0.90);
  s.p95 = quantile(0.95);
  return s;
}

std::string AsprsClassName(int code) {
  switch (code) {
    case 0: return "never_classified";
    case 1: return "unclassified";
    case 2: return "ground";
    case 3: return "low_vegetation";
    case 4: return "medium_vegetation";
    case 5: return "high_vegetation";
    case 6: return "building";
    case 7: return "low_noise";
    case 9: return "water";
    case 10: return "rail";
    case 11: return "road_surface";
    case 13: return "wire_guard";
    case 14: return "wire_conductor";
    case 15: return "transmission_tower";
    case 17: return "bridge_deck";
    case 18: return "high_noise";
    default: return fmt::format("class_{}", code);
  }
}

nlohmann::ordered_json DistanceSummary::ToJson() const {
  return {{"count", count}, {"mean_m", mean}, {"median_m", median}, {"rmse_m", rmse}, {"p16_m", p16}, {"p50_m", p50},
          {"p84_m", p84}, {"p90_m", p90}, {"p95_m", p95}, {"max_m", max}};
}

nlohmann::ordered_json LidarToMeshResult::ToJson() const {
  nlohmann::ordered_json j;
  j["method"] = method;
  j["lidar_points"] = lidar_points;
  j["evaluated"] = evaluated;
  j["outside_footprint"] = outside_footprint;
  j["beyond_max_distance"] = beyond_max;
  j["distance"] = distance.ToJson();
  j["vertical_difference"] = vertical.ToJson();
  j["vertical_difference"]["note"] = "LIDAR minus mesh along the vertical; the quantiles are of the signed values";
  j["vertical_abs"] = vertical_abs.ToJson();
  if (!by_class.empty()) {
    j["distance_by_class"] = nlohmann::ordered_json::object();
    for (const auto& [name, d] : by_class) j["distance_by_class"][name] = d.ToJson();
  }
  j["histogram"] = {{"bin_m", histogram_edges.size() > 1 ? histogram_edges[1] - histogram_edges[0] : 0.0}, {"counts", histogram}};
  j["seconds"] = seconds;
  j["points_per_second"] = points_per_second;
  return j;
}

LidarToMeshResult LidarToMesh(const LidarToMeshOptions& o, const TriangleMesh& mesh, const PointCloud& lidar, int threads) {
  o.Check();
  const auto t0 = std::chrono::steady_clock::now();
  if (mesh.faces.empty()) throw Error("evaluate: the mesh has no triangles");
  if (lidar.empty()) throw Error("evaluate: the LIDAR cloud is empty");
  const std::string crs = CommonCrs(mesh.crs_wkt, "mesh", lidar.crs_wkt, "LIDAR", "evaluate");
  const double mpu = crs.empty() ? 1.0 : DescribeCrs(crs).metres_per_unit;
  LidarToMeshResult r;
  r.method = o.method;
  r.lidar_points = lidar.size();
  // Local frame in metres about the mesh's centre.
  const Eigen::Vector3d centre = mesh.Bounds().center();
  std::vector<Eigen::Vector3f> verts(mesh.vertices.size());
  for (std::size_t i = 0; i < verts.size(); ++i) verts[i] = ((mesh.vertices[i] - centre) * mpu).cast<float>();
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  std::unique_ptr<RayScene> scene;
  arena.execute([&] {
    scene = std::make_unique<RayScene>(verts, mesh.faces, threads > 0 ? threads : 2, RayScene::BuildQuality::kMedium);
  });
  VertexCloud vc{&verts};
  std::unique_ptr<VertexTree> tree;
  if (o.method == "three_nearest") {
    tree = std::make_unique<VertexTree>(3, vc, nanoflann::KDTreeSingleIndexAdaptorParams(16));
    tree->buildIndex();
  }
  const float zmax = float((mesh.Bounds().max().z() - centre.z()) * mpu + 10);
  const std::size_t n = lidar.size();
  std::vector<float> dist(n, std::numeric_limits<float>::quiet_NaN()), dz(n, std::numeric_limits<float>::quiet_NaN());
  std::vector<std::uint8_t> state(n, 0);  // 0 evaluated, 1 outside footprint, 2 beyond max distance
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& range) {
      for (std::size_t i = range.begin(); i < range.end(); ++i) {
        const Eigen::Vector3f p = ((lidar.xyz[i] - centre) * mpu).cast<float>();
        // Vertical difference: the highest mesh surface on the point's vertical line.
        const RayHit down = scene->Intersect(Eigen::Vector3f(p.x(), p.y(), std::max(zmax, p.z() + 10)), Eigen::Vector3f(0, 0, -1));
        if (down.valid()) dz[i] = p.z() - (std::max(zmax, p.z() + 10) - down.t);
        else if (o.footprint_only) {
          state[i] = 1;
          continue;
        }
        float d = std::numeric_limits<float>::infinity();
        if (o.method == "exact") {
          // The surface point on the vertical line bounds the search sphere (the result is unchanged,
          // the BVH traversal much shorter than from max_distance_m).
          const float bound = std::isfinite(dz[i]) ? std::min(float(o.max_distance_m), std::abs(dz[i]) * 1.0001f + 1e-3f)
                                                   : float(o.max_distance_m);
          const RayHit h = scene->Closest(p, bound);
          if (h.valid()) d = h.t;
        } else {
          std::uint32_t idx[3];
          float d2[3];
          if (tree->knnSearch(p.data(), 3, idx, d2) == 3)
            d = (ClosestPointOnTriangle(p, verts[idx[0]], verts[idx[1]], verts[idx[2]]) - p).norm();
        }
        if (!(d <= o.max_distance_m)) {
          state[i] = 2;
          continue;
        }
        dist[i] = d;
      }
    });
  });
  std::vector<double> dv, zv, zabs;
  dv.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (state[i] == 1) ++r.outside_footprint;
    else if (state[i] == 2) ++r.beyond_max;
    else {
      dv.push_back(dist[i]);
      r.indices.push_back(std::uint32_t(i));
      r.distances.push_back(dist[i]);
      r.dz.push_back(dz[i]);
      if (std::isfinite(dz[i])) zv.push_back(dz[i]), zabs.push_back(std::abs(dz[i]));
    }
  }
  r.evaluated = dv.size();
  const int bins = int(std::ceil(o.histogram_max_m / o.histogram_bin_m));
  r.histogram.assign(bins, 0);
  for (int k = 0; k <= bins; ++k) r.histogram_edges.push_back(k * o.histogram_bin_m);
  for (double d : dv) ++r.histogram[std::min(bins - 1, int(d / o.histogram_bin_m))];
  r.distance = SummariseDistances(dv);
  r.vertical = SummariseDistances(zv);
  r.vertical_abs = SummariseDistances(zabs);
  if (lidar.classification.size() == n) {
    std::map<int, std::vector<double>> per_class;
    for (std::size_t k = 0; k < r.indices.size(); ++k) per_class[lidar.classification[r.indices[k]]].push_back(r.distances[k]);
    for (auto& [code, v] : per_class) r.by_class[AsprsClassName(code)] = SummariseDistances(std::move(v));
  }
  // Error map: median distance per cell over the evaluated points (CRS units for the raster).
  {
    Eigen::Vector2d lo = Eigen::Vector2d::Constant(1e300), hi = -lo;
    for (std::size_t i = 0; i < n; ++i)
      if (state[i] == 0) lo = lo.cwiseMin(lidar.xyz[i].head<2>()), hi = hi.cwiseMax(lidar.xyz[i].head<2>());
    const double cell = o.error_map_cell_m / mpu;
    if (r.evaluated > 0) {
      const int cols = std::max(1, int(std::ceil((hi.x() - lo.x()) / cell))), rows = std::max(1, int(std::ceil((hi.y() - lo.y()) / cell)));
      if (double(cols) * rows > 1e8) throw Error("evaluate: error_map_cell_m gives more than 100 million cells; use a larger one");
      // The distances grouped by cell (a counting sort: two flat arrays, not a vector per cell).
      const std::size_t ncells = std::size_t(cols) * rows;
      std::vector<std::uint32_t> cell_of(n), start(ncells + 1, 0);
      for (std::size_t i = 0; i < n; ++i) {
        if (state[i] != 0) continue;
        const int c = std::min(cols - 1, int((lidar.xyz[i].x() - lo.x()) / cell));
        const int rr = std::min(rows - 1, int((hi.y() - lidar.xyz[i].y()) / cell));
        cell_of[i] = std::uint32_t(std::size_t(rr) * cols + c);
        ++start[cell_of[i] + 1];
      }
      for (std::size_t k = 0; k < ncells; ++k) start[k + 1] += start[k];
      std::vector<float> grouped(start[ncells]);
      std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
      for (std::size_t i = 0; i < n; ++i)
        if (state[i] == 0) grouped[fill[cell_of[i]]++] = dist[i];
      cv::Mat m(rows, cols, CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
      for (std::size_t k = 0; k < ncells; ++k) {
        if (start[k] == start[k + 1]) continue;
        const auto first = grouped.begin() + start[k], last = grouped.begin() + start[k + 1];
        const auto mid = first + (last - first) / 2;
        std::nth_element(first, mid, last);
        m.at<float>(int(k / cols), int(k % cols)) = *mid;
      }
      r.error_map.bands = {m};
      r.error_map.band_names = {"distance_m"};
      r.error_map.nodata = {std::numeric_limits<double>::quiet_NaN()};
      r.error_map.geo_transform = GeoTransform::NorthUp(lo.x(), hi.y(), cell);
      r.error_map.crs_wkt = crs;
    }
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.points_per_second = r.seconds > 0 ? double(n) / r.seconds : 0;
  return r;
}

cv::Mat HistogramPicture(const LidarToMeshResult& r, const std::string& title) {
  const int W = 760, H = 440, left = 70, right = 20, top = 40, bottom = 60;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  const int bins = int(r.histogram.size());
  if (bins == 0) return img;
  const double total = std::max<double>(1, double(r.evaluated));
  double peak = 0;
  for (std::size_t c : r.histogram) peak = std::max(peak, double(c) / total);
  peak = std::max(peak, 1e-6);
  const double xmax = r.histogram_edges.back();
  const int pw = W - left - right, ph = H - top - bottom;
  auto X = [&](double m) { return left + int(std::lround(m / xmax * pw)); };
  auto Y = [&](double f) { return top + ph - int(std::lround(f / (peak * 1.1) * ph)); };
  for (int k = 0; k < bins; ++k) {
    const double f = double(r.histogram[k]) / total;
    cv::rectangle(img, cv::Point(X(r.histogram_edges[k]) + 1, Y(f)), cv::Point(X(r.histogram_edges[k + 1]) - 1, Y(0)),
                  cv::Scalar(180, 110, 40), cv::FILLED);
  }
  // Axes, ticks and labels.
  cv::line(img, {left, top + ph}, {left + pw, top + ph}, cv::Scalar(0, 0, 0), 1);
  cv::line(img, {left, top}, {left, top + ph}, cv::Scalar(0, 0, 0), 1);
  const double xstep = xmax <= 2 ? 0.25 : (xmax <= 6 ? 0.5 : std::ceil(xmax / 10));
  for (double x = 0; x <= xmax + 1e-9; x += xstep) {
    cv::line(img, {X(x), top + ph}, {X(x), top + ph + 5}, cv::Scalar(0, 0, 0), 1);
    cv::putText(img, fmt::format("{:g}", x), {X(x) - 10, top + ph + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  const double ystep = peak * 1.1 / 5;
  for (int k = 0; k <= 5; ++k) {
    const double f = k * ystep;
    cv::line(img, {left - 5, Y(f)}, {left, Y(f)}, cv::Scalar(0, 0, 0), 1);
    cv::putText(img, fmt::format("{:.1f}%", 100 * f), {4, Y(f) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  cv::putText(img, "distance from LIDAR point to mesh (m)", {left + pw / 2 - 150, H - 14}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, "fraction of points per bin", {left + 6, top - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, title, {left + 220, top - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  auto mark = [&](double m, const cv::Scalar& colour, const std::string& label, int dy) {
    if (m > xmax) return;
    cv::line(img, {X(m), top}, {X(m), top + ph}, colour, 2);
    cv::putText(img, label, {X(m) + 4, top + 14 + dy}, cv::FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv::LINE_AA);
  };
  mark(r.distance.median, cv::Scalar(30, 140, 30), fmt::format("median {:.2f} m", r.distance.median), 0);
  mark(r.distance.mean, cv::Scalar(30, 30, 200), fmt::format("mean {:.2f} m", r.distance.mean), 18);
  return img;
}

cv::Mat ErrorMapPicture(const Raster& map, double max_m, const std::string& title) {
  if (map.bands.empty()) return cv::Mat(64, 256, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Mat& v = map.bands[0];
  cv::Mat u8(v.size(), CV_8U), mask(v.size(), CV_8U);
  for (int r = 0; r < v.rows; ++r)
    for (int c = 0; c < v.cols; ++c) {
      const float x = v.at<float>(r, c);
      mask.at<uchar>(r, c) = std::isfinite(x) ? 255 : 0;
      u8.at<uchar>(r, c) = std::isfinite(x) ? cv::saturate_cast<uchar>(255.0 * std::min(1.0, x / max_m)) : 0;
    }
  cv::Mat colour;
  cv::applyColorMap(u8, colour, cv::COLORMAP_TURBO);
  colour.setTo(cv::Scalar(60, 60, 60), mask == 0);
  const double f = std::max(1.0, 640.0 / std::max(v.cols, v.rows));
  cv::Mat big;
  cv::resize(colour, big, cv::Size(), f, f, cv::INTER_NEAREST);
  cv::Mat out(big.rows + 70, std::max(big.cols, 520), CV_8UC3, cv::Scalar(255, 255, 255));
  big.copyTo(out(cv::Rect(0, 30, big.cols, big.rows)));
  cv::putText(out, title, {6, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  // Colour bar 0 .. max_m.
  const int y = big.rows + 40;
  for (int k = 0; k < 256; ++k) {
    cv::Mat px(1, 1, CV_8U, cv::Scalar(k)), pc;
    cv::applyColorMap(px, pc, cv::COLORMAP_TURBO);
    cv::line(out, {10 + k, y}, {10 + k, y + 12}, cv::Scalar(pc.at<cv::Vec3b>(0, 0)), 1);
  }
  cv::putText(out, fmt::format("0 .. {:.1f} m; grey: no points", max_m), {275, y + 11}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  return out;
}

namespace {
// Runs `score`; a failure other than a bad option is said of the two files compared.
template <class F>
auto ScorePair(const std::filesystem::path& a, const std::filesystem::path& b, F&& score) {
  try {
    return score();
  } catch (const InvalidOption&) {
    throw;
  } catch (const Error& e) {
    throw Error(fmt::format("{} vs {}: {}", a.string(), b.string(), e.what()));
  }
}
}  // namespace

nlohmann::ordered_json RunEvaluate(const LidarToMeshOptions& options, const EvaluateRequest& req) {
  options.Check();
  const bool lidar_pair = !req.mesh.empty() && !req.lidar.empty(), camera_pair = !req.cameras.empty() && !req.truth_cameras.empty();
  if (req.mesh.empty() != req.lidar.empty()) throw InvalidOption("evaluate: --mesh and --lidar go together");
  const bool gps_pair = !req.cameras.empty() && !req.dataset.empty();
  if (!req.truth_cameras.empty() && req.cameras.empty()) throw InvalidOption("evaluate: --truth-cameras needs --cameras");
  if (!req.dataset.empty() && req.cameras.empty()) throw InvalidOption("evaluate: --dataset needs --cameras (their centres against its GPS)");
  if (!req.registered_cameras.empty() && !camera_pair)
    throw InvalidOption("evaluate: --registered-cameras goes with --cameras and --truth-cameras (scored beside the calibrated ones)");
  if (!req.cameras.empty() && !camera_pair && !gps_pair)
    throw InvalidOption("evaluate: --cameras goes with --truth-cameras (simulator truth) or --dataset (its GPS)");
  const bool dem_pair = !req.dem.empty() && !req.truth_dsm.empty();
  if (!req.dem.empty() && req.truth_dsm.empty()) throw InvalidOption("evaluate: --dem needs --truth-dsm");
  if (req.dem.empty() && !req.truth_dsm.empty() && req.model.empty())
    throw InvalidOption("evaluate: --truth-dsm goes with --dem or with --model and --transform");
  const bool depth_pair = !req.depth_maps.empty() && !req.truth_mesh.empty();
  if (req.depth_maps.empty() != req.truth_mesh.empty()) throw InvalidOption("evaluate: --depth-maps and --truth-mesh go together");
  const bool georegistration = !req.model.empty();
  if (georegistration && (req.transform.empty() || req.truth_dsm.empty()))
    throw InvalidOption("evaluate: --model goes with --transform and --truth-dsm (the registration to score, and the truth)");
  const bool detection_pair = !req.detections.empty() && !req.truth_movers.empty();
  if (req.detections.empty() != req.truth_movers.empty()) throw InvalidOption("evaluate: --detections and --truth-movers go together");
  if (!lidar_pair && !camera_pair && !gps_pair && !dem_pair && !depth_pair && !georegistration && !detection_pair)
    throw InvalidOption(
        "evaluate: give --mesh with --lidar, --cameras with --truth-cameras or --dataset, --dem with --truth-dsm, --depth-maps with --truth-mesh, "
        "--model with --transform and --truth-dsm, or --detections with --truth-movers");
  nlohmann::ordered_json j;
  j["schema"] = "wami.evaluate_report";
  j["version"] = 1;
  LidarToMeshOptions copy = options;
  j["options"] = FieldsToJson(ListFields(copy));
  nlohmann::ordered_json outputs = nlohmann::ordered_json::array();
  std::error_code ec;
  std::filesystem::create_directories(req.out, ec);
  if (ec) throw FileError(req.out.string(), "cannot create the folder: " + ec.message());
  // Read once for the camera and the GPS comparisons.
  std::optional<CameraSet> est;
  if (!req.cameras.empty()) est = ReadCameraSet(req.cameras);
  std::optional<Dataset> dataset;
  if (!req.dataset.empty()) dataset = ReadDataset(req.dataset);
  std::optional<Sim3d> images_frame;  // the calibrated frame's alignment to the true one (camera evaluation)
  if (camera_pair) {
    const CameraSet truth = ReadCameraSet(req.truth_cameras);
    auto mount = [](const std::filesystem::path& p) -> std::optional<Eigen::Matrix3d> {
      try {
        const auto doc = nlohmann::json::parse(ReadFileText(p));
        if (doc.contains("body_from_camera")) return Matrix3FromJson(doc["body_from_camera"]);
      } catch (const std::exception&) {
      }
      return std::nullopt;
    };
    const std::vector<Eigen::Vector3d> points = TruthSurfacePoints(req.truth_cameras);
    // With the dataset, the INS record of each frame (for the mount relative to the INS).
    std::map<std::int64_t, Eigen::Matrix3d> ins;
    if (dataset) {
      const ProjectedCrs crs(dataset->crs);
      for (const FrameRecord& f : dataset->frames)
        if (f.gps_ins) ins[f.id] = WorldFromBodyIns(*f.gps_ins, crs);
    }
    j["cameras"] = ScorePair(req.cameras, req.truth_cameras, [&] {
      const CameraAccuracy a = EvaluateCameras(*est, truth, points, mount(req.cameras), mount(req.truth_cameras), ins);
      if (!points.empty()) images_frame = a.true_from_estimated_images;  // the georegistration's second truth, below
      return a.ToJson();
    });
    if (!req.registered_cameras.empty()) {
      j["cameras_registered"] = ScorePair(req.registered_cameras, req.truth_cameras, [&] {
        return EvaluateCameras(ReadCameraSet(req.registered_cameras), truth, points, mount(req.registered_cameras), mount(req.truth_cameras), ins)
            .ToJson();
      });
      j["inputs"]["registered_cameras"] = req.registered_cameras.string();
    }
    j["inputs"]["cameras"] = req.cameras.string();
    j["inputs"]["truth_cameras"] = req.truth_cameras.string();
    spdlog::info("evaluate: {} cameras: relative registration median {:.3f} px, centres {:.2f} m ({:.2f} m after a similarity), attitude {:.4f} deg",
                 j["cameras"]["frames"].get<std::size_t>(), j["cameras"]["relative_registration_px"]["median_m"].get<double>(),
                 j["cameras"]["centre_error_m"]["median_m"].get<double>(), j["cameras"]["centre_error_after_similarity_m"]["median_m"].get<double>(),
                 j["cameras"]["attitude_error_deg"]["median_m"].get<double>());
  }
  if (gps_pair) {
    j["cameras_vs_gps"] = ScorePair(req.cameras, req.dataset, [&] { return EvaluateCentresAgainstGps(*est, *dataset).ToJson(); });
    j["inputs"]["cameras"] = req.cameras.string();
    j["inputs"]["dataset"] = req.dataset.string();
    spdlog::info("evaluate: {} camera centres vs the GPS: {:.2f} m RMS about the mean offset, {:.2f} m RMS after the best similarity",
                 j["cameras_vs_gps"]["frames"].get<std::size_t>(), j["cameras_vs_gps"]["about_mean_m"]["rmse_m"].get<double>(),
                 j["cameras_vs_gps"]["after_similarity_m"]["rmse_m"].get<double>());
  }
  if (dem_pair) {
    std::optional<Sim3d> t;
    if (!req.transform.empty()) t = ReadSimilarity(req.transform);
    const Raster dem = ReadRaster(req.dem), truth = ReadRaster(req.truth_dsm);
    std::optional<Raster> classes;
    if (!req.truth_classes.empty()) classes = ReadRaster(req.truth_classes);
    const DemAccuracy d = ScorePair(req.dem, req.truth_dsm, [&] { return EvaluateDem(dem, truth, classes ? &*classes : nullptr, t); });
    WriteGeoTiff(req.out / "dem_error.tif", d.error_map);
    WriteImage(req.out / "dem_error.png", ColourSigned(d.error_map.bands[0], 2.0));
    outputs.push_back("dem_error.tif");
    outputs.push_back("dem_error.png");
    j["dem"] = d.ToJson();
    j["dem"]["georegistered"] = t.has_value();
    j["inputs"]["dem"] = req.dem.string();
    j["inputs"]["truth_dsm"] = req.truth_dsm.string();
    spdlog::info("evaluate: DEM vs truth: median |error| {:.2f} m, RMSE {:.2f} m over {} cells", d.abs_error.median, d.abs_error.rmse,
                 d.abs_error.count);
  }
  if (georegistration) {
    j["georegistration"] = ScorePair(req.model, req.truth_dsm, [&] {
      // With the cameras the model was made from and their truth: the camera evaluation's alignment (without a
      // truth mesh there is none, and TrueFromCalibratedFrame says so).
      const std::optional<Sim3d> true_from_frame =
          !camera_pair ? std::nullopt : images_frame ? images_frame : std::optional<Sim3d>(TrueFromCalibratedFrame(req.cameras, req.truth_cameras));
      // The frame registration beside the transform (wami georegister's report), when there is one.
      std::optional<Sim3d> frame_registration;
      const std::filesystem::path beside = req.transform.parent_path() / "georegister_report.json";
      if (true_from_frame && std::filesystem::exists(beside)) {
        const nlohmann::json g = nlohmann::json::parse(ReadFileText(beside), nullptr, false);
        if (!g.is_discarded() && g.contains("frame_registration")) frame_registration = SimilarityFromJson(g["frame_registration"]);
      }
      return EvaluateGeoregistration(GeoregisterOptions(), req.model, ReadSimilarity(req.transform), req.truth_dsm, std::nullopt,
                                     req.threads, true_from_frame, frame_registration);
    });
    j["inputs"]["model"] = req.model.string();
    const auto& g = j["georegistration"];
    spdlog::info("evaluate: georegistration vs truth: {:.3f} m horizontal, {:.3f} m vertical RMS, {:.4f} deg, scale error {:.1e}",
                 g["horizontal_rms_m"].get<double>(), g["vertical_rms_m"].get<double>(), g["rotation_deg"].get<double>(),
                 g["scale_error"].get<double>());
  }
  if (detection_pair) {
    // The collection and its truth lie around the movers file (SIM/truth/movers.csv).
    const std::filesystem::path truth_dir = req.truth_movers.parent_path(), sim = truth_dir.parent_path();
    const Dataset ds = ReadDataset(sim);
    const std::filesystem::path report = req.detections / "detect_report.json";
    std::vector<std::int64_t> frames;
    try {
      const auto doc = nlohmann::json::parse(ReadFileText(report));
      for (const auto& f : doc.at("frames"))
        if (!f.contains("skipped")) frames.push_back(f.at("frame").get<std::int64_t>());
    } catch (const nlohmann::json::exception& e) {
      throw FileError(report.string(), std::string("not a wami detect report: ") + e.what());
    }
    const Raster dsm = std::filesystem::exists(truth_dir / "dsm.tif") ? ReadRaster(truth_dir / "dsm.tif") : Raster();
    DetectionScoreOptions score;
    score.targets_first = !req.score_nearest_first;
    const std::vector<Detection> detections = ReadDetectionsCsv(req.detections / "detections.csv", ds.origin);
    std::vector<DetectionOutcome> outcomes;
    j["detections"] = ScoreDetections(detections, ReadMoversCsv(req.truth_movers), ReadCameraSet(truth_dir / "truth.json"), ds, frames,
                                      dsm, score, &outcomes);
    WriteFileAtomic(req.out / "detection_outcomes.csv", DetectionOutcomesCsv(outcomes));
    outputs.push_back("detection_outcomes.csv");
    j["inputs"]["detections"] = req.detections.string();
    j["inputs"]["truth_movers"] = req.truth_movers.string();
  }
  if (depth_pair) {
    std::optional<Sim3d> t;
    if (!req.transform.empty()) t = ReadSimilarity(req.transform);
    UncertaintyCalibration u;
    tbb::task_arena arena(req.threads > 0 ? req.threads : tbb::task_arena::automatic);
    arena.execute([&] { u = EvaluateUncertainty(req.depth_maps, req.truth_mesh, t); });
    j["uncertainty"] = u.ToJson();
    j["inputs"]["depth_maps"] = req.depth_maps.string();
    j["inputs"]["truth_mesh"] = req.truth_mesh.string();
    WriteImage(req.out / "uncertainty_calibration.png",
               CalibrationPicture(u.pooled, &u.confident, fmt::format("depth uncertainty vs truth, {} maps{}", u.per_map.size(),
                                                        t ? ", georegistered" : "")));
    outputs.push_back("uncertainty_calibration.png");
    spdlog::info("evaluate: depth uncertainty over {} maps, {} px: {:.1f} % of true depths inside the 90 % intervals, "
                 "LE90 {:.1f} %, CE90 {:.1f} %, median |error|/std {:.2f}; the {} px with LE90 <= {:g} m: {:.1f} %, LE90 {:.1f} %",
                 u.per_map.size(), u.pooled.pixels, 100 * u.pooled.inside_depth_interval, 100 * u.pooled.inside_le90,
                 100 * u.pooled.inside_ce90, u.pooled.median_normalised_error, u.confident.pixels, u.confident_le90_m,
                 100 * u.confident.inside_depth_interval, 100 * u.confident.inside_le90);
  }
  if (lidar_pair) {
    const TriangleMesh mesh = ReadMesh(req.mesh);
    const std::string ext = req.lidar.extension().string();
    const PointCloud lidar = ext == ".ply" || ext == ".PLY" ? ReadPlyPointCloud(req.lidar) : ReadLas(req.lidar);
    const LidarToMeshResult r = ScorePair(req.lidar, req.mesh, [&] { return LidarToMesh(options, mesh, lidar, req.threads); });
    spdlog::info("evaluate: {} of {} LIDAR points within the mesh's footprint: median {:.3f} m, mean {:.3f} m, RMSE {:.3f} m ({:.2f} s)",
                 r.evaluated, r.lidar_points, r.distance.median, r.distance.mean, r.distance.rmse, r.seconds);
    std::string csv = "bin_lo_m,bin_hi_m,count,fraction\n";
    for (std::size_t k = 0; k < r.histogram.size(); ++k)
      csv += fmt::format("{:.4f},{:.4f},{},{:.6f}\n", r.histogram_edges[k], r.histogram_edges[k + 1], r.histogram[k],
                         r.evaluated ? double(r.histogram[k]) / r.evaluated : 0.0);
    WriteFileAtomic(req.out / "histogram.csv", csv);
    WriteImage(req.out / "histogram.png",
               HistogramPicture(r, fmt::format("{} points, {}", r.evaluated, options.method == "exact" ? "exact distance" : "3-nearest-vertex facet")));
    outputs.push_back("histogram.csv");
    outputs.push_back("histogram.png");
    if (!r.error_map.bands.empty()) {
      WriteGeoTiff(req.out / "error_map.tif", r.error_map);
      WriteImage(req.out / "error_map.png", ErrorMapPicture(r.error_map, std::max(0.5, 2 * r.distance.p90), "LIDAR-to-mesh distance"));
      outputs.push_back("error_map.tif");
      outputs.push_back("error_map.png");
    }
    // The evaluated points with their distances, for CloudCompare or QGIS.
    PointCloud pts;
    pts.crs_wkt = lidar.crs_wkt;
    for (std::uint32_t i : r.indices) pts.xyz.push_back(lidar.xyz[i]);
    if (lidar.classification.size() == lidar.size())
      for (std::uint32_t i : r.indices) pts.classification.push_back(lidar.classification[i]);
    pts.scalars = {ScalarField{"distance", r.distances}, ScalarField{"dz", r.dz}};
    if (!pts.empty()) {
      WriteLas(req.out / "lidar_distances.las", pts);
      outputs.push_back("lidar_distances.las");
    }
    j["inputs"]["mesh"] = req.mesh.string();
    j["inputs"]["lidar"] = req.lidar.string();
    j["inputs"]["mesh_triangles"] = mesh.faces.size();
    j["lidar_to_mesh"] = r.ToJson();
  }
  j["outputs"] = outputs;
  WriteFileAtomic(req.out / "evaluate_report.json", j.dump(2) + "\n");
  return j;
}

}  // namespace wami

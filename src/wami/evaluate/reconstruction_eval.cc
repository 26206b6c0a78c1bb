#include "wami/evaluate/reconstruction_eval.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>

#include "spdlog/fmt/fmt.h"

#include "wami/core/error.h"
#include "wami/core/random.h"
#include "wami/core/statistics.h"
#include "wami/io/ply.h"
#include "wami/reconstruct/depth_map_io.h"
#include "wami/sensor/geodesy.h"

namespace wami {

const char* SurfaceClassName(int code) {
  static const char* names[] = {"unknown", "ground", "paved", "roof", "uniform_roof", "wall", "tree",
                                "stack", "stadium", "vehicle", "person", "construction"};
  return code >= 0 && code <= 11 ? names[code] : "unknown";
}

nlohmann::ordered_json DistanceStats::ToJson() const {
  return {{"count", count}, {"median_m", median}, {"mean_m", mean}, {"rms_m", rms}, {"p90_m", p90},
          {"max_m", max}, {"within_0_5m", within_0_5m}, {"within_1m", within_1m}};
}

DistanceStats Summarise(std::vector<float> d) {
  DistanceStats s;
  s.count = d.size();
  if (d.empty()) return s;
  std::sort(d.begin(), d.end());
  auto q = [&](double f) { return double(d[std::min(d.size() - 1, std::size_t(f * double(d.size())))]); };
  s.median = q(0.5);
  s.p90 = q(0.9);
  s.max = d.back();
  double sum = 0, sum2 = 0;
  std::size_t half = 0, one = 0;
  for (float v : d) {
    sum += v, sum2 += double(v) * v;
    half += v <= 0.5f;
    one += v <= 1.0f;
  }
  s.mean = sum / double(d.size());
  s.rms = std::sqrt(sum2 / double(d.size()));
  s.within_0_5m = double(half) / double(d.size());
  s.within_1m = double(one) / double(d.size());
  return s;
}

TruthSurface ReadTruthSurface(const std::filesystem::path& path, const Eigen::Vector3d& origin) {
  TruthSurface t;
  t.mesh = ReadPlyMesh(path);
  for (auto& v : t.mesh.vertices) v -= origin;
  const ScalarField* cls = nullptr;
  for (const auto& s : t.mesh.vertex_scalars)
    if (s.name == "class") cls = &s;
  t.face_class.assign(t.mesh.faces.size(), 0);
  if (cls)
    for (std::size_t f = 0; f < t.mesh.faces.size(); ++f) t.face_class[f] = std::uint8_t(cls->values[t.mesh.faces[f][0]]);
  return t;
}

nlohmann::ordered_json MeshAccuracy::ToJson() const {
  nlohmann::ordered_json j;
  j["lidar_like"] = all.ToJson();
  j["in_measured_cells"] = measured_cells.ToJson();
  j["in_hole_filled_cells"] = filled_cells.ToJson();
  nlohmann::ordered_json c;
  for (const auto& [name, s] : by_class) c[name] = s.ToJson();
  j["by_class"] = c;
  j["inside_dem_le90"] = {{"all", inside_dem_le90}, {"measured_cells", inside_dem_le90_measured},
                          {"hole_filled_cells", inside_dem_le90_filled}};
  return j;
}

namespace {
std::vector<Eigen::Vector3f> ToFloat(const std::vector<Eigen::Vector3d>& v) {
  std::vector<Eigen::Vector3f> f(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) f[i] = v[i].cast<float>();
  return f;
}
// Index of the grid cell holding (x, y), or -1 outside the grid.
std::ptrdiff_t CellOf(const HeightGrid& g, double x, double y) {
  const int c = int(std::floor((x - g.x0) / g.spacing)), r = int(std::floor((g.y0 - y) / g.spacing));
  if (c < 0 || r < 0 || c >= g.cols || r >= g.rows) return -1;
  return std::ptrdiff_t(r) * g.cols + c;
}
// Whether (x, y) lies in a cell of the reconstruction that has a height (its own or hole-filled).
bool Covered(const HeightGrid& g, double x, double y) {
  const std::ptrdiff_t cell = CellOf(g, x, y);
  return cell >= 0 && !std::isnan(g.height[cell]);
}
}  // namespace

MeshAccuracy EvaluateMesh(const TriangleMesh& recon, const HeightGrid& footprint, const TruthSurface& truth,
                          double spacing, std::vector<MeshPost>* posts) {
  MeshAccuracy acc;
  const RayScene truth_scene(ToFloat(truth.mesh.vertices), truth.mesh.faces);
  const RayScene recon_scene(ToFloat(recon.vertices), recon.faces);
  // LIDAR-like posts over the footprint, jittered by half a spacing, on a lattice fixed in the world
  // frame (site (i, j) at ((i + 0.5) spacing, (j + 0.5) spacing)): two reconstructions of the same scene
  // are scored at the same places, whatever their extents.
  const double x_lo = footprint.x0, x_hi = footprint.x0 + footprint.cols * footprint.spacing;
  const double y_hi = footprint.y0, y_lo = footprint.y0 - footprint.rows * footprint.spacing;
  const int i0 = int(std::floor(x_lo / spacing)), j0 = int(std::floor(y_lo / spacing));
  const int nx = int(std::ceil(x_hi / spacing)) - i0, ny = int(std::ceil(y_hi / spacing)) - j0;
  // Per post site; distance_m < 0 where it has no post (outside the reconstruction or the truth).
  std::vector<MeshPost> post(std::size_t(std::max(0, nx)) * std::max(0, ny), MeshPost{.distance_m = -1.0f});
  tbb::parallel_for(tbb::blocked_range<int>(0, std::max(0, ny)), [&](const tbb::blocked_range<int>& rows) {
    for (int j = rows.begin(); j < rows.end(); ++j)
      for (int i = 0; i < nx; ++i) {
        Rng rng(Hash(0x11da7, std::uint64_t(std::int64_t(j + j0)), std::uint64_t(std::int64_t(i + i0))));
        const double x = (i0 + i + 0.5 + 0.5 * (rng.Uniform() - 0.5)) * spacing;
        const double y = (j0 + j + 0.5 + 0.5 * (rng.Uniform() - 0.5)) * spacing;
        const std::ptrdiff_t cell = CellOf(footprint, x, y);
        if (cell < 0 || std::isnan(footprint.height[cell])) continue;
        const RayHit hit = truth_scene.Intersect(Eigen::Vector3f(float(x), float(y), 5000.0f), Eigen::Vector3f(0, 0, -1));
        if (!hit.valid()) continue;
        const Eigen::Vector3f p(float(x), float(y), 5000.0f - hit.t);
        const RayHit near = recon_scene.Closest(p, 100.0f);
        post[std::size_t(j) * nx + i] = {float(x), float(y), p.z(), near.valid() ? near.t : 100.0f, footprint.height[cell],
                                         footprint.le90.empty() ? std::numeric_limits<float>::quiet_NaN() : footprint.le90[cell],
                                         truth.face_class[hit.triangle], footprint.count[cell] == 0};
      }
  });
  if (posts) posts->clear();
  std::vector<float> all, measured, hole_filled;
  std::map<int, std::vector<float>> per;
  std::size_t in[2] = {0, 0}, with[2] = {0, 0};  // inside the DEM's LE90: measured / hole-filled cells
  for (const MeshPost& q : post) {
    if (q.distance_m < 0) continue;
    all.push_back(q.distance_m);
    per[q.surface_class].push_back(q.distance_m);
    (q.hole_filled ? hole_filled : measured).push_back(q.distance_m);
    if (std::isfinite(q.dem_le90)) {
      ++with[q.hole_filled];
      in[q.hole_filled] += std::abs(q.dem_z - q.truth_z) <= q.dem_le90;
    }
    if (posts) posts->push_back(q);
  }
  auto share = [](std::size_t a, std::size_t b) { return b ? double(a) / double(b) : 0.0; };
  acc.inside_dem_le90 = share(in[0] + in[1], with[0] + with[1]);
  acc.inside_dem_le90_measured = share(in[0], with[0]);
  acc.inside_dem_le90_filled = share(in[1], with[1]);
  acc.all = Summarise(all);
  acc.measured_cells = Summarise(std::move(measured));
  acc.filled_cells = Summarise(std::move(hole_filled));
  for (auto& [c, v] : per) acc.by_class[SurfaceClassName(c)] = Summarise(std::move(v));
  // Walls: area samples on the truth's wall faces inside the footprint (a LIDAR has none).
  std::vector<float> wall;
  Rng rng(0x3a11);
  for (std::size_t f = 0; f < truth.mesh.faces.size(); ++f) {
    if (truth.face_class[f] != 5) continue;
    const auto& t = truth.mesh.faces[f];
    const Eigen::Vector3d a = truth.mesh.vertices[t[0]], b = truth.mesh.vertices[t[1]], c = truth.mesh.vertices[t[2]];
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const int samples = int(area / (spacing * spacing) + rng.Uniform());
    for (int s = 0; s < samples; ++s) {
      double u = rng.Uniform(), v = rng.Uniform();
      if (u + v > 1) u = 1 - u, v = 1 - v;
      const Eigen::Vector3d p = a + u * (b - a) + v * (c - a);
      if (!Covered(footprint, p.x(), p.y())) continue;
      const RayHit near = recon_scene.Closest(p.cast<float>(), 100.0f);
      wall.push_back(near.valid() ? near.t : 100.0f);
    }
  }
  if (!wall.empty()) acc.by_class["wall_surface"] = Summarise(std::move(wall));
  return acc;
}

const std::array<double, 6> kCoverageLevels = {0.5, 0.68, 0.8, 0.9, 0.95, 0.99};

nlohmann::ordered_json DepthAccuracy::ToJson() const {
  nlohmann::ordered_json j = {{"pixels", pixels}, {"height_error", height_error.ToJson()},
                              {"inside_depth_interval_90", inside_depth_interval}, {"inside_le90", inside_le90},
                              {"inside_ce90", inside_ce90}, {"median_normalised_error", median_normalised_error}};
  nlohmann::ordered_json curve = nlohmann::ordered_json::array();
  for (std::size_t k = 0; k < kCoverageLevels.size(); ++k)
    curve.push_back({{"nominal", kCoverageLevels[k]}, {"observed", gaussian_coverage[k]}});
  j["gaussian_coverage"] = curve;
  nlohmann::ordered_json bins = nlohmann::ordered_json::array();
  for (const Le90Bin& b : by_le90)
    bins.push_back({{"le90_from_m", b.lo_m}, {"le90_to_m", b.hi_m}, {"pixels", b.pixels}, {"p90_height_error_m", b.p90_error_m},
                    {"inside_le90", b.inside_le90}});
  j["by_predicted_le90"] = bins;
  j["note"] = "observed: share of true depths within the predicted interval (ideal = nominal); the Gaussian intervals are "
              "mode +- z * depth_std, the 90 % ones the posterior's own quantiles; normalised error |error| / depth_std "
              "has median 0.674 when calibrated";
  return j;
}

namespace {

// One pixel of a depth map against the truth: its vertical error, predicted LE90, |depth error| /
// depth_std (NaN without a std), and whether the truth fell inside its depth interval, LE90 and CE90.
struct PixelCheck {
  float error_m = 0, le90 = 0, normalised = 0;
  bool in_depth = false, in_le = false, in_ce = false;
};

// Every `stride`-th pixel with an estimate whose ray meets the truth (one ray cast each).
std::vector<PixelCheck> CheckPixels(const DepthMap& m, const RayScene& truth, int stride) {
  WAMI_CHECK(stride >= 1);
  const Eigen::Matrix3d k_inv = m.K.inverse();
  const Rigid3d world_from_cam = m.cam_from_world.Inverse();
  const Eigen::Matrix3d rot = world_from_cam.RotationMatrix();
  const Eigen::Vector3f centre = world_from_cam.translation.cast<float>();
  const bool have_std = m.depth_std.size() == m.depth.size();
  std::vector<std::vector<PixelCheck>> rows(m.height);
  tbb::parallel_for(tbb::blocked_range<int>(0, m.height), [&](const tbb::blocked_range<int>& range) {
    for (int v = range.begin(); v < range.end(); ++v) {
      if (v % stride) continue;
      for (int u = 0; u < m.width; u += stride) {
        const std::size_t pix = std::size_t(v) * m.width + u;
        if (!(m.depth[pix] > 0)) continue;
        const Eigen::Vector3d dir = rot * (k_inv * Eigen::Vector3d(u, v, 1));  // world metres per metre of depth
        const RayHit hit = truth.Intersect(centre, dir.normalized().cast<float>());
        if (!hit.valid()) continue;
        const double true_depth = hit.t / dir.norm();
        const double dd = m.depth[pix] - true_depth;
        PixelCheck c;
        c.error_m = float(std::abs(dd * dir.z()));
        c.le90 = m.le90[pix];
        c.normalised = have_std && m.depth_std[pix] > 0 ? float(std::abs(dd) / m.depth_std[pix]) : std::numeric_limits<float>::quiet_NaN();
        c.in_depth = true_depth >= m.depth_lo[pix] && true_depth <= m.depth_hi[pix];
        c.in_le = std::abs(dd * dir.z()) <= m.le90[pix];
        c.in_ce = std::abs(dd) * dir.head<2>().norm() <= m.ce90[pix];
        rows[v].push_back(c);
      }
    }
  });
  std::vector<PixelCheck> out;
  for (const auto& r : rows) out.insert(out.end(), r.begin(), r.end());
  return out;
}

// The statistics of the checked pixels with LE90 <= `max_le90_m`, pooled over the sets.
DepthAccuracy SummarisePixels(const std::vector<const std::vector<PixelCheck>*>& sets, double max_le90_m) {
  // Two-sided Gaussian quantiles of kCoverageLevels.
  const std::array<double, 6> z = {0.6745, 0.9945, 1.2816, 1.6449, 1.9600, 2.5758};
  std::vector<float> all, normalised, le90;
  std::size_t in_depth = 0, in_le = 0, in_ce = 0;
  std::array<std::size_t, 6> in_gauss{};
  for (const auto* set : sets)
    for (const PixelCheck& c : *set) {
      if (!(c.le90 <= max_le90_m)) continue;
      all.push_back(c.error_m);
      le90.push_back(c.le90);
      in_depth += c.in_depth, in_le += c.in_le, in_ce += c.in_ce;
      if (std::isfinite(c.normalised)) {
        normalised.push_back(c.normalised);
        for (std::size_t k = 0; k < z.size(); ++k) in_gauss[k] += c.normalised <= z[k];
      }
    }
  DepthAccuracy acc;
  acc.pixels = all.size();
  if (acc.pixels) {
    acc.inside_depth_interval = double(in_depth) / double(acc.pixels);
    acc.inside_le90 = double(in_le) / double(acc.pixels);
    acc.inside_ce90 = double(in_ce) / double(acc.pixels);
  }
  if (!normalised.empty()) {
    for (std::size_t k = 0; k < z.size(); ++k) acc.gaussian_coverage[k] = double(in_gauss[k]) / double(normalised.size());
    acc.median_normalised_error = Median(normalised);
  }
  const double edges[] = {0, 0.5, 1, 2, 5, 10, 25, std::numeric_limits<double>::infinity()};
  for (int b = 0; b + 1 < int(std::size(edges)); ++b) {
    std::vector<float> errors;
    std::size_t inside = 0;
    for (std::size_t i = 0; i < all.size(); ++i)
      if (le90[i] >= edges[b] && le90[i] < edges[b + 1]) errors.push_back(all[i]), inside += all[i] <= le90[i];
    if (errors.empty()) continue;
    DepthAccuracy::Le90Bin bin{edges[b], edges[b + 1], errors.size(), 0, double(inside) / double(errors.size())};
    bin.p90_error_m = Summarise(std::move(errors)).p90;
    acc.by_le90.push_back(bin);
  }
  acc.height_error = Summarise(std::move(all));
  return acc;
}

}  // namespace

DepthAccuracy EvaluateDepthMaps(const std::vector<const DepthMap*>& maps, const RayScene& truth, int stride, double max_le90_m) {
  std::vector<std::vector<PixelCheck>> checks;
  for (const DepthMap* m : maps) checks.push_back(CheckPixels(*m, truth, stride));
  std::vector<const std::vector<PixelCheck>*> sets;
  for (const auto& c : checks) sets.push_back(&c);
  return SummarisePixels(sets, max_le90_m);
}

DepthAccuracy EvaluateDepthMap(const DepthMap& m, const RayScene& truth, int stride) { return EvaluateDepthMaps({&m}, truth, stride); }

cv::Mat CalibrationPicture(const DepthAccuracy& acc, const DepthAccuracy* confident, const std::string& title) {
  const int W = 520, H = 520, left = 70, right = 170, top = 40, bottom = 60;
  const int pw = W - left - right, ph = H - top - bottom;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  auto P = [&](double nominal, double observed) {
    return cv::Point(left + int(std::lround(nominal * pw)), top + ph - int(std::lround(std::clamp(observed, 0.0, 1.0) * ph)));
  };
  const cv::Scalar black(0, 0, 0), grey(170, 170, 170), blue(180, 110, 40), red(40, 40, 200);
  for (int k = 0; k <= 10; ++k) {
    cv::line(img, P(k / 10.0, 0), P(k / 10.0, 1), cv::Scalar(235, 235, 235), 1);
    cv::line(img, P(0, k / 10.0), P(1, k / 10.0), cv::Scalar(235, 235, 235), 1);
  }
  cv::rectangle(img, P(0, 1), P(1, 0), black, 1);
  cv::line(img, P(0, 0), P(1, 1), grey, 1, cv::LINE_AA);
  for (int k = 0; k <= 5; ++k) {
    const double f = k / 5.0;
    cv::putText(img, fmt::format("{:.1f}", f), P(f, 0) + cv::Point(-10, 18), cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
    cv::putText(img, fmt::format("{:.1f}", f), P(0, f) + cv::Point(-30, 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  }
  cv::putText(img, "nominal coverage", {left + pw / 2 - 60, H - 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45, black, 1, cv::LINE_AA);
  cv::putText(img, "observed", {6, top - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.45, black, 1, cv::LINE_AA);
  cv::putText(img, title, {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, black, 1, cv::LINE_AA);
  const cv::Scalar orange(30, 140, 240);
  auto curve = [&](const DepthAccuracy& a, const cv::Scalar& colour) {
    cv::Point prev = P(0, 0);
    for (std::size_t k = 0; k < kCoverageLevels.size(); ++k) {
      const cv::Point q = P(kCoverageLevels[k], a.gaussian_coverage[k]);
      cv::line(img, prev, q, colour, 2, cv::LINE_AA);
      cv::circle(img, q, 4, colour, cv::FILLED, cv::LINE_AA);
      prev = q;
    }
  };
  curve(acc, blue);
  if (confident && confident->pixels > 0) curve(*confident, orange);
  const std::pair<const char*, double> marks[] = {
      {"depth 5-95 %", acc.inside_depth_interval}, {"LE90", acc.inside_le90}, {"CE90", acc.inside_ce90}};
  int y = top + 10;
  cv::circle(img, {W - right + 18, y - 4}, 4, blue, cv::FILLED, cv::LINE_AA);
  cv::putText(img, "+-z std (Gaussian)", {W - right + 28, y}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  for (const auto& [name, value] : marks) {
    y += 22;
    cv::drawMarker(img, P(0.9, value), red, cv::MARKER_TILTED_CROSS, 9, 2, cv::LINE_AA);
    cv::drawMarker(img, {W - right + 18, y - 4}, red, cv::MARKER_TILTED_CROSS, 7, 1, cv::LINE_AA);
    cv::putText(img, fmt::format("{} {:.1f} %", name, 100 * value), {W - right + 28, y}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1,
                cv::LINE_AA);
  }
  cv::putText(img, fmt::format("{} px", acc.pixels), {W - right + 28, y + 30}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  cv::putText(img, fmt::format("|err|/std med {:.2f}", acc.median_normalised_error), {W - right + 28, y + 50},
              cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  cv::putText(img, "(0.67 if calibrated)", {W - right + 28, y + 68}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  if (confident && confident->pixels > 0) {
    y += 110;
    cv::circle(img, {W - right + 18, y - 4}, 4, orange, cv::FILLED, cv::LINE_AA);
    cv::putText(img, "confident pixels", {W - right + 28, y}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
    cv::putText(img, fmt::format("{} px, 90 %: {:.1f} %", confident->pixels, 100 * confident->inside_depth_interval),
                {W - right + 28, y + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
    cv::putText(img, fmt::format("|err|/std med {:.2f}", confident->median_normalised_error), {W - right + 28, y + 36},
                cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  }
  return img;
}

nlohmann::ordered_json UncertaintyCalibration::ToJson() const {
  nlohmann::ordered_json j;
  j["georegistered"] = georegistered;
  j["pooled"] = pooled.ToJson();
  j["confident"] = confident.ToJson();
  j["confident"].erase("note");
  j["confident"]["le90_at_most_m"] = confident_le90_m;
  j["per_map"] = nlohmann::ordered_json::array();
  for (const auto& [frame, acc] : per_map) {
    nlohmann::ordered_json e = {{"frame_id", frame}};
    e.update(acc.ToJson());
    e.erase("note");
    j["per_map"].push_back(e);
  }
  return j;
}

UncertaintyCalibration EvaluateUncertainty(const std::filesystem::path& depth_dir, const std::filesystem::path& truth_mesh,
                                           const std::optional<Sim3d>& reference_from_model, int stride,
                                           double confident_le90_m) {
  std::vector<std::filesystem::path> files;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(depth_dir, ec))
    if (e.path().extension() == ".json" && e.path().stem().string().rfind("frame_", 0) == 0) files.push_back(e.path());
  if (ec) throw FileError(depth_dir.string(), "cannot list the folder: " + ec.message());
  if (files.empty()) throw FileError(depth_dir.string(), "no depth maps here (frame_N.json beside frame_N.tif, from wami reconstruct)");
  std::sort(files.begin(), files.end());
  std::vector<StoredDepthMap> stored;
  for (const auto& f : files) stored.push_back(ReadDepthMap(f));
  const Eigen::Vector3d origin = stored[0].world_origin;
  for (std::size_t i = 1; i < stored.size(); ++i)
    if ((stored[i].world_origin - origin).norm() > 1e-6)
      throw FileError(files[i].string(), "its world origin differs from the folder's other depth maps");
  const TruthSurface truth = ReadTruthSurface(truth_mesh, origin);
  CommonCrs(stored[0].crs_wkt, files[0].string(), truth.mesh.crs_wkt, truth_mesh.string(), "evaluate");
  std::vector<Eigen::Vector3f> v(truth.mesh.vertices.size());
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = truth.mesh.vertices[i].cast<float>();
  const RayScene scene(v, truth.mesh.faces);
  UncertaintyCalibration u;
  u.georegistered = reference_from_model.has_value();
  // The similarity in the world frame (CRS minus origin): x -> S(x + o) - o.
  std::optional<Sim3d> world;
  if (reference_from_model)
    world = Sim3d(reference_from_model->scale, reference_from_model->rotation, *reference_from_model * origin - origin);
  // Each pixel is checked once; per map, pooled and confident are summaries of the same checks.
  std::vector<std::vector<PixelCheck>> checks;
  for (const StoredDepthMap& s : stored) checks.push_back(CheckPixels(world ? MoveDepthMap(s.map, *world) : s.map, scene, stride));
  std::vector<const std::vector<PixelCheck>*> all;
  const double any = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < checks.size(); ++i) {
    all.push_back(&checks[i]);
    u.per_map.emplace_back(stored[i].map.frame_id, SummarisePixels({&checks[i]}, any));
  }
  u.pooled = SummarisePixels(all, any);
  u.confident = SummarisePixels(all, confident_le90_m);
  u.confident_le90_m = confident_le90_m;
  return u;
}

DepthMap MoveDepthMap(const DepthMap& m, const Sim3d& new_from_old) {
  DepthMap out = m;
  // world_from_cam' = new_from_old * world_from_cam with the scale taken out of the pose into the depths.
  const Rigid3d world_from_cam = m.cam_from_world.Inverse();
  const Rigid3d moved(new_from_old.rotation * world_from_cam.rotation, new_from_old * world_from_cam.translation);
  out.cam_from_world = moved.Inverse();
  const float s = float(new_from_old.scale);
  for (auto* f : {&out.depth, &out.depth_mean, &out.depth_std, &out.depth_lo, &out.depth_hi, &out.le90, &out.ce90})
    for (float& x : *f) x *= s;
  return out;
}

}  // namespace wami

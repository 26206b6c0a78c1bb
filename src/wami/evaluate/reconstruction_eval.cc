#include "wami/evaluate/reconstruction_eval.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "wami/core/error.h"
#include "wami/core/random.h"
#include "wami/io/ply.h"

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
  return j;
}

namespace {
std::vector<Eigen::Vector3f> ToFloat(const std::vector<Eigen::Vector3d>& v) {
  std::vector<Eigen::Vector3f> f(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) f[i] = v[i].cast<float>();
  return f;
}
// 0: outside the reconstruction, 1: a cell with points of its own, 2: a hole-filled cell.
int Coverage(const HeightGrid& g, double x, double y) {
  const int c = int(std::floor((x - g.x0) / g.spacing)), r = int(std::floor((g.y0 - y) / g.spacing));
  if (c < 0 || r < 0 || c >= g.cols || r >= g.rows || std::isnan(g.at(c, r))) return 0;
  return g.count[std::size_t(r) * g.cols + c] > 0 ? 1 : 2;
}
bool Covered(const HeightGrid& g, double x, double y) { return Coverage(g, x, y) != 0; }
}  // namespace

MeshAccuracy EvaluateMesh(const TriangleMesh& recon, const HeightGrid& footprint, const TruthSurface& truth,
                          double spacing) {
  MeshAccuracy acc;
  const RayScene truth_scene(ToFloat(truth.mesh.vertices), truth.mesh.faces);
  const RayScene recon_scene(ToFloat(recon.vertices), recon.faces);
  // LIDAR-like posts over the footprint, jittered by half a spacing.
  const double x_lo = footprint.x0, x_hi = footprint.x0 + footprint.cols * footprint.spacing;
  const double y_hi = footprint.y0, y_lo = footprint.y0 - footprint.rows * footprint.spacing;
  const int nx = int((x_hi - x_lo) / spacing), ny = int((y_hi - y_lo) / spacing);
  std::vector<float> dist(std::size_t(std::max(0, nx)) * std::max(0, ny), -1.0f);
  std::vector<std::uint8_t> cls(dist.size(), 0), filled(dist.size(), 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, std::max(0, ny)), [&](const tbb::blocked_range<int>& rows) {
    for (int j = rows.begin(); j < rows.end(); ++j)
      for (int i = 0; i < nx; ++i) {
        Rng rng(Hash(0x11da7, std::uint64_t(j), std::uint64_t(i)));
        const double x = x_lo + (i + 0.5 + 0.5 * (rng.Uniform() - 0.5)) * spacing;
        const double y = y_lo + (j + 0.5 + 0.5 * (rng.Uniform() - 0.5)) * spacing;
        const int coverage = Coverage(footprint, x, y);
        if (coverage == 0) continue;
        const RayHit hit = truth_scene.Intersect(Eigen::Vector3f(float(x), float(y), 5000.0f), Eigen::Vector3f(0, 0, -1));
        if (!hit.valid()) continue;
        const Eigen::Vector3f p(float(x), float(y), 5000.0f - hit.t);
        const RayHit near = recon_scene.Closest(p, 100.0f);
        const std::size_t k = std::size_t(j) * nx + i;
        dist[k] = near.valid() ? near.t : 100.0f;
        cls[k] = truth.face_class[hit.triangle];
        filled[k] = coverage == 2;
      }
  });
  std::vector<float> all, measured, hole_filled;
  std::map<int, std::vector<float>> per;
  for (std::size_t k = 0; k < dist.size(); ++k)
    if (dist[k] >= 0) {
      all.push_back(dist[k]);
      per[cls[k]].push_back(dist[k]);
      (filled[k] ? hole_filled : measured).push_back(dist[k]);
    }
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

nlohmann::ordered_json DepthAccuracy::ToJson() const {
  return {{"pixels", pixels}, {"height_error", height_error.ToJson()}, {"inside_depth_interval_90", inside_depth_interval},
          {"inside_le90", inside_le90}, {"inside_ce90", inside_ce90}};
}

DepthAccuracy EvaluateDepthMap(const DepthMap& m, const RayScene& truth, int stride) {
  DepthAccuracy acc;
  const Eigen::Matrix3d k_inv = m.K.inverse();
  const Rigid3d world_from_cam = m.cam_from_world.Inverse();
  const Eigen::Matrix3d rot = world_from_cam.RotationMatrix();
  const Eigen::Vector3f centre = world_from_cam.translation.cast<float>();
  struct Row {
    std::vector<float> err;
    std::size_t in_depth = 0, in_le = 0, in_ce = 0;
  };
  std::vector<Row> rows(m.height);
  tbb::parallel_for(tbb::blocked_range<int>(0, m.height), [&](const tbb::blocked_range<int>& range) {
    for (int v = range.begin(); v < range.end(); ++v) {
      if (v % stride) continue;
      for (int u = 0; u < m.width; u += stride) {
        const std::size_t pix = std::size_t(v) * m.width + u;
        if (!(m.depth[pix] > 0)) continue;
        const Eigen::Vector3d q = k_inv * Eigen::Vector3d(u, v, 1);
        const Eigen::Vector3d dir = rot * q;  // world metres per metre of depth
        const RayHit hit = truth.Intersect(centre, dir.normalized().cast<float>());
        if (!hit.valid()) continue;
        const double true_depth = hit.t / dir.norm();
        const double dd = m.depth[pix] - true_depth;
        Row& r = rows[v];
        r.err.push_back(float(std::abs(dd * dir.z())));
        r.in_depth += true_depth >= m.depth_lo[pix] && true_depth <= m.depth_hi[pix];
        r.in_le += std::abs(dd * dir.z()) <= m.le90[pix];
        r.in_ce += std::abs(dd) * dir.head<2>().norm() <= m.ce90[pix];
      }
    }
  });
  std::vector<float> all;
  std::size_t in_depth = 0, in_le = 0, in_ce = 0;
  for (const Row& r : rows) {
    all.insert(all.end(), r.err.begin(), r.err.end());
    in_depth += r.in_depth, in_le += r.in_le, in_ce += r.in_ce;
  }
  acc.pixels = all.size();
  if (acc.pixels) {
    acc.inside_depth_interval = double(in_depth) / double(acc.pixels);
    acc.inside_le90 = double(in_le) / double(acc.pixels);
    acc.inside_ce90 = double(in_ce) / double(acc.pixels);
  }
  acc.height_error = Summarise(std::move(all));
  return acc;
}

}  // namespace wami

#include "wami/georegister/altitude_grid.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace wami {

GridSpec GridSpec::Covering(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double spacing) {
  GridSpec g;
  g.spacing = spacing;
  g.left = std::floor(lo.x() / spacing) * spacing;
  g.top = std::ceil(hi.y() / spacing) * spacing;
  g.cols = std::max(1, int(std::ceil((hi.x() - g.left) / spacing)));
  g.rows = std::max(1, int(std::ceil((g.top - lo.y()) / spacing)));
  return g;
}

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Points sorted into the buckets of a grid that is `spec` widened by `margin` cells on every side.
struct Buckets {
  int margin = 0, cols = 0, rows = 0;
  std::vector<std::uint32_t> start;  // (cols * rows + 1) offsets into xyz
  std::vector<Eigen::Vector3d> xyz;
};

Buckets Bucket(const std::vector<Eigen::Vector3d>& points, const GridSpec& spec, int margin) {
  Buckets b;
  b.margin = margin;
  b.cols = spec.cols + 2 * margin;
  b.rows = spec.rows + 2 * margin;
  const std::size_t n = std::size_t(b.cols) * b.rows;
  std::vector<std::int64_t> bucket(points.size(), -1);
  std::vector<std::uint32_t> count(n + 1, 0);
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d& p = points[i];
    if (!p.allFinite()) continue;
    const int c = int(std::floor((p.x() - spec.left) / spec.spacing)) + margin;
    const int r = int(std::floor((spec.top - p.y()) / spec.spacing)) + margin;
    if (c < 0 || r < 0 || c >= b.cols || r >= b.rows) continue;
    bucket[i] = std::int64_t(r) * b.cols + c;
    ++count[bucket[i] + 1];
  }
  for (std::size_t k = 1; k <= n; ++k) count[k] += count[k - 1];
  b.start = count;
  b.xyz.resize(count[n]);
  for (std::size_t i = 0; i < points.size(); ++i)
    if (bucket[i] >= 0) b.xyz[count[bucket[i]]++] = points[i];
  return b;
}

}  // namespace

AltitudeGrid BuildAltitudeGrid(const std::vector<Eigen::Vector3d>& points, const GridSpec& spec, double dist_thresh,
                           CellWeight weight, int threads) {
  AltitudeGrid g;
  g.spec = spec;
  g.altitude.assign(spec.size(), kNaN);
  g.altitude_std.assign(spec.size(), kNaN);
  g.mask.assign(spec.size(), 0);
  g.centroid_dx.assign(spec.size(), 0.0f);
  g.centroid_dy.assign(spec.size(), 0.0f);
  const int margin = int(std::ceil(dist_thresh / spec.spacing));
  const Buckets b = Bucket(points, spec, margin);
  const double r2 = dist_thresh * dist_thresh;
  const double sigma = dist_thresh / 2;
  const double inv_2s2 = 1.0 / (2 * sigma * sigma);
  // Gaussian weights from a table over d^2 (the exp per point and cell dominated the time).
  constexpr int kTable = 2048;
  std::vector<double> gauss(kTable + 1);
  for (int k = 0; k <= kTable; ++k) gauss[k] = std::exp(-(r2 * k / kTable) * inv_2s2);
  const double to_table = kTable / r2;
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, spec.rows), [&](const tbb::blocked_range<int>& rows) {
      for (int row = rows.begin(); row < rows.end(); ++row) {
        for (int col = 0; col < spec.cols; ++col) {
          const Eigen::Vector2d c = spec.Centre(col, row);
          double sw = 0, swz = 0, swzz = 0, swx = 0, swy = 0, z0 = std::numeric_limits<double>::quiet_NaN();
          // Bucket (col, row) of the widened grid is spec cell (col - margin, row - margin).
          for (int br = row; br <= row + 2 * margin; ++br) {
            const std::size_t base = std::size_t(br) * b.cols;
            const std::uint32_t begin = b.start[base + col], end = b.start[base + col + 2 * margin + 1];
            for (std::uint32_t k = begin; k < end; ++k) {
              const Eigen::Vector3d& p = b.xyz[k];
              const double dx = p.x() - c.x(), dy = p.y() - c.y();
              const double d2 = dx * dx + dy * dy;
              if (d2 >= r2) continue;
              double w = 1;
              if (weight == CellWeight::kGaussian) w = gauss[int(d2 * to_table)];
              else if (weight == CellWeight::kLinear) w = 1 - std::sqrt(d2) / dist_thresh;
              if (std::isnan(z0)) z0 = p.z();  // sums about a local height keep the variance exact
              const double z = p.z() - z0;
              sw += w;
              swx += w * dx;
              swy += w * dy;
              swz += w * z;
              swzz += w * z * z;
            }
          }
          if (!(sw > 0)) continue;
          const std::size_t i = g.Index(col, row);
          const double mean = swz / sw;
          g.altitude[i] = float(z0 + mean);
          g.altitude_std[i] = float(std::sqrt(std::max(0.0, swzz / sw - mean * mean)));
          g.mask[i] = 1;
          g.centroid_dx[i] = float(swx / sw);
          g.centroid_dy[i] = float(swy / sw);
        }
      }
    });
  });
  g.valid = std::size_t(std::count(g.mask.begin(), g.mask.end(), 1));
  return g;
}

std::vector<Eigen::Vector3d> TopSurface(const std::vector<Eigen::Vector3d>& points, double cell, double depth) {
  if (points.empty()) return {};
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const Eigen::Vector3d& p : points)
    if (p.allFinite()) lo = lo.cwiseMin(p.head<2>()), hi = hi.cwiseMax(p.head<2>());
  if (!(hi.x() >= lo.x())) return {};
  const GridSpec spec = GridSpec::Covering(lo, hi, cell);
  std::vector<float> top(spec.size(), -std::numeric_limits<float>::infinity());
  std::vector<std::uint32_t> bucket(points.size());
  const double inv = 1 / cell;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d& p = points[i];
    if (!p.allFinite()) {
      bucket[i] = std::uint32_t(-1);
      continue;
    }
    const int c = std::clamp(int((p.x() - spec.left) * inv), 0, spec.cols - 1);
    const int r = std::clamp(int((spec.top - p.y()) * inv), 0, spec.rows - 1);
    bucket[i] = std::uint32_t(std::size_t(r) * spec.cols + c);
    top[bucket[i]] = std::max(top[bucket[i]], float(p.z()));
  }
  std::vector<Eigen::Vector3d> out;
  out.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i)
    if (bucket[i] != std::uint32_t(-1) && points[i].z() >= double(top[bucket[i]]) - depth) out.push_back(points[i]);
  return out;
}

AltitudeGrid Downsample(const AltitudeGrid& fine) {
  AltitudeGrid g;
  g.spec = fine.spec;
  g.spec.spacing *= 2;
  g.spec.cols = (fine.spec.cols + 1) / 2;
  g.spec.rows = (fine.spec.rows + 1) / 2;
  g.altitude.assign(g.spec.size(), kNaN);
  g.altitude_std.assign(g.spec.size(), kNaN);
  g.mask.assign(g.spec.size(), 0);
  g.centroid_dx.assign(g.spec.size(), 0.0f);
  g.centroid_dy.assign(g.spec.size(), 0.0f);
  const double q = fine.spec.spacing / 2;  // a child's centre from its parent's
  for (int row = 0; row < g.spec.rows; ++row)
    for (int col = 0; col < g.spec.cols; ++col) {
      double n = 0, sz = 0, szz = 0, svar = 0, sx = 0, sy = 0;
      for (int dr = 0; dr < 2; ++dr)
        for (int dc = 0; dc < 2; ++dc) {
          const int c = 2 * col + dc, r = 2 * row + dr;
          if (!fine.In(c, r)) continue;
          const std::size_t i = fine.Index(c, r);
          if (!fine.mask[i]) continue;
          const double z = fine.altitude[i], s = fine.altitude_std[i];
          n += 1;
          sz += z;
          szz += z * z;
          svar += s * s;
          sx += fine.centroid_dx[i] + (dc ? q : -q);
          sy += fine.centroid_dy[i] + (dr ? -q : q);
        }
      if (n == 0) continue;
      const std::size_t i = g.Index(col, row);
      const double mean = sz / n;
      g.altitude[i] = float(mean);
      g.altitude_std[i] = float(std::sqrt(std::max(0.0, svar / n + szz / n - mean * mean)));
      g.mask[i] = 1;
      g.centroid_dx[i] = float(sx / n);
      g.centroid_dy[i] = float(sy / n);
    }
  g.valid = std::size_t(std::count(g.mask.begin(), g.mask.end(), 1));
  return g;
}

}  // namespace wami

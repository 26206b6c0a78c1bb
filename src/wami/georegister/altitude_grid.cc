#include "wami/georegister/altitude_grid.h"

#include "wami/core/error.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>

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
constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();

// Points sorted into the buckets of a grid that is `spec` widened by `margin` cells on every side, as
// arrays (four floats per point, so a cell's loop runs four points at a time): east and north of the
// centre of the spec cell the bucket stands for (exact to well under a millimetre however large the
// grid), altitude (a float: 0.5 mm steps at 9 km; the sums run about a height of each cell's own), and
// the bucket's column.
struct Buckets {
  int margin = 0, cols = 0, rows = 0;
  std::vector<std::uint32_t> start;  // (cols * rows + 1) offsets into the arrays
  // Uninitialised storage: the scatter writes every entry once (zero-filling 16 bytes a point first
  // cost a fifth of the time), and the kLanes entries of padding past the last point are zeroed.
  std::unique_ptr<float[]> u, v, z, col;
};

constexpr int kLanes = 4;
typedef float Lanes __attribute__((vector_size(4 * kLanes)));
typedef std::int32_t LaneMask __attribute__((vector_size(4 * kLanes)));

Lanes Load(const std::unique_ptr<float[]>& a, std::size_t i) {
  Lanes l;
  std::memcpy(&l, a.get() + i, sizeof l);
  return l;
}

float Sum(Lanes l) {
  float s = 0;
  for (int k = 0; k < kLanes; ++k) s += l[k];
  return s;
}

Buckets Bucket(const std::vector<Eigen::Vector3d>& points, const GridSpec& spec, int margin) {
  Buckets b;
  b.margin = margin;
  b.cols = spec.cols + 2 * margin;
  b.rows = spec.rows + 2 * margin;
  const std::size_t n = std::size_t(b.cols) * b.rows;
  WAMI_CHECK(n < kNone);
  const double inv = 1 / spec.spacing;
  auto bucket_of = [&](const Eigen::Vector3d& p) {
    if (!p.allFinite()) return kNone;
    const double fc = std::floor((p.x() - spec.left) * inv) + margin;
    const double fr = std::floor((spec.top - p.y()) * inv) + margin;
    if (!(fc >= 0 && fr >= 0 && fc < b.cols && fr < b.rows)) return kNone;
    return std::uint32_t(std::size_t(fr) * b.cols + std::size_t(fc));
  };
  // Counting sort, parallel: counts by atomic increments, offsets, a scatter by atomic cursors, and each
  // bucket's points sorted by value (so a cell's sums depend neither on the thread schedule nor on the
  // input order).
  std::vector<std::uint32_t> count(n + 1, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 1 << 15), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const std::uint32_t k = bucket_of(points[i]);
      if (k != kNone) std::atomic_ref<std::uint32_t>(count[k + 1]).fetch_add(1, std::memory_order_relaxed);
    }
  });
  for (std::size_t k = 1; k <= n; ++k) count[k] += count[k - 1];
  b.start = count;
  const std::size_t total = count[n];
  for (auto* a : {&b.u, &b.v, &b.z, &b.col}) {
    a->reset(new float[total + kLanes]);
    std::fill(a->get() + total, a->get() + total + kLanes, 0.0f);
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 1 << 15), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const std::uint32_t k = bucket_of(points[i]);
      if (k == kNone) continue;
      const int bc = int(k % std::uint32_t(b.cols)), br = int(k / std::uint32_t(b.cols));
      const Eigen::Vector3d& p = points[i];
      const std::uint32_t j = std::atomic_ref<std::uint32_t>(count[k]).fetch_add(1, std::memory_order_relaxed);
      b.u[j] = float(p.x() - (spec.left + (bc - margin + 0.5) * spec.spacing));
      b.v[j] = float(p.y() - (spec.top - (br - margin + 0.5) * spec.spacing));
      b.z[j] = float(p.z());
      b.col[j] = float(bc);
    }
  });
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
    auto less = [&](std::uint32_t x, std::uint32_t y) {
      return b.u[x] < b.u[y] || (b.u[x] == b.u[y] && (b.v[x] < b.v[y] || (b.v[x] == b.v[y] && b.z[x] < b.z[y])));
    };
    // Insertion sort (buckets hold a few points); col is the bucket's, the same for all of them.
    for (std::size_t k = r.begin(); k < r.end(); ++k)
      for (std::uint32_t e = b.start[k] + 1; e < b.start[k + 1]; ++e)
        for (std::uint32_t f = e; f > b.start[k] && less(f, f - 1); --f) {
          std::swap(b.u[f], b.u[f - 1]);
          std::swap(b.v[f], b.v[f - 1]);
          std::swap(b.z[f], b.z[f - 1]);
        }
  });
  return b;
}

// exp(-x) for x in [0, 2] (the Gaussian weight within the threshold) to ~1e-5: (p(x / 4))^4 with p the
// degree-6 Taylor polynomial of exp(-y). Finite for larger x (those lanes are masked).
Lanes ExpNeg(Lanes x) {
  const Lanes y = x * 0.25f;
  Lanes p = Lanes{} + 1.0f / 720;
  p = p * -y + 1.0f / 120;
  p = p * -y + 1.0f / 24;
  p = p * -y + 1.0f / 6;
  p = p * -y + 0.5f;
  p = p * -y + 1.0f;
  p = p * -y + 1.0f;
  p = p * p;
  return p * p;
}

// Each cell from the points of its (2 m + 1)^2 window of buckets: one run of points per window row,
// four points at a time, their weights masked to zero at and beyond the threshold. Sums about the
// height of one of the cell's own points (within its threshold) keep the float variance exact.
void FillCells(const Buckets& b, const GridSpec& spec, double dist_thresh, CellWeight weight, AltitudeGrid* g) {
  const int m = b.margin;
  const float s = float(spec.spacing), r2 = float(dist_thresh * dist_thresh);
  const float k = float(1 / (2 * (dist_thresh / 2) * (dist_thresh / 2))), inv_r = float(1 / dist_thresh);
  Lanes lane_index;
  for (int l = 0; l < kLanes; ++l) lane_index[l] = float(l);
  tbb::parallel_for(tbb::blocked_range<int>(0, spec.rows), [&](const tbb::blocked_range<int>& rows) {
    for (int row = rows.begin(); row < rows.end(); ++row) {
      for (int col = 0; col < spec.cols; ++col) {
        // The reference height: a point within the threshold, searched from the centre row outwards (a
        // point beyond it, as on a roof by a street cell, would leave the variance to cancellation).
        const std::size_t centre = std::size_t(row + m) * b.cols + col + m;
        std::uint32_t z0_at = kNone;
        if (b.start[centre] < b.start[centre + 1]) {
          const std::uint32_t e = b.start[centre];
          if (b.u[e] * b.u[e] + b.v[e] * b.v[e] < r2) z0_at = e;  // the usual case
        }
        for (int d = 0; d <= 2 * m && z0_at == kNone; ++d) {
          const int i = m + (d % 2 ? (d + 1) / 2 : -d / 2);
          const std::size_t base = std::size_t(row + i) * b.cols + col;
          const float oy = float(-(i - m)) * s;
          for (std::uint32_t e = b.start[base], end = b.start[base + 2 * m + 1]; e < end; ++e) {
            const float dx = b.u[e] + (b.col[e] - float(col + m)) * s, dy = b.v[e] + oy;
            if (dx * dx + dy * dy < r2) {
              z0_at = e;
              break;
            }
          }
        }
        if (z0_at == kNone) continue;
        const float z0 = b.z[z0_at], cell_col = float(col + m);
        Lanes sw = {}, swx = {}, swy = {}, swz = {}, swzz = {};
        // Window row i holds spec row row + i - m, whose centres lie (i - m) s south of this cell's.
        for (int i = 0; i <= 2 * m; ++i) {
          const std::size_t base = std::size_t(row + i) * b.cols + col;
          const float oy = float(-(i - m)) * s;
          const std::uint32_t begin = b.start[base], end = b.start[base + 2 * m + 1];
          for (std::uint32_t e = begin; e < end; e += kLanes) {
            const Lanes dx = Load(b.u, e) + (Load(b.col, e) - cell_col) * s, dy = Load(b.v, e) + oy;
            const Lanes d2 = dx * dx + dy * dy, z = Load(b.z, e) - z0;
            const LaneMask in = (d2 < r2) & (lane_index < float(end - e));
            Lanes w = {};
            if (weight == CellWeight::kGaussian) {
              w = ExpNeg(d2 * k);
            } else if (weight == CellWeight::kLinear) {
              for (int l = 0; l < kLanes; ++l) w[l] = 1 - std::sqrt(std::max(0.0f, d2[l])) * inv_r;
            } else {
              w = Lanes{} + 1.0f;
            }
            w = (Lanes)((LaneMask)w & in);
            sw += w;
            swx += w * dx;
            swy += w * dy;
            swz += w * z;
            swzz += w * z * z;
          }
        }
        const double tw = Sum(sw);
        if (!(tw > 0)) continue;
        const std::size_t c = g->Index(col, row);
        const double mean = Sum(swz) / tw;
        g->altitude[c] = float(double(z0) + mean);
        g->altitude_std[c] = float(std::sqrt(std::max(0.0, Sum(swzz) / tw - mean * mean)));
        g->mask[c] = 1;
        g->centroid_dx[c] = float(Sum(swx) / tw);
        g->centroid_dy[c] = float(Sum(swy) / tw);
      }
    }
  });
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
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  arena.execute([&] { FillCells(Bucket(points, spec, margin), spec, dist_thresh, weight, &g); });
  g.valid = std::size_t(std::count(g.mask.begin(), g.mask.end(), 1));
  return g;
}

std::vector<Eigen::Vector3d> TopSurface(const std::vector<Eigen::Vector3d>& input, double cell, double depth, const Eigen::Vector3d& origin,
                                        double scale) {
  if (input.empty()) return {};
  // The points as the output has them (mapping on the fly spares a full-size copy of the input).
  auto point = [&](std::size_t i) -> Eigen::Vector3d { return (input[i] - origin) * scale; };
  const std::size_t count = input.size();
  using Box = std::pair<Eigen::Vector2d, Eigen::Vector2d>;
  const Box empty(Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()),
                  Eigen::Vector2d::Constant(-std::numeric_limits<double>::infinity()));
  const Box box = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, count, 1 << 15), empty,
      [&](const tbb::blocked_range<std::size_t>& r, Box b) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const Eigen::Vector3d p = point(i);
          if (p.allFinite()) b.first = b.first.cwiseMin(p.head<2>()), b.second = b.second.cwiseMax(p.head<2>());
        }
        return b;
      },
      [](const Box& a, const Box& b) { return Box(a.first.cwiseMin(b.first), a.second.cwiseMax(b.second)); });
  const Eigen::Vector2d lo = box.first, hi = box.second;
  if (!(hi.x() >= lo.x())) return {};
  const GridSpec spec = GridSpec::Covering(lo, hi, cell);
  std::vector<float> top(spec.size(), -std::numeric_limits<float>::infinity());
  const double inv = 1 / cell;
  auto bucket_of = [&](const Eigen::Vector3d& p) {
    const int c = std::clamp(int((p.x() - spec.left) * inv), 0, spec.cols - 1);
    const int r = std::clamp(int((spec.top - p.y()) * inv), 0, spec.rows - 1);
    return std::size_t(r) * spec.cols + c;
  };
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, 1 << 15), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const Eigen::Vector3d p = point(i);
      if (!p.allFinite()) continue;
      std::atomic_ref<float> t(top[bucket_of(p)]);
      const float z = float(p.z());
      float seen = t.load(std::memory_order_relaxed);
      while (z > seen && !t.compare_exchange_weak(seen, z, std::memory_order_relaxed)) {
      }
    }
  });
  // Kept points in input order: fixed chunks counted, then written in parallel at their offsets.
  auto kept = [&](const Eigen::Vector3d& p) { return p.allFinite() && p.z() >= double(top[bucket_of(p)]) - depth; };
  const std::size_t chunk = 1 << 16, chunks = (count + chunk - 1) / chunk;
  std::vector<std::size_t> offset(chunks + 1, 0);
  tbb::parallel_for(std::size_t(0), chunks, [&](std::size_t k) {
    const std::size_t end = std::min(count, (k + 1) * chunk);
    for (std::size_t i = k * chunk; i < end; ++i) offset[k + 1] += kept(point(i));
  });
  for (std::size_t k = 0; k < chunks; ++k) offset[k + 1] += offset[k];
  std::vector<Eigen::Vector3d> out(offset[chunks]);
  tbb::parallel_for(std::size_t(0), chunks, [&](std::size_t k) {
    const std::size_t end = std::min(count, (k + 1) * chunk);
    std::size_t j = offset[k];
    for (std::size_t i = k * chunk; i < end; ++i) {
      const Eigen::Vector3d p = point(i);
      if (kept(p)) out[j++] = p;
    }
  });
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
  tbb::parallel_for(0, g.spec.rows, [&](int row) {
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
  });
  g.valid = std::size_t(std::count(g.mask.begin(), g.mask.end(), 1));
  return g;
}

}  // namespace wami

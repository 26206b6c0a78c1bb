#include "wami/texture/ground_skirt.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

#include "wami/core/error.h"

namespace wami {
namespace {

// A north-up grid of square cells; cell (i, j) spans x0 + i * cell .. + cell, y0 + j * cell .. + cell.
struct Grid {
  double x0 = 0, y0 = 0, cell = 1;
  int nx = 0, ny = 0;
  int I(double x) const { return int(std::floor((x - x0) / cell)); }
  int J(double y) const { return int(std::floor((y - y0) / cell)); }
  bool Inside(int i, int j) const { return i >= 0 && j >= 0 && i < nx && j < ny; }
  std::size_t At(int i, int j) const { return std::size_t(j) * std::size_t(nx) + std::size_t(i); }
  double Cx(int i) const { return x0 + (i + 0.5) * cell; }
  double Cy(int j) const { return y0 + (j + 0.5) * cell; }
};

// Twice the signed area of (a, b, p): > 0 when p is left of a -> b.
double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p) {
  return (b.x() - a.x()) * (p.y() - a.y()) - (b.y() - a.y()) * (p.x() - a.x());
}

// Marks (adds 1 to) every cell whose centre lies inside the convex polygon.
template <class Mark>
void RasteriseConvex(const Grid& g, const std::vector<Eigen::Vector2d>& poly, Mark&& mark) {
  if (poly.size() < 3) return;
  double area = 0;
  for (std::size_t k = 0; k < poly.size(); ++k) area += Cross(Eigen::Vector2d::Zero(), poly[k], poly[(k + 1) % poly.size()]);
  const double sign = area >= 0 ? 1 : -1;
  Eigen::Vector2d lo = poly[0], hi = poly[0];
  for (const auto& p : poly) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const int i0 = std::max(0, g.I(lo.x())), i1 = std::min(g.nx - 1, g.I(hi.x()));
  const int j0 = std::max(0, g.J(lo.y())), j1 = std::min(g.ny - 1, g.J(hi.y()));
  for (int j = j0; j <= j1; ++j)
    for (int i = i0; i <= i1; ++i) {
      const Eigen::Vector2d c(g.Cx(i), g.Cy(j));
      bool inside = true;
      for (std::size_t k = 0; k < poly.size() && inside; ++k) inside = sign * Cross(poly[k], poly[(k + 1) % poly.size()], c) >= 0;
      if (inside) mark(i, j);
    }
}

// The 10 % quantile of heights (not empty; reorders them): the ground under most roofs and trees.
float LowHeight(std::vector<float>& z) {
  std::nth_element(z.begin(), z.begin() + z.size() / 10, z.end());
  return z[z.size() / 10];
}

}  // namespace

GroundSkirt BuildGroundSkirt(const std::vector<Eigen::Vector3f>& vertices,
                             const std::vector<std::array<std::uint32_t, 3>>& faces, const std::vector<SkirtView>& views,
                             const GroundSkirtOptions& o) {
  WAMI_CHECK(o.cell_m > 0 && o.ground_cell_m > 0 && o.min_views >= 1 && o.ground_window >= 0 && o.holes_max_m2 >= 0 &&
             o.ground_quantile >= 0 && o.ground_quantile <= 1 && o.ground_tolerance_m >= 0);
  GroundSkirt skirt;
  if (vertices.empty() || views.empty()) return skirt;
  // The footprints on a plane at the mesh's low heights (where most of the ground is).
  std::vector<float> zs;
  for (std::size_t k = 0; k < vertices.size(); k += 1 + vertices.size() / 50000) zs.push_back(vertices[k].z());
  const double z_low = LowHeight(zs);
  std::vector<std::vector<Eigen::Vector2d>> footprints;
  Eigen::Vector2d lo(std::numeric_limits<double>::max(), std::numeric_limits<double>::max()), hi = -lo;
  for (const SkirtView& v : views) {
    std::vector<Eigen::Vector2d> poly;
    for (const Eigen::Vector3f& d : v.border_rays) {
      const double dz = d.z(), height = v.centre.z() - z_low;
      // A ray at or above the horizon (or a camera below the ground) has no footprint.
      if (!(dz < -1e-3 * d.norm()) || height <= 0) {
        poly.clear();
        break;
      }
      const double t = std::min(-height / dz, 20000.0 / d.norm());  // at most 20 km out
      const Eigen::Vector2d p = v.centre.cast<double>().head<2>() + t * d.cast<double>().head<2>();
      if (!p.allFinite()) {
        poly.clear();
        break;
      }
      poly.push_back(p);
    }
    if (poly.size() < 3) continue;
    for (const auto& p : poly) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
    footprints.push_back(std::move(poly));
  }
  if (footprints.empty()) return skirt;
  Grid g;
  g.cell = o.cell_m;
  // Bounded memory: coarser cells where the footprints span more than 4000 of them a side.
  g.cell = std::max(g.cell, std::max(hi.x() - lo.x(), hi.y() - lo.y()) / 4000);
  if (g.cell > o.cell_m) spdlog::warn("texture: ground skirt cells of {:.1f} m instead of {:.1f} m (footprints {:.0f} x {:.0f} m)", g.cell, o.cell_m, hi.x() - lo.x(), hi.y() - lo.y());
  g.x0 = lo.x(), g.y0 = lo.y();
  g.nx = int(std::ceil((hi.x() - lo.x()) / g.cell)) + 1, g.ny = int(std::ceil((hi.y() - lo.y()) / g.cell)) + 1;
  const std::size_t cells = std::size_t(g.nx) * std::size_t(g.ny);
  std::vector<std::uint16_t> seen(cells, 0);
  for (const auto& poly : footprints)
    RasteriseConvex(g, poly, [&](int i, int j) {
      std::uint16_t& s = seen[g.At(i, j)];
      if (s < 65535) ++s;
    });

  // The mesh's cover: every cell holding a vertex or whose centre a triangle's plan holds.
  std::vector<std::uint8_t> covered(cells, 0);
  for (const Eigen::Vector3f& p : vertices) {
    const int i = g.I(p.x()), j = g.J(p.y());
    if (g.Inside(i, j)) covered[g.At(i, j)] = 1;
  }
  for (const auto& f : faces) {
    std::vector<Eigen::Vector2d> tri;
    for (int k = 0; k < 3; ++k) tri.push_back(vertices[f[k]].cast<double>().head<2>());
    if (std::abs(Cross(tri[0], tri[1], tri[2])) < 1e-9) continue;  // a wall: its vertices mark it
    RasteriseConvex(g, tri, [&](int i, int j) { covered[g.At(i, j)] = 1; });
  }
  // The skirt goes where the cover is not, reached from the grid's border: around the mesh; into its holes
  // only up to holes_max_m2 (a large hole inside a reconstruction is more often a roof it could not match
  // than ground).
  std::vector<std::uint8_t> exterior(cells, 0);
  {
    // `grow` adds to `component` the uncovered cells connected (4-neighbours) to it, each cell reached once.
    std::vector<std::uint8_t> reached(cells, 0);
    std::vector<std::pair<int, int>> component;
    const auto visit = [&](int i, int j) {
      if (!g.Inside(i, j) || reached[g.At(i, j)] || covered[g.At(i, j)]) return;
      reached[g.At(i, j)] = 1;
      component.push_back({i, j});
    };
    const auto grow = [&] {
      for (std::size_t n = 0; n < component.size(); ++n) {
        const auto [i, j] = component[n];
        visit(i + 1, j), visit(i - 1, j), visit(i, j + 1), visit(i, j - 1);
      }
    };
    const auto take = [&] {
      for (const auto& [i, j] : component) exterior[g.At(i, j)] = 1;
    };
    for (int i = 0; i < g.nx; ++i) visit(i, 0), visit(i, g.ny - 1);
    for (int j = 0; j < g.ny; ++j) visit(0, j), visit(g.nx - 1, j);
    grow();
    take();
    // Holes inside the cover up to holes_max_m2 too (ground that walls and trees hid from the reconstruction's
    // reference frames, where the frames see a walker or a car).
    if (o.holes_max_m2 > 0)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          component.clear();
          visit(i, j);
          if (component.empty()) continue;
          grow();
          if (double(component.size()) * g.cell * g.cell <= o.holes_max_m2) take();
        }
    // And on the ring of covered cells around those, under the mesh's edge, so that no gap opens between them.
    std::vector<std::uint8_t> grown = exterior;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i)
        for (int dj = -1; dj <= 1; ++dj)
          for (int di = -1; di <= 1; ++di)
            if (g.Inside(i + di, j + dj) && exterior[g.At(i + di, j + dj)]) grown[g.At(i, j)] = 1;
    exterior.swap(grown);
  }

  // Bare ground: a low quantile of the mesh's heights per ground cell; then, among the cells nearby (a
  // roof's cells see the street beside it), the median of those lows near their lower quantile (not the
  // lowest: a reconstruction's pits and noisy edges put single cells metres under the ground, which the
  // lowest took, 1.6-1.9 m under the true ground at the median on the demo); empty cells filled from
  // their neighbours outwards.
  Grid gg;
  gg.cell = std::max(o.ground_cell_m, g.cell);
  gg.x0 = g.x0, gg.y0 = g.y0;
  gg.nx = int(std::ceil(g.nx * g.cell / gg.cell)) + 1, gg.ny = int(std::ceil(g.ny * g.cell / gg.cell)) + 1;
  std::vector<std::vector<float>> heights(std::size_t(gg.nx) * std::size_t(gg.ny));
  for (const Eigen::Vector3f& p : vertices) {
    const int i = gg.I(p.x()), j = gg.J(p.y());
    if (gg.Inside(i, j)) heights[gg.At(i, j)].push_back(p.z());
  }
  constexpr float kEmpty = std::numeric_limits<float>::quiet_NaN();
  std::vector<float> low(heights.size(), kEmpty);
  for (std::size_t k = 0; k < heights.size(); ++k) {
    auto& h = heights[k];
    if (h.empty()) continue;
    low[k] = LowHeight(h);
  }
  std::vector<float> ground(low.size(), kEmpty);
  std::vector<float> near;
  for (int j = 0; j < gg.ny; ++j)
    for (int i = 0; i < gg.nx; ++i) {
      near.clear();
      for (int dj = -o.ground_window; dj <= o.ground_window; ++dj)
        for (int di = -o.ground_window; di <= o.ground_window; ++di)
          if (gg.Inside(i + di, j + dj)) {
            const float z = low[gg.At(i + di, j + dj)];
            if (z == z) near.push_back(z);
          }
      if (near.empty()) continue;
      std::sort(near.begin(), near.end());
      const float level = near[std::size_t(std::lround(o.ground_quantile * double(near.size() - 1)))];
      const auto first = std::lower_bound(near.begin(), near.end(), level - float(o.ground_tolerance_m));
      const auto last = std::upper_bound(near.begin(), near.end(), level + float(o.ground_tolerance_m));
      const std::ptrdiff_t count = last - first, mid = count / 2;  // >= 1: `level` itself
      ground[gg.At(i, j)] = count % 2 ? first[mid] : 0.5f * (first[mid - 1] + first[mid]);
    }
  bool any = std::any_of(ground.begin(), ground.end(), [](float z) { return z == z; });
  if (!any) std::fill(ground.begin(), ground.end(), float(z_low));
  for (bool changed = true; changed;) {
    changed = false;
    std::vector<float> next = ground;
    for (int j = 0; j < gg.ny; ++j)
      for (int i = 0; i < gg.nx; ++i) {
        if (ground[gg.At(i, j)] == ground[gg.At(i, j)]) continue;
        double sum = 0;
        int n = 0;
        for (int dj = -1; dj <= 1; ++dj)
          for (int di = -1; di <= 1; ++di)
            if (gg.Inside(i + di, j + dj) && ground[gg.At(i + di, j + dj)] == ground[gg.At(i + di, j + dj)])
              sum += ground[gg.At(i + di, j + dj)], ++n;
        if (n > 0) next[gg.At(i, j)] = float(sum / n), changed = true;
      }
    ground.swap(next);
  }
  const auto ground_at = [&](double x, double y) {  // bilinear between the ground cells' centres
    const double fx = std::clamp((x - gg.x0) / gg.cell - 0.5, 0.0, gg.nx - 1.0), fy = std::clamp((y - gg.y0) / gg.cell - 0.5, 0.0, gg.ny - 1.0);
    const int i = std::min(int(fx), gg.nx - 2 < 0 ? 0 : gg.nx - 2), j = std::min(int(fy), gg.ny - 2 < 0 ? 0 : gg.ny - 2);
    const int i1 = std::min(i + 1, gg.nx - 1), j1 = std::min(j + 1, gg.ny - 1);
    const double ax = fx - i, ay = fy - j;
    const double top = (1 - ax) * ground[gg.At(i, j)] + ax * ground[gg.At(i1, j)];
    const double bottom = (1 - ax) * ground[gg.At(i, j1)] + ax * ground[gg.At(i1, j1)];
    return (1 - ay) * top + ay * bottom;
  };

  // The skirt's cells, two triangles each, their corners shared.
  std::unordered_map<std::uint64_t, std::uint32_t> corner_vertex;
  const auto corner = [&](int i, int j) {
    const std::uint64_t key = std::uint64_t(j) * std::uint64_t(g.nx + 1) + std::uint64_t(i);
    auto [it, fresh] = corner_vertex.try_emplace(key, std::uint32_t(skirt.vertices.size()));
    if (fresh) {
      const double x = g.x0 + i * g.cell, y = g.y0 + j * g.cell;
      skirt.vertices.emplace_back(float(x), float(y), float(ground_at(x, y) - o.below_m));
    }
    return it->second;
  };
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const std::size_t k = g.At(i, j);
      if (seen[k] < o.min_views || !exterior[k]) continue;
      const std::uint32_t a = corner(i, j), b = corner(i + 1, j), c = corner(i + 1, j + 1), d = corner(i, j + 1);
      skirt.faces.push_back({a, b, c});
      skirt.faces.push_back({a, c, d});
      skirt.area_m2 += g.cell * g.cell;
    }
  return skirt;
}

}  // namespace wami

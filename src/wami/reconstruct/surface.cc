#include "wami/reconstruct/surface.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <tbb/parallel_for.h>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/attitude.h"
#include "wami/sensor/geodesy.h"

namespace wami {

void SurfaceOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("reconstruct: surface." + what); };
  if (!(spacing_m > 0)) fail(fmt::format("spacing_m must be > 0, got {}", spacing_m));
  if (min_points < 1) fail("min_points must be >= 1");
  if (fill_cells < 0) fail("fill_cells must be >= 0");
  if (!(fill_step_m > 0)) fail("fill_step_m must be > 0");
  if (!(cluster_gap_m > 0)) fail("cluster_gap_m must be > 0");
  if (!(upper_cluster_share >= 0 && upper_cluster_share <= 1)) fail("upper_cluster_share must be in [0, 1]");
  if (!(upper_quantile >= 0 && upper_quantile <= 1)) fail("upper_quantile must be in [0, 1]");
}

namespace {
// A cell's height holds for any point of the cell, and its surface may lie off by its points' horizontal
// error: near a step (a wall, a crown's edge, where patch matching fattens the upper side) that is a
// vertical error of up to the step. So the cell's LE90 takes in the largest height difference to the
// cells that a point of the cell, moved by the cell's CE90, can reach: centres within CE90 plus half a
// diagonal plus half a spacing (root sum of squares with the points' own LE90).
void AddEdgeUncertainty(const std::vector<float>& cell_ce90, HeightGrid* grid) {
  HeightGrid& g = *grid;
  std::vector<float> l = g.le90;
  tbb::parallel_for(0, g.rows, [&](int r) {
    for (int c = 0; c < g.cols; ++c) {
      const std::size_t cell = std::size_t(r) * g.cols + c;
      // Hole-filled cells keep theirs: it already grows away from the measured edge, and their height is
      // taken from the step's lower side on purpose (the step beside them is not their error).
      if (std::isnan(g.height[cell]) || std::isnan(g.le90[cell]) || g.count[cell] == 0) continue;
      const double reach_m = (std::isnan(cell_ce90[cell]) ? 0.0 : cell_ce90[cell]) + 0.5 * (std::sqrt(2.0) + 1) * g.spacing;
      const double reach = reach_m / g.spacing;  // cells
      const int k = int(reach);
      float step = 0;
      for (int dr = -k; dr <= k; ++dr) {
        const int rr = r + dr;
        if (rr < 0 || rr >= g.rows) continue;
        const int dc_max = int(std::sqrt(std::max(0.0, reach * reach - dr * dr)));
        for (int cc = std::max(0, c - dc_max); cc <= std::min(g.cols - 1, c + dc_max); ++cc) {
          const float hn = g.height[std::size_t(rr) * g.cols + cc];
          if (!std::isnan(hn)) step = std::max(step, std::abs(hn - g.height[cell]));
        }
      }
      l[cell] = std::hypot(g.le90[cell], step);
    }
  });
  g.le90.swap(l);
}
}  // namespace

HeightGrid GridCloud(const SurfaceOptions& o, const PointCloud& cloud) {
  o.Check();
  HeightGrid g;
  g.spacing = o.spacing_m;
  if (cloud.empty()) return g;
  const Eigen::AlignedBox3d box = cloud.Bounds();
  const double s = o.spacing_m;
  g.x0 = std::floor(box.min().x() / s) * s;
  g.y0 = (std::floor(box.max().y() / s) + 1) * s;
  const double cols = std::floor((box.max().x() - g.x0) / s) + 1, rows = std::floor((g.y0 - box.min().y()) / s) + 1;
  if (cols * rows > 4e8)
    throw InvalidOption(fmt::format("reconstruct: a {:.0f} x {:.0f} grid at surface.spacing_m {} is too large", cols, rows, s));
  g.cols = int(cols);
  g.rows = int(rows);
  const std::size_t cells = std::size_t(g.cols) * g.rows;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  g.height.assign(cells, nan);
  g.le90.assign(cells, nan);
  g.count.assign(cells, 0);

  const ScalarField* le90 = cloud.FindScalar("le90");
  const ScalarField* ce90 = cloud.FindScalar("ce90");
  std::vector<float> cell_ce90(ce90 ? cells : 0, nan);  // horizontal 90 % error of the cell's points, m
  // Counting sort of the points by cell.
  std::vector<std::uint32_t> cell_of(cloud.size());
  std::vector<std::uint32_t> start(cells + 1, 0);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const int c = std::clamp(int((cloud.xyz[i].x() - g.x0) / s), 0, g.cols - 1);
    const int r = std::clamp(int((g.y0 - cloud.xyz[i].y()) / s), 0, g.rows - 1);
    cell_of[i] = std::uint32_t(std::size_t(r) * g.cols + c);
    ++start[cell_of[i] + 1];
  }
  std::partial_sum(start.begin(), start.end(), start.begin());
  std::vector<std::uint32_t> order(cloud.size());
  {
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < cloud.size(); ++i) order[fill[cell_of[i]]++] = std::uint32_t(i);
  }
  std::vector<std::pair<float, float>> zw;  // height, weight
  std::vector<std::pair<float, float>> ew;  // le90, weight
  std::vector<std::pair<float, float>> hw;  // ce90, weight
  for (std::size_t cell = 0; cell < cells; ++cell) {
    const std::uint32_t b = start[cell], e = start[cell + 1];
    if (e - b < std::uint32_t(o.min_points)) continue;
    zw.clear();
    ew.clear();
    hw.clear();
    double total = 0;
    for (std::uint32_t k = b; k < e; ++k) {
      const std::uint32_t i = order[k];
      const float err = le90 ? std::max(0.05f, le90->values[i]) : 1.0f;
      const float w = 1.0f / (err * err);
      zw.emplace_back(float(cloud.xyz[i].z()), w);
      ew.emplace_back(err, w);
      if (ce90) hw.emplace_back(ce90->values[i], w);
      total += w;
    }
    // The weighted q-quantile of the sorted entries [first, end) of v, whose weights sum to `weight`.
    auto quantile = [](const std::vector<std::pair<float, float>>& v, std::size_t first, std::size_t end,
                       double weight, double q) {
      double acc = 0;
      for (std::size_t k = first; k < end; ++k)
        if ((acc += v[k].second) >= q * weight) return v[k].first;
      return v[end - 1].first;
    };
    std::sort(zw.begin(), zw.end());
    std::sort(ew.begin(), ew.end());
    std::sort(hw.begin(), hw.end());
    // Points split by a vertical gap: two surfaces in one cell (a crown over ground seen past its edge, a
    // roof edge fattened over the ground). The cell takes one of them, never a height in the gap: the
    // upper (what a LIDAR sees from above) when it holds `upper_cluster_share` of the weight.
    std::size_t split = 0;
    float widest = float(o.cluster_gap_m);
    for (std::size_t k = 1; k < zw.size(); ++k)
      if (zw[k].first - zw[k - 1].first > widest) widest = zw[k].first - zw[k - 1].first, split = k;
    std::size_t first = 0, end = zw.size();
    double part = total;
    if (split > 0) {
      double upper = 0;
      for (std::size_t k = split; k < zw.size(); ++k) upper += zw[k].second;
      if (upper >= o.upper_cluster_share * total) first = split, part = upper;
      else end = split, part = total - upper;
    }
    g.height[cell] = quantile(zw, first, end, part, o.upper_quantile);
    g.le90[cell] = le90 ? quantile(ew, 0, ew.size(), total, 0.5) : nan;
    if (ce90) cell_ce90[cell] = quantile(hw, 0, hw.size(), total, 0.5);
    g.count[cell] = std::uint16_t(std::min<std::uint32_t>(e - b, 65535));
  }

  // Fill holes from their edges: a cell with at least 3 known neighbours takes their mean. Holes beside a
  // step are mostly ground that walls hide from the views, so a hole takes the lower side: only neighbours
  // within `fill_step_m` of the lowest measured cell on the same hole's edge within `fill_cells` count, and
  // a cell whose neighbours are all on the upper side waits for the lower side's front (or stays a hole).
  // "The same hole" (4-connected) keeps a hole inside a roof from looking at the ground beyond the roof.
  const int reach = o.fill_cells;
  std::vector<float> lowest(cells, std::numeric_limits<float>::infinity());
  if (reach > 0) {
    std::vector<int> hole(cells, -1), edge_of(cells, -1);
    int holes = 0;
    std::vector<std::size_t> queue;
    const int dr4[4] = {-1, 1, 0, 0}, dc4[4] = {0, 0, -1, 1};
    for (std::size_t start = 0; start < cells; ++start) {
      if (!std::isnan(g.height[start]) || hole[start] >= 0) continue;
      hole[start] = holes;
      queue.assign(1, start);
      while (!queue.empty()) {
        const std::size_t cell = queue.back();
        queue.pop_back();
        const int r = int(cell / g.cols), c = int(cell % g.cols);
        for (int k = 0; k < 4; ++k) {
          const int rr = r + dr4[k], cc = c + dc4[k];
          if (rr < 0 || cc < 0 || rr >= g.rows || cc >= g.cols) continue;
          const std::size_t n = std::size_t(rr) * g.cols + cc;
          if (!std::isnan(g.height[n])) {
            edge_of[n] = holes;  // a measured cell on this hole's edge (the last hole, where it borders several)
          } else if (hole[n] < 0) {
            hole[n] = holes;
            queue.push_back(n);
          }
        }
      }
      ++holes;
    }
    for (int r = 0; r < g.rows; ++r)
      for (int c = 0; c < g.cols; ++c) {
        const std::size_t cell = std::size_t(r) * g.cols + c;
        if (hole[cell] < 0) continue;
        float m = std::numeric_limits<float>::infinity();
        for (int rr = std::max(0, r - reach); rr <= std::min(g.rows - 1, r + reach); ++rr)
          for (int cc = std::max(0, c - reach); cc <= std::min(g.cols - 1, c + reach); ++cc) {
            const std::size_t n = std::size_t(rr) * g.cols + cc;
            if (edge_of[n] == hole[cell]) m = std::min(m, g.height[n]);
          }
        lowest[cell] = m;
      }
  }
  for (int pass = 0; pass < o.fill_cells; ++pass) {
    std::vector<float> h = g.height, l = g.le90;
    bool changed = false;
    for (int r = 0; r < g.rows; ++r)
      for (int c = 0; c < g.cols; ++c) {
        const std::size_t cell = std::size_t(r) * g.cols + c;
        if (!std::isnan(g.height[cell])) continue;
        const float ceiling = lowest[cell] + float(o.fill_step_m);
        double sum = 0, worst = 0;
        int known = 0, lower = 0;
        for (int dr = -1; dr <= 1; ++dr)
          for (int dc = -1; dc <= 1; ++dc) {
            const int rr = r + dr, cc = c + dc;
            if ((dr == 0 && dc == 0) || rr < 0 || cc < 0 || rr >= g.rows || cc >= g.cols) continue;
            const std::size_t n = std::size_t(rr) * g.cols + cc;
            if (std::isnan(g.height[n])) continue;
            ++known;
            if (!(g.height[n] <= ceiling)) continue;
            sum += g.height[n];
            if (!std::isnan(g.le90[n])) worst = std::max(worst, double(g.le90[n]));
            ++lower;
          }
        if (known >= 3 && lower > 0) {
          h[cell] = float(sum / lower);
          // An interpolated height is less certain than the heights it comes from: one cell spacing per
          // cell away from the measured edge.
          l[cell] = le90 ? float(worst + g.spacing) : nan;
          changed = true;
        }
      }
    g.height.swap(h);
    g.le90.swap(l);
    if (!changed) break;
  }
  if (le90 && ce90) AddEdgeUncertainty(cell_ce90, &g);
  return g;
}

TriangleMesh MeshFromGrid(const HeightGrid& g) {
  TriangleMesh mesh;
  std::vector<std::uint32_t> index(g.height.size(), UINT32_MAX);
  ScalarField le90{"le90", {}};
  for (int r = 0; r < g.rows; ++r)
    for (int c = 0; c < g.cols; ++c) {
      const std::size_t cell = std::size_t(r) * g.cols + c;
      if (std::isnan(g.height[cell])) continue;
      index[cell] = std::uint32_t(mesh.vertices.size());
      const Eigen::Vector2d xy = g.CellCentre(c, r);
      mesh.vertices.emplace_back(xy.x(), xy.y(), g.height[cell]);
      le90.values.push_back(g.le90[cell]);
    }
  // Rows run south, so (c, r+1) is south of (c, r). Counter-clockwise seen from above (+z).
  for (int r = 0; r + 1 < g.rows; ++r)
    for (int c = 0; c + 1 < g.cols; ++c) {
      const std::uint32_t nw = index[std::size_t(r) * g.cols + c], ne = index[std::size_t(r) * g.cols + c + 1];
      const std::uint32_t sw = index[std::size_t(r + 1) * g.cols + c], se = index[std::size_t(r + 1) * g.cols + c + 1];
      auto z = [&](std::uint32_t i) { return mesh.vertices[i].z(); };
      const int known = (nw != UINT32_MAX) + (ne != UINT32_MAX) + (sw != UINT32_MAX) + (se != UINT32_MAX);
      if (known == 4) {
        if (std::abs(z(nw) - z(se)) <= std::abs(z(ne) - z(sw))) {
          mesh.faces.push_back({sw, se, nw});
          mesh.faces.push_back({se, ne, nw});
        } else {
          mesh.faces.push_back({sw, se, ne});
          mesh.faces.push_back({sw, ne, nw});
        }
      } else if (known == 3) {
        std::vector<std::uint32_t> t;  // counter-clockwise order around the quad: sw, se, ne, nw
        for (std::uint32_t i : {sw, se, ne, nw})
          if (i != UINT32_MAX) t.push_back(i);
        mesh.faces.push_back({t[0], t[1], t[2]});
      }
    }
  if (!le90.values.empty() && !std::isnan(le90.values[0])) mesh.vertex_scalars.push_back(std::move(le90));
  return mesh;
}

namespace {
Raster GridRaster(const HeightGrid& g, const std::vector<float>& values, const Eigen::Vector3d& origin,
                  const std::string& crs_wkt, const std::string& band, double z_offset) {
  Raster r = Raster::Make(g.cols, g.rows, CV_32F, 1, -9999.0);
  for (int row = 0; row < g.rows; ++row)
    for (int col = 0; col < g.cols; ++col) {
      const float v = values[std::size_t(row) * g.cols + col];
      if (!std::isnan(v)) r.bands[0].at<float>(row, col) = float(v + z_offset);
    }
  r.geo_transform = GeoTransform::NorthUp(g.x0 + origin.x(), g.y0 + origin.y(), g.spacing);
  r.crs_wkt = crs_wkt;
  r.nodata = {-9999.0};
  r.band_names = {band};
  return r;
}
}  // namespace

Raster DemRaster(const HeightGrid& g, const Eigen::Vector3d& origin, const std::string& crs_wkt) {
  return GridRaster(g, g.height, origin, crs_wkt, "height", origin.z());
}

Raster UncertaintyRaster(const HeightGrid& g, const Eigen::Vector3d& origin, const std::string& crs_wkt) {
  return GridRaster(g, g.le90, origin, crs_wkt, "le90", 0.0);
}

std::string WriteDtedTile(const std::filesystem::path& folder, const HeightGrid& g, const Eigen::Vector3d& origin,
                          const std::string& crs_definition) {
  if (g.cols == 0 || g.rows == 0) throw Error("reconstruct: no DEM to write as DTED");
  const ProjectedCrs crs(crs_definition);
  const double unit = crs.metres_per_unit();
  const Eigen::Vector2d centre = g.CellCentre(g.cols / 2, g.rows / 2);
  const Geodetic c = crs.GeodeticFromProjected(Eigen::Vector3d(centre.x() + origin.x(), centre.y() + origin.y(), 0));
  const int lat0 = int(std::floor(RadToDeg(c.lat))), lon0 = int(std::floor(RadToDeg(c.lon)));
  constexpr int kPosts = 3601;
  constexpr double kStep = 1.0 / 3600.0;
  Raster tile = Raster::Make(kPosts, kPosts, CV_16S, 1, -32767.0);
  // Posts inside the DEM's geographic bounds (its corners, with a one-post margin).
  double lat_min = 90, lat_max = -90, lon_min = 180, lon_max = -180;
  for (double x : {g.x0, g.x0 + g.cols * g.spacing})
    for (double y : {g.y0, g.y0 - g.rows * g.spacing}) {
      const Geodetic p = crs.GeodeticFromProjected(Eigen::Vector3d(x + origin.x(), y + origin.y(), 0));
      lat_min = std::min(lat_min, RadToDeg(p.lat)), lat_max = std::max(lat_max, RadToDeg(p.lat));
      lon_min = std::min(lon_min, RadToDeg(p.lon)), lon_max = std::max(lon_max, RadToDeg(p.lon));
    }
  const int col_lo = std::max(0, int(std::floor((lon_min - lon0) / kStep)) - 1);
  const int col_hi = std::min(kPosts - 1, int(std::ceil((lon_max - lon0) / kStep)) + 1);
  const int row_lo = std::max(0, int(std::floor((lat0 + 1 - lat_max) / kStep)) - 1);
  const int row_hi = std::min(kPosts - 1, int(std::ceil((lat0 + 1 - lat_min) / kStep)) + 1);
  int written = 0;
  for (int row = row_lo; row <= row_hi; ++row)
    for (int col = col_lo; col <= col_hi; ++col) {
      const Geodetic post = Geodetic::FromDegrees(lat0 + 1 - row * kStep, lon0 + col * kStep, 0);
      const Eigen::Vector3d p = crs.ProjectedFromGeodetic(post) - origin;
      // Bilinear over the cell centres; any missing corner leaves the post void.
      const double fc = (p.x() - g.x0) / g.spacing - 0.5, fr = (g.y0 - p.y()) / g.spacing - 0.5;
      const int c0 = int(std::floor(fc)), r0 = int(std::floor(fr));
      if (c0 < 0 || r0 < 0 || c0 + 1 >= g.cols || r0 + 1 >= g.rows) continue;
      const double tc = fc - c0, tr = fr - r0;
      const float a = g.at(c0, r0), b = g.at(c0 + 1, r0), d = g.at(c0, r0 + 1), e = g.at(c0 + 1, r0 + 1);
      if (std::isnan(a) || std::isnan(b) || std::isnan(d) || std::isnan(e)) continue;
      const double z = ((1 - tr) * ((1 - tc) * a + tc * b) + tr * ((1 - tc) * d + tc * e) + origin.z()) * unit;
      tile.bands[0].at<std::int16_t>(row, col) = std::int16_t(std::clamp(std::lround(z), -32000L, 32000L));
      ++written;
    }
  if (written == 0) throw Error("reconstruct: the DEM covers no DTED level 2 post (it is smaller than 1 arc-second)");
  tile.geo_transform = GeoTransform{{lon0 - kStep / 2, kStep, 0, lat0 + 1 + kStep / 2, 0, -kStep}};
  tile.crs_wkt = "EPSG:4326";
  const std::string name = fmt::format("{}{:02d}{}{:03d}.dt2", lat0 >= 0 ? 'n' : 's', std::abs(lat0), lon0 >= 0 ? 'e' : 'w',
                                       std::abs(lon0));
  WriteDted(folder / name, tile);
  return name;
}

}  // namespace wami

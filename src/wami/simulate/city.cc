#include "wami/simulate/city.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "wami/core/error.h"
#include "wami/simulate/random.h"

namespace wami::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;

float Frac(float x) { return x - std::floor(x); }
double SmoothStep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3 - 2 * t);
}
// Distance to the nearest of the evenly spaced `lines` and that line's index.
double NearestLine(const std::vector<double>& lines, double c, int* index) {
  const double pitch = lines.size() > 1 ? lines[1] - lines[0] : 1.0;
  const int k = std::clamp(int(std::floor((c - lines[0]) / pitch + 0.5)), 0, int(lines.size()) - 1);
  *index = k;
  return std::abs(c - lines[k]);
}
}  // namespace

const char* SurfaceClassName(int cls) {
  static const char* kNames[] = {"none",  "bare_ground", "paved", "roof_textured", "roof_uniform", "wall",
                                 "tree",  "stack",       "stadium", "vehicle",     "person",       "construction"};
  return cls >= 0 && cls <= kClassConstruction ? kNames[cls] : "unknown";
}

// ---------------------------------------------------------------- layout queries

double City::TerrainHeight(double x, double y) const {
  const double lambda = options.terrain_wavelength_m;
  double h = options.ground_height_m +
             0.5 * options.terrain_relief_m * Fbm(seed ^ 0x7e11a1u, float(x / lambda), float(y / lambda), 3);
  if (stadium) {
    // The bowl sits on a levelled pad.
    const double dx = (x - stadium->centre.x()) / stadium->outer_a, dy = (y - stadium->centre.y()) / stadium->outer_b;
    const double w = 1.0 - SmoothStep(1.05, 1.35, std::sqrt(dx * dx + dy * dy));
    h = h * (1 - w) + stadium->floor_z * w;
  }
  return h;
}

const Block* City::BlockAt(double x, double y) const {
  for (int axis = 0; axis < 2; ++axis) {
    const double c = axis == 0 ? x : y;
    if (c <= -half || c >= half) return nullptr;
  }
  const int i = std::clamp(int((x + half) / options.block_m), 0, blocks_per_side - 1);
  const int j = std::clamp(int((y + half) / options.block_m), 0, blocks_per_side - 1);
  const Block& b = blocks[i + j * blocks_per_side];
  if (b.kind == BlockKind::kStadium && stadium && stadium->area.contains(Eigen::Vector2d(x, y))) return &b;
  return b.inner.contains(Eigen::Vector2d(x, y)) ? &b : nullptr;
}

bool City::OnRoad(double x, double y) const {
  const double w = 0.5 * options.road_width_m;
  if (stadium && stadium->area.contains(Eigen::Vector2d(x, y))) return false;
  int k;
  if (NearestLine(road_lines, x, &k) < w && std::abs(y) <= half + w) return true;
  if (NearestLine(road_lines, y, &k) < w && std::abs(x) <= half + w) return true;
  return false;
}

bool City::OnSidewalk(double x, double y) const {
  if (OnRoad(x, y)) return false;
  if (stadium && stadium->area.contains(Eigen::Vector2d(x, y))) return false;
  const double w = 0.5 * options.road_width_m + options.sidewalk_width_m;
  int k;
  if (NearestLine(road_lines, x, &k) < w && std::abs(y) <= half + w) return true;
  if (NearestLine(road_lines, y, &k) < w && std::abs(x) <= half + w) return true;
  return false;
}

City::GroundLook City::Ground(float x, float y) const {
  const std::uint32_t s = seed;
  const float rw = float(0.5 * options.road_width_m);
  const float sw = float(options.sidewalk_width_m);
  const float lim = float(half) + rw + sw;
  if (std::abs(x) > lim || std::abs(y) > lim) {
    // Farmland and meadows: large patches of different crops, fine texture.
    const float patch = Fbm(s ^ 0x3a1u, x / 120.0f, y / 120.0f, 2);
    const float fine = Fbm(s ^ 0x3a2u, x / 3.0f, y / 3.0f, 3);
    return {0.19f + 0.09f * patch + 0.035f * fine, kClassBareGround, true};
  }
  const bool in_stadium = stadium && stadium->area.contains(Eigen::Vector2d(x, y));
  int kx, ky;
  const float dx = in_stadium ? 1e9f : float(NearestLine(road_lines, x, &kx));
  const float dy = in_stadium ? 1e9f : float(NearestLine(road_lines, y, &ky));
  const bool road_v = dx < rw && std::abs(y) <= float(half) + rw;  // north-south carriageway
  const bool road_h = dy < rw && std::abs(x) <= float(half) + rw;  // east-west carriageway
  if (road_v || road_h) {
    float a = 0.11f + 0.012f * Fbm(s ^ 0x51u, x / 0.6f, y / 0.6f, 2) + 0.01f * Fbm(s ^ 0x52u, x / 25.0f, y / 25.0f, 2);
    if (road_v && road_h) return {a, kClassPaved, false};  // intersection: plain asphalt
    // Along-road coordinate, lateral offset, and distance to the crossing road's centre line.
    const float along = road_v ? y : x;
    const float lateral = road_v ? x - float(road_lines[kx]) : y - float(road_lines[ky]);
    const float to_cross = road_v ? dy : dx;
    const float ad = std::abs(lateral);
    if (ad < 0.1f && Frac(along / 10.0f) < 0.3f && to_cross > rw + 4.0f) a = 0.62f;  // dashed centre line
    if (ad > rw - 0.55f && ad < rw - 0.4f) a = 0.55f;                                // edge lines
    if (to_cross > rw + 0.5f && to_cross < rw + 3.5f && Frac(lateral / 1.1f) < 0.5f && ad < rw - 0.6f)
      a = 0.66f;  // zebra crossing
    if (to_cross > rw + 3.8f && to_cross < rw + 4.2f && lateral * (road_v ? 1 : -1) > 0 && ad < rw - 0.6f)
      a = 0.6f;   // stop line on the approach lane
    return {a, kClassPaved, false};
  }
  const bool walk_v = dx < rw + sw && std::abs(y) <= float(half) + rw + sw;
  const bool walk_h = dy < rw + sw && std::abs(x) <= float(half) + rw + sw;
  if (walk_v || walk_h) {
    float a = 0.33f + 0.02f * Fbm(s ^ 0x61u, x / 0.8f, y / 0.8f, 2);
    const float along = walk_v ? y : x;
    if (Frac(along / 1.5f) < 0.03f) a = 0.26f;  // slab joints
    return {a, kClassPaved, false};
  }
  const Block* b = BlockAt(x, y);
  if (!b) return {0.3f, kClassPaved, false};
  switch (b->kind) {
    case BlockKind::kParking: {
      float a = 0.14f + 0.012f * Fbm(s ^ 0x71u, x / 0.7f, y / 0.7f, 2) + 0.02f * Fbm(s ^ 0x72u, x / 15.0f, y / 15.0f, 2);
      const float lx = x - float(b->inner.min().x()) - 2.0f, ly = Frac((y - float(b->inner.min().y()) - 2.0f) / 18.0f) * 18.0f;
      const bool in_row = (ly < 5.5f || ly > 12.5f) && lx > 0 && x < float(b->inner.max().x()) - 2.0f;
      if (in_row && Frac(lx / 2.7f) * 2.7f < 0.12f) a = 0.55f;  // stall lines
      return {a, kClassPaved, false};
    }
    case BlockKind::kPark:
      return {0.15f + 0.05f * Fbm(s ^ 0x81u, x / 12.0f, y / 12.0f, 2) + 0.03f * Fbm(s ^ 0x82u, x / 0.9f, y / 0.9f, 2),
              kClassBareGround, true};
    case BlockKind::kIndustrial:
      return {0.25f + 0.05f * Fbm(s ^ 0x91u, x / 0.7f, y / 0.7f, 3) + 0.04f * Fbm(s ^ 0x92u, x / 20.0f, y / 20.0f, 2),
              kClassBareGround, false};
    case BlockKind::kConstruction:
      return {0.30f + 0.07f * Fbm(s ^ 0xa1u, x / 3.0f, y / 3.0f, 4), kClassConstruction, false};
    case BlockKind::kStadium: {
      if (stadium) {
        const float ex = (x - float(stadium->centre.x())) / float(stadium->inner_a);
        const float ey = (y - float(stadium->centre.y())) / float(stadium->inner_b);
        if (ex * ex + ey * ey < 1.0f) {
          float a = Frac((x - float(stadium->centre.x())) / 10.0f) < 0.5f ? 0.19f : 0.23f;  // mowing stripes
          const float fx = std::abs(x - float(stadium->centre.x())), fy = std::abs(y - float(stadium->centre.y()));
          if (fx < 45.0f && fy < 25.0f && (Frac(fx / 9.0f) * 9.0f < 0.15f || std::abs(fy - 24.8f) < 0.15f)) a = 0.7f;
          return {a, kClassStadium, true};
        }
      }
      return {0.34f + 0.02f * Fbm(s ^ 0xb1u, x / 0.8f, y / 0.8f, 2), kClassPaved, false};
    }
    case BlockKind::kBuildings:
    default:
      if (b->plaza) {
        float a = 0.36f + 0.02f * Fbm(s ^ 0xc1u, x / 0.8f, y / 0.8f, 2);
        if (Frac(x / 4.0f) < 0.02f || Frac(y / 4.0f) < 0.02f) a = 0.28f;
        return {a, kClassPaved, false};
      }
      return {0.17f + 0.04f * Fbm(s ^ 0xd1u, x / 8.0f, y / 8.0f, 2) + 0.025f * Fbm(s ^ 0xd2u, x / 0.8f, y / 0.8f, 2),
              kClassBareGround, true};
  }
}

// ---------------------------------------------------------------- generation

namespace {

bool Overlaps(const Eigen::AlignedBox2d& a, const std::vector<Eigen::AlignedBox2d>& others, double gap) {
  for (const auto& o : others) {
    Eigen::AlignedBox2d grown(o.min() - Eigen::Vector2d::Constant(gap), o.max() + Eigen::Vector2d::Constant(gap));
    if (grown.intersects(a)) return true;
  }
  return false;
}

double MinGroundUnder(const City& city, const Eigen::Vector2d& c, const Eigen::Vector2d& half) {
  double z = 1e300;
  for (int i = -2; i <= 2; ++i)
    for (int j = -2; j <= 2; ++j)
      z = std::min(z, city.TerrainHeight(c.x() + 0.5 * i * half.x(), c.y() + 0.5 * j * half.y()));
  return z;
}

}  // namespace

City GenerateCity(const SimSceneOptions& options, std::uint64_t seed) {
  options.Check();
  City city;
  city.options = options;
  city.seed = std::uint32_t(Mix64(seed) & 0xffffffffu);
  Rng rng = Rng(seed).Fork(0xc17e);
  const int n = int(std::floor(options.size_m / options.block_m + 1e-9));
  city.blocks_per_side = n;
  city.half = 0.5 * n * options.block_m;
  city.extent = city.half + options.margin_m;
  for (int k = 0; k <= n; ++k) city.road_lines.push_back(-city.half + k * options.block_m);
  const double edge = 0.5 * options.road_width_m + options.sidewalk_width_m;

  // Block kinds: stadium (2 x 2, in a corner quadrant), one industrial block with the stacks, one
  // construction site, then parking / park / buildings by the configured shares.
  city.blocks.resize(std::size_t(n) * n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      Block& b = city.blocks[i + j * n];
      b.i = i;
      b.j = j;
      b.inner = Eigen::AlignedBox2d(Eigen::Vector2d(city.road_lines[i] + edge, city.road_lines[j] + edge),
                                    Eigen::Vector2d(city.road_lines[i + 1] - edge, city.road_lines[j + 1] - edge));
      b.plaza = rng.Bernoulli(0.35);
    }
  std::vector<bool> taken(city.blocks.size(), false);
  if (options.stadium && n >= 3) {
    const int i0 = n - 2, j0 = 0;  // south-east corner
    for (int dj = 0; dj < 2; ++dj)
      for (int di = 0; di < 2; ++di) {
        city.blocks[(i0 + di) + (j0 + dj) * n].kind = BlockKind::kStadium;
        taken[(i0 + di) + (j0 + dj) * n] = true;
      }
    Stadium st;
    st.area = Eigen::AlignedBox2d(Eigen::Vector2d(city.road_lines[i0] + edge, city.road_lines[j0] + edge),
                                  Eigen::Vector2d(city.road_lines[i0 + 2] - edge, city.road_lines[j0 + 2] - edge));
    st.centre = st.area.center();
    const Eigen::Vector2d size = st.area.sizes();
    st.outer_a = 0.47 * size.x();
    st.outer_b = 0.40 * size.y();
    st.inner_a = st.outer_a - 0.17 * size.x();
    st.inner_b = st.outer_b - 0.15 * size.y();
    st.height = options.stadium_height_m;
    // Levelled at the natural height of its centre (TerrainHeight reads the stadium, so set it after).
    st.floor_z = city.TerrainHeight(st.centre.x(), st.centre.y());
    city.stadium = st;
  }
  auto pick_free = [&](int avoid_centre) {
    for (int attempt = 0; attempt < 1000; ++attempt) {
      const int k = rng.UniformInt(0, n * n - 1);
      const int i = k % n, j = k / n;
      const bool central = std::abs(i - (n - 1) / 2.0) < 1 && std::abs(j - (n - 1) / 2.0) < 1;
      if (!taken[k] && !(avoid_centre && central)) return k;
    }
    for (int k = 0; k < n * n; ++k)
      if (!taken[k]) return k;
    return -1;
  };
  if (options.stacks > 0) {
    const int k = pick_free(1);
    if (k >= 0) {
      city.blocks[k].kind = BlockKind::kIndustrial;
      taken[k] = true;
    }
  }
  if (options.construction_site) {
    const int k = pick_free(0);
    if (k >= 0) {
      city.blocks[k].kind = BlockKind::kConstruction;
      taken[k] = true;
      city.construction = city.blocks[k].inner;
    }
  }
  bool any_parking = false, any_park = false;
  for (int k = 0; k < n * n; ++k) {
    if (taken[k]) continue;
    const double u = rng.Uniform();
    if (u < options.parking_fraction) city.blocks[k].kind = BlockKind::kParking, any_parking = true;
    else if (u < options.parking_fraction + options.park_fraction) city.blocks[k].kind = BlockKind::kPark, any_park = true;
  }
  // Small cities still get one parking lot and one park when their shares are not zero.
  for (auto [wanted, kind] : {std::pair{options.parking_fraction > 0 && !any_parking, BlockKind::kParking},
                              std::pair{options.park_fraction > 0 && !any_park, BlockKind::kPark}}) {
    if (!wanted) continue;
    const int k = pick_free(1);
    if (k >= 0 && city.blocks[k].kind == BlockKind::kBuildings) {
      city.blocks[k].kind = kind;
      taken[k] = true;
    }
  }

  // Buildings. Downtown (near the centre) is taller.
  std::vector<Eigen::AlignedBox2d> footprints;
  const double hmin = options.building_min_height_m, hmax = options.building_max_height_m;
  for (const Block& b : city.blocks) {
    if (b.kind == BlockKind::kBuildings) {
      // Away from downtown, some blocks are rows of small houses, most with gable roofs.
      const bool downtown = b.inner.center().norm() < 0.3 * options.size_m;
      const bool residential = !downtown && rng.Bernoulli(options.residential_fraction);
      const int nx = residential ? rng.UniformInt(4, 6) : rng.UniformInt(1, 3);
      const int ny = residential ? rng.UniformInt(3, 5) : rng.UniformInt(1, 3);
      const Eigen::Vector2d lot = b.inner.sizes().cwiseQuotient(Eigen::Vector2d(nx, ny));
      for (int a = 0; a < nx; ++a)
        for (int c = 0; c < ny; ++c) {
          if (rng.Bernoulli(0.12)) continue;  // an empty lot
          const Eigen::Vector2d lot_min = b.inner.min() + lot.cwiseProduct(Eigen::Vector2d(a, c));
          const double setback = residential ? rng.Uniform(1.5, 3.0) : rng.Uniform(2.0, 6.0);
          Eigen::Vector2d size = lot - Eigen::Vector2d::Constant(2 * setback);
          size = size.cwiseProduct(Eigen::Vector2d(rng.Uniform(0.6, 1.0), rng.Uniform(0.6, 1.0)));
          if (size.minCoeff() < (residential ? 6 : 8)) continue;
          Building bd;
          bd.id = std::uint32_t(city.buildings.size());
          const Eigen::Vector2d slack = (0.5 * (lot - size) - Eigen::Vector2d::Constant(setback)).cwiseMax(0.0);
          bd.centre = lot_min + 0.5 * lot + Eigen::Vector2d(rng.Uniform(-1, 1), rng.Uniform(-1, 1)).cwiseProduct(slack);
          bd.half = 0.5 * size;
          const double r = bd.centre.norm() / (0.35 * options.size_m);
          const double local_max = hmin + (hmax - hmin) * std::exp(-r * r);
          bd.height = residential ? rng.Uniform(hmin, std::min(hmax, hmin + 4))
                                  : hmin + (local_max - hmin) * std::pow(rng.Uniform(), 1.5);
          const double pitched = residential ? std::min(0.9, 2 * options.pitched_roof_fraction) : options.pitched_roof_fraction;
          if (bd.height < 15 && rng.Bernoulli(pitched))
            bd.ridge = std::min(bd.half.minCoeff(), rng.Uniform(2.0, 5.0));
          bd.uniform_roof = bd.ridge == 0 && rng.Bernoulli(options.uniform_roof_fraction);
          bd.windows = bd.height > 12 && rng.Bernoulli(0.7);
          bd.roof_albedo = float(bd.ridge > 0 ? rng.Uniform(0.12, 0.35) : rng.Uniform(0.22, 0.62));
          bd.wall_albedo = float(rng.Uniform(0.2, 0.5));
          bd.base_z = MinGroundUnder(city, bd.centre, bd.half);
          footprints.push_back(Eigen::AlignedBox2d(bd.centre - bd.half, bd.centre + bd.half));
          city.buildings.push_back(bd);
        }
    } else if (b.kind == BlockKind::kIndustrial) {
      // A long low hall and the stacks beside it.
      Building hall;
      hall.id = std::uint32_t(city.buildings.size());
      hall.half = Eigen::Vector2d(0.35 * b.inner.sizes().x(), 0.18 * b.inner.sizes().y());
      hall.centre = Eigen::Vector2d(b.inner.center().x(), b.inner.min().y() + hall.half.y() + 4);
      hall.height = 9;
      hall.roof_albedo = 0.5f;
      hall.wall_albedo = 0.35f;
      hall.base_z = MinGroundUnder(city, hall.centre, hall.half);
      footprints.push_back(Eigen::AlignedBox2d(hall.centre - hall.half, hall.centre + hall.half));
      city.buildings.push_back(hall);
      for (int s = 0; s < options.stacks; ++s) {
        Stack st;
        st.radius = options.stack_radius_m;
        st.centre = Eigen::Vector2d(b.inner.min().x() + (s + 1.0) * b.inner.sizes().x() / (options.stacks + 1),
                                    b.inner.max().y() - 0.3 * b.inner.sizes().y());
        st.height = rng.Uniform(options.stack_min_height_m, options.stack_max_height_m);
        st.base_z = city.TerrainHeight(st.centre.x(), st.centre.y()) - 1.0;
        footprints.push_back(Eigen::AlignedBox2d(st.centre - Eigen::Vector2d::Constant(st.radius),
                                                 st.centre + Eigen::Vector2d::Constant(st.radius)));
        city.stacks.push_back(st);
      }
    } else if (b.kind == BlockKind::kParking) {
      const Eigen::Vector2d lo = b.inner.min() + Eigen::Vector2d(2, 2);
      for (double row = 0; row + 18 <= b.inner.sizes().y() - 2; row += 18)
        for (double x = lo.x(); x + 2.7 <= b.inner.max().x() - 2; x += 2.7) {
          city.stalls.push_back({Eigen::Vector2d(x + 1.35, lo.y() + row + 2.75), kPi / 2});
          city.stalls.push_back({Eigen::Vector2d(x + 1.35, lo.y() + row + 15.25), -kPi / 2});
        }
      footprints.push_back(b.inner);  // no trees on the tarmac
    } else if (b.kind == BlockKind::kConstruction) {
      footprints.push_back(b.inner);
    }
  }
  if (city.stadium) footprints.push_back(city.stadium->area);

  // Units on textured flat roofs of large buildings.
  for (const Building& bd : std::vector<Building>(city.buildings)) {
    if (bd.ridge > 0 || bd.uniform_roof || bd.half.minCoeff() < 8) continue;
    const int units = rng.UniformInt(0, 3);
    for (int u = 0; u < units; ++u) {
      Building unit;
      unit.id = std::uint32_t(city.roof_units.size());
      unit.half = Eigen::Vector2d(rng.Uniform(0.8, 2.0), rng.Uniform(0.8, 2.0));
      unit.centre = bd.centre + Eigen::Vector2d(rng.Uniform(-1, 1) * (bd.half.x() - 3), rng.Uniform(-1, 1) * (bd.half.y() - 3));
      unit.base_z = bd.base_z + bd.height;
      unit.height = rng.Uniform(1.0, 2.2);
      unit.windows = rng.Bernoulli(0.3);  // a glass skylight: glints when the camera faces the sun's mirror
      unit.roof_albedo = unit.windows ? 0.1f : float(rng.Uniform(0.45, 0.75));
      unit.wall_albedo = float(rng.Uniform(0.3, 0.6));
      city.roof_units.push_back(unit);
    }
  }

  // Trees: street and yard trees in the built-up area, dense in parks, scattered woods outside.
  const double core_ha = std::pow(2 * city.half, 2) / 1e4;
  const int tree_target = int(options.trees_per_hectare * core_ha);
  auto try_tree = [&](Eigen::Vector2d c, double radius) {
    const Eigen::AlignedBox2d box(c - Eigen::Vector2d::Constant(radius), c + Eigen::Vector2d::Constant(radius));
    if (Overlaps(box, footprints, 1.0)) return false;
    if (city.OnRoad(c.x(), c.y())) return false;
    if (std::abs(c.x()) > city.extent - radius || std::abs(c.y()) > city.extent - radius) return false;
    Tree t;
    t.centre = c;
    t.radius = radius;
    t.crown_z = city.TerrainHeight(c.x(), c.y()) + rng.Uniform(1.5, 4.0) + radius;
    t.seed = std::uint32_t(rng.Bits());
    city.trees.push_back(t);
    footprints.push_back(Eigen::AlignedBox2d(c - Eigen::Vector2d::Constant(0.6 * radius), c + Eigen::Vector2d::Constant(0.6 * radius)));
    return true;
  };
  for (int placed = 0, attempts = 0; placed < tree_target && attempts < 50 * tree_target + 100; ++attempts) {
    const Eigen::Vector2d c(rng.Uniform(-city.half, city.half), rng.Uniform(-city.half, city.half));
    const Block* b = city.BlockAt(c.x(), c.y());
    const bool park = b && b->kind == BlockKind::kPark;
    if (!park && !rng.Bernoulli(0.2)) continue;  // parks get five times the density
    if (city.OnSidewalk(c.x(), c.y())) continue;
    if (try_tree(c, rng.Uniform(2.0, 4.5))) ++placed;
  }
  const double margin_ha = (std::pow(2 * city.extent, 2) - std::pow(2 * city.half + 40, 2)) / 1e4;
  const int woods = int(0.5 * options.trees_per_hectare * margin_ha / 10.0);
  for (int w = 0; w < woods; ++w) {
    Eigen::Vector2d c;
    do {
      c = Eigen::Vector2d(rng.Uniform(-city.extent, city.extent), rng.Uniform(-city.extent, city.extent));
    } while (std::max(std::abs(c.x()), std::abs(c.y())) < city.half + 30);
    for (int t = 0; t < 10; ++t) try_tree(c + Eigen::Vector2d(rng.Normal(12), rng.Normal(12)), rng.Uniform(2.5, 5.0));
  }
  return city;
}

// ---------------------------------------------------------------- mesh

void SceneMesh::AddTriangle(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c, Material m,
                            SurfaceClass k, float alb, std::uint32_t obj) {
  const std::uint32_t base = std::uint32_t(vertices.size());
  vertices.push_back(a);
  vertices.push_back(b);
  vertices.push_back(c);
  triangles.push_back({base, base + 1, base + 2});
  material.push_back(m);
  cls.push_back(k);
  albedo.push_back(alb);
  object.push_back(obj);
}

void SceneMesh::AddQuad(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c,
                        const Eigen::Vector3f& d, Material m, SurfaceClass k, float alb, std::uint32_t obj) {
  const std::uint32_t base = std::uint32_t(vertices.size());
  for (const auto* v : {&a, &b, &c, &d}) vertices.push_back(*v);
  triangles.push_back({base, base + 1, base + 2});
  triangles.push_back({base, base + 2, base + 3});
  for (int i = 0; i < 2; ++i) {
    material.push_back(m);
    cls.push_back(k);
    albedo.push_back(alb);
    object.push_back(obj);
  }
}

void SceneMesh::AddBox(const Eigen::Vector2d& centre, const Eigen::Vector2d& half, double angle, double z0, double z1,
                       Material m, SurfaceClass k, float alb, std::uint32_t obj, Material top_material,
                       SurfaceClass top_cls, float top_albedo) {
  const Eigen::Vector2d ex(std::cos(angle), std::sin(angle)), ey(-std::sin(angle), std::cos(angle));
  Eigen::Vector2d c[4] = {centre - half.x() * ex - half.y() * ey, centre + half.x() * ex - half.y() * ey,
                          centre + half.x() * ex + half.y() * ey, centre - half.x() * ex + half.y() * ey};
  auto p = [&](int i, double z) { return Eigen::Vector3f(float(c[i].x()), float(c[i].y()), float(z)); };
  for (int i = 0; i < 4; ++i) {
    const int j = (i + 1) % 4;
    AddQuad(p(i, z0), p(j, z0), p(j, z1), p(i, z1), m, k, alb, obj);
  }
  AddQuad(p(0, z1), p(1, z1), p(2, z1), p(3, z1), top_material, top_cls, top_albedo, obj);
}

namespace {

void AddTerrain(const City& city, SceneMesh* mesh) {
  const double e = city.extent, s = city.options.terrain_spacing_m;
  const int n = int(std::ceil(2 * e / s));
  const double step = 2 * e / n;
  const std::uint32_t base = std::uint32_t(mesh->vertices.size());
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = -e + i * step, y = -e + j * step;
      mesh->vertices.emplace_back(float(x), float(y), float(city.TerrainHeight(x, y)));
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const std::uint32_t a = base + std::uint32_t(i + j * (n + 1)), b = a + 1, c = a + std::uint32_t(n + 1) + 1,
                          d = a + std::uint32_t(n + 1);
      mesh->triangles.push_back({a, b, c});
      mesh->triangles.push_back({a, c, d});
      for (int t = 0; t < 2; ++t) {
        mesh->material.push_back(kTerrain);
        mesh->cls.push_back(kClassBareGround);  // refined per point by City::Ground
        mesh->albedo.push_back(0);
        mesh->object.push_back(0);
      }
    }
}

void AddBuilding(const Building& b, std::uint32_t object, Material roof_material, SceneMesh* mesh) {
  const double z0 = b.base_z - 1.0, z1 = b.base_z + b.height;
  const SurfaceClass roof_cls = b.uniform_roof ? kClassRoofUniform : kClassRoofTextured;
  if (b.ridge <= 0) {
    mesh->AddBox(b.centre, b.half, b.angle, z0, z1, kWall, kClassWall, b.wall_albedo, object, roof_material, roof_cls,
                 b.roof_albedo);
    return;
  }
  // Gable roof, ridge along the longer axis.
  const bool along_x = b.half.x() >= b.half.y();
  const double ang = b.angle + (along_x ? 0.0 : 1.5707963267948966);
  const Eigen::Vector2d h = along_x ? b.half : Eigen::Vector2d(b.half.y(), b.half.x());
  const Eigen::Vector2d ex(std::cos(ang), std::sin(ang)), ey(-std::sin(ang), std::cos(ang));
  auto P = [&](double u, double v, double z) {
    const Eigen::Vector2d q = b.centre + u * ex + v * ey;
    return Eigen::Vector3f(float(q.x()), float(q.y()), float(z));
  };
  const double zr = z1 + b.ridge;
  const double L = h.x(), W = h.y();
  mesh->AddQuad(P(-L, -W, z0), P(L, -W, z0), P(L, -W, z1), P(-L, -W, z1), kWall, kClassWall, b.wall_albedo, object);
  mesh->AddQuad(P(L, W, z0), P(-L, W, z0), P(-L, W, z1), P(L, W, z1), kWall, kClassWall, b.wall_albedo, object);
  mesh->AddQuad(P(L, -W, z0), P(L, W, z0), P(L, W, z1), P(L, -W, z1), kWall, kClassWall, b.wall_albedo, object);
  mesh->AddQuad(P(-L, W, z0), P(-L, -W, z0), P(-L, -W, z1), P(-L, W, z1), kWall, kClassWall, b.wall_albedo, object);
  mesh->AddTriangle(P(L, -W, z1), P(L, W, z1), P(L, 0, zr), kWall, kClassWall, b.wall_albedo, object);
  mesh->AddTriangle(P(-L, W, z1), P(-L, -W, z1), P(-L, 0, zr), kWall, kClassWall, b.wall_albedo, object);
  mesh->AddQuad(P(-L, -W, z1), P(L, -W, z1), P(L, 0, zr), P(-L, 0, zr), roof_material, kClassRoofTextured, b.roof_albedo, object);
  mesh->AddQuad(P(L, W, z1), P(-L, W, z1), P(-L, 0, zr), P(L, 0, zr), roof_material, kClassRoofTextured, b.roof_albedo, object);
}

void AddStack(const Stack& s, std::uint32_t object, SceneMesh* mesh) {
  constexpr int kSides = 20;
  const double z0 = s.base_z, z1 = s.base_z + s.height, r0 = s.radius, r1 = 0.7 * s.radius;
  for (int k = 0; k < kSides; ++k) {
    const double a0 = 2 * kPi * k / kSides, a1 = 2 * kPi * (k + 1) / kSides;
    auto P = [&](double a, double r, double z) {
      return Eigen::Vector3f(float(s.centre.x() + r * std::cos(a)), float(s.centre.y() + r * std::sin(a)), float(z));
    };
    mesh->AddQuad(P(a0, r0, z0), P(a1, r0, z0), P(a1, r1, z1), P(a0, r1, z1), kStack, kClassStack, 0.5f, object);
    // Top: a rim and the dark flue.
    mesh->AddQuad(P(a0, r1, z1), P(a1, r1, z1), P(a1, 0.6 * r1, z1), P(a0, 0.6 * r1, z1), kStack, kClassStack, 0.45f, object);
    mesh->AddTriangle(P(a0, 0.6 * r1, z1 - 0.5), P(a1, 0.6 * r1, z1 - 0.5),
                      Eigen::Vector3f(float(s.centre.x()), float(s.centre.y()), float(z1 - 0.5)), kStack, kClassStack,
                      0.04f, object);
  }
}

void AddStadium(const Stadium& st, SceneMesh* mesh) {
  constexpr int kSegments = 72;
  const double zf = st.floor_z;
  auto P = [&](double a, double sa, double sb, double z) {
    return Eigen::Vector3f(float(st.centre.x() + sa * std::cos(a)), float(st.centre.y() + sb * std::sin(a)), float(z));
  };
  for (int k = 0; k < kSegments; ++k) {
    const double a0 = 2 * kPi * k / kSegments, a1 = 2 * kPi * (k + 1) / kSegments;
    // Front wall of the stands (faces the field), stands rising outwards, top walkway, outer wall.
    const double ia = st.inner_a, ib = st.inner_b, oa = st.outer_a, ob = st.outer_b;
    const double wa = oa - 3, wb = ob - 3;
    mesh->AddQuad(P(a1, ia, ib, zf - 0.5), P(a0, ia, ib, zf - 0.5), P(a0, ia, ib, zf + 2.5), P(a1, ia, ib, zf + 2.5),
                  kWall, kClassStadium, 0.4f, 0);
    mesh->AddQuad(P(a1, ia, ib, zf + 2.5), P(a0, ia, ib, zf + 2.5), P(a0, wa, wb, zf + st.height),
                  P(a1, wa, wb, zf + st.height), kStands, kClassStadium, 0.3f, 0);
    mesh->AddQuad(P(a1, wa, wb, zf + st.height), P(a0, wa, wb, zf + st.height), P(a0, oa, ob, zf + st.height),
                  P(a1, oa, ob, zf + st.height), kRoof, kClassStadium, 0.55f, 0);
    mesh->AddQuad(P(a0, oa, ob, zf - 1), P(a1, oa, ob, zf - 1), P(a1, oa, ob, zf + st.height), P(a0, oa, ob, zf + st.height),
                  kWall, kClassStadium, 0.45f, 0);
  }
}

void AddTree(const Tree& t, std::uint32_t object, SceneMesh* mesh) {
  // A jittered octahedron subdivided twice (128 facets), slightly flattened.
  std::vector<Eigen::Vector3d> dirs = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  std::vector<std::array<int, 3>> faces = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4},
                                           {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
  for (int level = 0; level < 2; ++level) {
    std::vector<std::array<int, 3>> next;
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      dirs.push_back((dirs[a] + dirs[b]).normalized());
      return mid[key] = int(dirs.size()) - 1;
    };
    for (const auto& f : faces) {
      const int ab = midpoint(f[0], f[1]), bc = midpoint(f[1], f[2]), ca = midpoint(f[2], f[0]);
      next.push_back({f[0], ab, ca});
      next.push_back({ab, f[1], bc});
      next.push_back({ca, bc, f[2]});
      next.push_back({ab, bc, ca});
    }
    faces.swap(next);
  }
  std::vector<Eigen::Vector3f> p(dirs.size());
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    const double jitter = 1.0 + 0.15 * (UnitFromBits(Hash(t.seed, i)) - 0.5) * 2;
    const Eigen::Vector3d d = dirs[i] * t.radius * jitter;
    p[i] = Eigen::Vector3f(float(t.centre.x() + d.x()), float(t.centre.y() + d.y()), float(t.crown_z + 0.85 * d.z()));
  }
  const float albedo = 0.07f + 0.04f * float(UnitFromBits(Hash(t.seed, 999)));
  const std::uint32_t base = std::uint32_t(mesh->vertices.size());
  mesh->vertices.insert(mesh->vertices.end(), p.begin(), p.end());
  for (const auto& f : faces) {
    mesh->triangles.push_back({base + std::uint32_t(f[0]), base + std::uint32_t(f[1]), base + std::uint32_t(f[2])});
    mesh->material.push_back(kTree);
    mesh->cls.push_back(kClassTree);
    mesh->albedo.push_back(albedo);
    mesh->object.push_back(object);
  }
}

}  // namespace

SceneMesh BuildStaticMesh(const City& city, Epoch epoch) {
  SceneMesh mesh;
  AddTerrain(city, &mesh);
  for (std::size_t i = 0; i < city.buildings.size(); ++i) AddBuilding(city.buildings[i], std::uint32_t(i), kRoof, &mesh);
  for (const Building& u : city.roof_units)
    mesh.AddBox(u.centre, u.half, u.angle, u.base_z - 0.2, u.base_z + u.height, kRoofUnit, kClassRoofTextured,
                u.wall_albedo, u.id, kRoofUnit, kClassRoofTextured, u.roof_albedo);
  for (std::size_t i = 0; i < city.stacks.size(); ++i) AddStack(city.stacks[i], std::uint32_t(i), &mesh);
  if (city.stadium) AddStadium(*city.stadium, &mesh);
  for (std::size_t i = 0; i < city.trees.size(); ++i) AddTree(city.trees[i], std::uint32_t(i), &mesh);
  if (city.construction) {
    const Eigen::AlignedBox2d& area = *city.construction;
    const Eigen::Vector2d c = area.center();
    if (epoch == Epoch::kImagery) {
      // The new building's concrete frame, five storeys.
      const Eigen::Vector2d half = 0.3 * area.sizes();
      double z0 = 1e300;
      for (int i = -1; i <= 1; ++i)
        for (int j = -1; j <= 1; ++j) z0 = std::min(z0, city.TerrainHeight(c.x() + i * half.x(), c.y() + j * half.y()));
      mesh.AddBox(c, half, 0.0, z0 - 1, z0 + 17.5, kConstruction, kClassConstruction, 0.45f, 0, kConstruction,
                  kClassConstruction, 0.5f);
    } else {
      // Before: an excavation spoil heap (a truncated pyramid) off-centre.
      const Eigen::Vector2d m = c + 0.15 * area.sizes().cwiseProduct(Eigen::Vector2d(1, -1));
      const double b = 0.2 * area.sizes().minCoeff(), top = 0.35 * b, hgt = 7.0;
      const double z0 = city.TerrainHeight(m.x(), m.y()) - 0.5;
      auto P = [&](double dx, double dy, double z) {
        return Eigen::Vector3f(float(m.x() + dx), float(m.y() + dy), float(z));
      };
      const double sx[4] = {-1, 1, 1, -1}, sy[4] = {-1, -1, 1, 1};
      for (int k = 0; k < 4; ++k) {
        const int l = (k + 1) % 4;
        mesh.AddQuad(P(b * sx[k], b * sy[k], z0), P(b * sx[l], b * sy[l], z0), P(top * sx[l], top * sy[l], z0 + hgt),
                     P(top * sx[k], top * sy[k], z0 + hgt), kConstruction, kClassConstruction, 0.32f, 1);
      }
      mesh.AddQuad(P(-top, -top, z0 + hgt), P(top, -top, z0 + hgt), P(top, top, z0 + hgt), P(-top, top, z0 + hgt),
                   kConstruction, kClassConstruction, 0.32f, 1);
    }
  }
  return mesh;
}

// ---------------------------------------------------------------- appearance

namespace {
SurfaceLook MaterialLook(const City& city, const SceneMesh& mesh, std::uint32_t triangle, const Eigen::Vector3f& p,
                         const Eigen::Vector3f& n) {
  const std::uint32_t s = city.seed;
  const float base = mesh.albedo[triangle];
  const std::uint32_t obj = mesh.object[triangle];
  switch (Material(mesh.material[triangle])) {
    case kTerrain: {
      const City::GroundLook g = city.Ground(p.x(), p.y());
      return {g.albedo, 0.0f, g.vegetation, g.cls};
    }
    case kRoof: {
      if (obj < city.buildings.size() && city.buildings[obj].uniform_roof) return {base, 0.0f, false};
      // Gravel / membrane texture with weathering stains.
      const float a = base * (1.0f + 0.12f * Fbm(s ^ 0x101u ^ obj, p.x() / 0.7f, p.y() / 0.7f, 3) +
                              0.15f * Fbm(s ^ 0x102u ^ obj, p.x() / 9.0f, p.y() / 9.0f, 2));
      return {a, 0.0f, false};
    }
    case kWall: {
      float a = base * (1.0f + 0.06f * Fbm(s ^ 0x111u, (p.x() + p.y()) / 1.5f, p.z() / 1.5f, 2));
      if (obj < city.buildings.size() && city.buildings[obj].windows && std::abs(n.z()) < 0.2f &&
          mesh.cls[triangle] == kClassWall) {
        const float along = p.x() * -n.y() + p.y() * n.x();
        const float storey = Frac((p.z() - float(city.buildings[obj].base_z)) / 3.6f);
        if (storey > 0.3f && storey < 0.8f && Frac(along / 3.0f) > 0.2f && Frac(along / 3.0f) < 0.75f &&
            p.z() > float(city.buildings[obj].base_z) + 2.0f)
          return {0.08f, 1.0f, false};  // glass
      }
      return {a, 0.0f, false};
    }
    case kStack: {
      // Red-and-white aviation bands over the top 30 m, in grey.
      const float top = p.z();
      if (base > 0.3f && obj < city.stacks.size()) {
        const Stack& st = city.stacks[obj];
        const float from_top = float(st.base_z + st.height) - top;
        if (from_top < 30.0f && from_top > 0.1f) return {Frac(from_top / 10.0f) < 0.5f ? 0.7f : 0.2f, 0.0f, false};
      }
      return {base * (1.0f + 0.05f * Fbm(s ^ 0x121u, p.z() / 2.0f, p.x() + p.y(), 2)), 0.0f, false};
    }
    case kStands: {
      // Rows of seats.
      const float r = std::hypot((p.x() - float(city.stadium->centre.x())) / float(city.stadium->outer_a),
                                 (p.y() - float(city.stadium->centre.y())) / float(city.stadium->outer_b));
      const float seats = Frac(r * 120.0f) < 0.5f ? 0.22f : 0.34f;
      return {seats * (1.0f + 0.2f * Fbm(s ^ 0x131u, p.x() / 6.0f, p.y() / 6.0f, 2)), 0.0f, false};
    }
    case kTree:
      return {base * (1.0f + 0.45f * Fbm(s ^ 0x141u ^ obj, p.x() / 0.9f + p.z(), p.y() / 0.9f - p.z(), 3)), 0.0f, true};
    case kVehicle:  // painted roofs and bonnets glint, some paints more than others
      return {base, n.z() > 0.9f ? 0.3f + 0.7f * float(UnitFromBits(Hash(obj, 0x61217ULL))) : 0.0f, false};
    case kPerson:
      return {base, 0.0f, false};
    case kConstruction:
      return {base * (1.0f + 0.25f * Fbm(s ^ 0x151u, p.x() / 1.5f + p.z(), p.y() / 1.5f, 3)) *
                  (Frac(p.z() / 3.5f) < 0.12f ? 0.6f : 1.0f),
              0.0f, false};
    case kRoofUnit:
      if (n.z() > 0.9f && obj < city.roof_units.size() && city.roof_units[obj].windows) return {base, 1.0f, false};
      return {base * (1.0f + 0.05f * Fbm(s ^ 0x161u, p.x() / 0.5f, p.y() / 0.5f, 2)), 0.0f, false};
    default:
      return {base, 0.0f, false};
  }
}

}  // namespace

SurfaceLook SurfaceAt(const City& city, const SceneMesh& mesh, std::uint32_t triangle, const Eigen::Vector3f& p,
                      const Eigen::Vector3f& n) {
  SurfaceLook look = MaterialLook(city, mesh, triangle, p, n);
  if (mesh.material[triangle] != kTerrain) look.cls = mesh.cls[triangle];
  return look;
}

}  // namespace wami::sim

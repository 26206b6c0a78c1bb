#include "wami/simulate/movers.h"

#include <algorithm>
#include <cmath>

#include "wami/simulate/random.h"

namespace wami::sim {

namespace {

struct Graph {
  int n = 0;  // nodes per side: n x n
  std::vector<bool> node;
  std::vector<Eigen::Vector2d> position;
  bool Has(int i, int j) const { return i >= 0 && j >= 0 && i < n && j < n && node[i + j * n]; }
};

Graph RoadGraph(const City& city) {
  Graph g;
  g.n = int(city.road_lines.size());
  g.node.assign(std::size_t(g.n) * g.n, true);
  g.position.resize(g.node.size());
  for (int j = 0; j < g.n; ++j)
    for (int i = 0; i < g.n; ++i) {
      g.position[i + j * g.n] = Eigen::Vector2d(city.road_lines[i], city.road_lines[j]);
      if (city.stadium && city.stadium->area.contains(g.position[i + j * g.n])) g.node[i + j * g.n] = false;
    }
  return g;
}

bool EdgeOk(const City& city, const Graph& g, int a, int b) {
  if (!g.node[a] || !g.node[b]) return false;
  const Eigen::Vector2d mid = 0.5 * (g.position[a] + g.position[b]);
  return !(city.stadium && city.stadium->area.contains(mid));
}

std::vector<int> Neighbours(const City& city, const Graph& g, int k) {
  std::vector<int> out;
  const int i = k % g.n, j = k / g.n;
  const int di[4] = {1, -1, 0, 0}, dj[4] = {0, 0, 1, -1};
  for (int d = 0; d < 4; ++d)
    if (g.Has(i + di[d], j + dj[d]) && EdgeOk(city, g, k, (i + di[d]) + (j + dj[d]) * g.n))
      out.push_back((i + di[d]) + (j + dj[d]) * g.n);
  return out;
}

// A route as a polyline with optional stops (arc length of the stop, dwell time).
struct Route {
  std::vector<Eigen::Vector2d> points;
  std::vector<double> arc;  // cumulative length at each point
  struct Stop {
    double s, dwell;
  };
  std::vector<Stop> stops;

  double Length() const { return arc.empty() ? 0 : arc.back(); }
  Eigen::Vector2d At(double s) const {
    s = std::clamp(s, 0.0, Length());
    const auto it = std::upper_bound(arc.begin(), arc.end(), s);
    const std::size_t k = std::min<std::size_t>(std::max<std::ptrdiff_t>(it - arc.begin(), 1), points.size() - 1);
    const double seg = arc[k] - arc[k - 1];
    const double t = seg > 0 ? (s - arc[k - 1]) / seg : 0;
    return points[k - 1] + t * (points[k] - points[k - 1]);
  }
};

Route MakeRoute(const City& city, const Graph& g, Rng& rng, double min_length, double lateral, double inset,
                double stop_probability, double dwell_lo, double dwell_hi) {
  Route r;
  std::vector<int> starts;
  for (int k = 0; k < int(g.node.size()); ++k)
    if (g.node[k] && !Neighbours(city, g, k).empty()) starts.push_back(k);
  if (starts.empty()) return r;
  int prev = -1, cur = starts[rng.UniformInt(0, int(starts.size()) - 1)];
  double length = 0;
  auto add = [&](const Eigen::Vector2d& p) {
    if (!r.points.empty()) length += (p - r.points.back()).norm();
    r.points.push_back(p);
    r.arc.push_back(length);
  };
  while (length < min_length && r.points.size() < 100000) {
    std::vector<int> next = Neighbours(city, g, cur);
    if (next.size() > 1 && prev >= 0) next.erase(std::remove(next.begin(), next.end(), prev), next.end());
    // Straight on is twice as likely as a turn.
    std::vector<double> weight(next.size(), 1.0);
    if (prev >= 0)
      for (std::size_t k = 0; k < next.size(); ++k)
        if ((g.position[next[k]] - g.position[cur]).normalized().dot((g.position[cur] - g.position[prev]).normalized()) > 0.9)
          weight[k] = 2.0;
    double total = 0;
    for (double w : weight) total += w;
    double u = rng.Uniform() * total;
    std::size_t pick = 0;
    while (pick + 1 < next.size() && u > weight[pick]) u -= weight[pick++];
    const int to = next[pick];
    const Eigen::Vector2d a = g.position[cur], b = g.position[to];
    const Eigen::Vector2d d = (b - a).normalized();
    const Eigen::Vector2d right(d.y(), -d.x());
    add(a + inset * d + lateral * right);
    add(b - inset * d + lateral * right);
    if (rng.Bernoulli(stop_probability)) r.stops.push_back({length, rng.Uniform(dwell_lo, dwell_hi)});
    prev = cur;
    cur = to;
  }
  return r;
}

// Arc length s(t) and speed at each time, with acceleration limits, stops and dwell.
void Drive(const Route& route, double cruise, double accel, double decel, double s0,
           const std::vector<double>& times, std::vector<double>* s_out, std::vector<double>* v_out) {
  double s = s0, v = cruise, t = 0, dwell = 0;
  std::size_t next_stop = 0;
  while (next_stop < route.stops.size() && route.stops[next_stop].s < s) ++next_stop;
  constexpr double kStep = 0.05;
  for (double target_t : times) {
    while (t < target_t - 1e-12) {
      const double dt = std::min(kStep, target_t - t);
      if (dwell > 0) {
        v = 0;
        dwell -= dt;
        if (dwell <= 0) ++next_stop;
      } else {
        const double to_stop = next_stop < route.stops.size() ? route.stops[next_stop].s - s : 1e300;
        if (to_stop <= 0.05) {
          s = std::max(s, route.stops[next_stop].s);
          v = 0;
          dwell = route.stops[next_stop].dwell;
        } else if (to_stop <= v * v / (2 * decel) + v * dt) {
          v = std::max(0.3, v - decel * dt);
          s += std::min(v * dt, to_stop);
        } else {
          v = std::min(cruise, v + accel * dt);
          s += v * dt;
        }
      }
      t += dt;
      if (s > route.Length()) s = route.Length(), v = 0;
    }
    s_out->push_back(s);
    v_out->push_back(v);
  }
}

float VehicleAlbedo(Rng& rng) {
  static const float kPalette[] = {0.04f, 0.08f, 0.15f, 0.25f, 0.35f, 0.5f, 0.62f, 0.78f, 0.85f};
  return kPalette[rng.UniformInt(0, 8)] * float(rng.Uniform(0.9, 1.1));
}

}  // namespace

const char* MoverClassName(MoverClass c) { return c == MoverClass::kVehicle ? "vehicle" : "dismount"; }

namespace {
std::vector<Mover> DrawMovers(const City& city, const SimMoverOptions& options, const std::vector<double>& times_s,
                              Rng rng) {
  const Graph graph = RoadGraph(city);
  const double duration = times_s.empty() ? 0 : times_s.back();
  const double rw = city.options.road_width_m, sw = city.options.sidewalk_width_m;
  std::vector<Mover> movers;
  auto states_from = [&](const Route& route, const std::vector<double>& s, const std::vector<double>& v, double span) {
    std::vector<MoverState> states;
    for (std::size_t k = 0; k < s.size(); ++k) {
      MoverState st;
      st.xy = route.At(s[k]);
      const Eigen::Vector2d d = route.At(s[k] + span) - route.At(s[k] - span);
      st.heading = d.norm() > 1e-6 ? std::atan2(d.y(), d.x()) : (states.empty() ? 0.0 : states.back().heading);
      st.speed = v[k];
      states.push_back(st);
    }
    return states;
  };
  for (int k = 0; k < options.vehicles; ++k) {
    Mover m;
    m.id = int(movers.size());
    m.cls = MoverClass::kVehicle;
    const bool van = rng.Bernoulli(0.1);
    m.length = van ? rng.Uniform(5.5, 6.5) : rng.Uniform(4.1, 4.9);
    m.width = van ? rng.Uniform(2.0, 2.3) : rng.Uniform(1.7, 1.9);
    m.height = van ? rng.Uniform(2.2, 2.6) : rng.Uniform(1.4, 1.6);
    m.albedo = VehicleAlbedo(rng);
    const double cruise = rng.Uniform(options.vehicle_min_speed_mps, options.vehicle_max_speed_mps);
    const Route route = MakeRoute(city, graph, rng, cruise * duration + 300, 0.25 * rw, 0.5 * rw + 1.0,
                                  options.stop_probability, 3.0, 15.0);
    if (route.points.size() < 2) break;
    std::vector<double> s, v;
    Drive(route, cruise, 2.0, 3.0, rng.Uniform(0, std::min(100.0, 0.5 * route.Length())), times_s, &s, &v);
    m.states = states_from(route, s, v, 0.5 * m.length);
    movers.push_back(std::move(m));
  }
  // Parked vehicles in randomly chosen stalls.
  std::vector<int> order(city.stalls.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = int(k);
  for (std::size_t k = order.size(); k > 1; --k) std::swap(order[k - 1], order[rng.UniformInt(0, int(k) - 1)]);
  for (int k = 0; k < std::min<int>(options.parked, int(order.size())); ++k) {
    const ParkingStall& stall = city.stalls[order[k]];
    Mover m;
    m.id = int(movers.size());
    m.cls = MoverClass::kVehicle;
    m.parked = true;
    m.length = rng.Uniform(4.1, 4.9);
    m.width = rng.Uniform(1.7, 1.9);
    m.height = rng.Uniform(1.4, 1.6);
    m.albedo = VehicleAlbedo(rng);
    MoverState st;
    st.xy = stall.centre + Eigen::Vector2d(rng.Normal(0.1), rng.Normal(0.2));
    st.heading = stall.heading + rng.Normal(0.03) + (rng.Bernoulli(0.3) ? 3.14159265358979 : 0.0);
    m.states = {st};
    movers.push_back(std::move(m));
  }
  for (int k = 0; k < options.dismounts; ++k) {
    Mover m;
    m.id = int(movers.size());
    m.cls = MoverClass::kDismount;
    m.length = rng.Uniform(0.4, 0.6);
    m.width = rng.Uniform(0.4, 0.6);
    m.height = rng.Uniform(1.6, 1.9);
    m.albedo = float(rng.Uniform(0.12, 0.55));
    const double cruise = rng.Uniform(options.dismount_min_speed_mps, options.dismount_max_speed_mps);
    const Route route = MakeRoute(city, graph, rng, cruise * duration + 100, 0.5 * rw + 0.5 * sw, 0.5 * rw + 0.5 * sw,
                                  0.15, 5.0, 30.0);
    if (route.points.size() < 2) break;
    std::vector<double> s, v;
    Drive(route, cruise, 1.0, 1.5, rng.Uniform(0, std::min(60.0, 0.5 * route.Length())), times_s, &s, &v);
    m.states = states_from(route, s, v, 0.5);
    movers.push_back(std::move(m));
  }
  return movers;
}
}  // namespace

std::vector<Mover> SimulateMovers(const City& city, const SimMoverOptions& options, const std::vector<double>& times_s,
                                  std::uint64_t seed) {
  options.Check();
  std::vector<Mover> movers = DrawMovers(city, options, times_s, Rng(seed).Fork(0x30e7));
  if (options.traffic_seed == 0) return movers;
  // Another pass over the same scene: the parked cars of the collection's seed, the traffic of its own.
  const std::vector<Mover> traffic = DrawMovers(city, options, times_s, Rng(options.traffic_seed).Fork(0x7aff1c));
  std::vector<Mover> out;
  for (const Mover& m : traffic)
    if (!m.parked && m.cls == MoverClass::kVehicle) out.push_back(m);
  for (const Mover& m : movers)
    if (m.parked) out.push_back(m);
  for (const Mover& m : traffic)
    if (m.cls == MoverClass::kDismount) out.push_back(m);
  for (std::size_t k = 0; k < out.size(); ++k) out[k].id = int(k);
  return out;
}

void AddMoverGeometry(const City& city, const Mover& mover, const MoverState& st, SceneMesh* mesh) {
  const double z0 = city.TerrainHeight(st.xy.x(), st.xy.y());
  const std::uint32_t id = std::uint32_t(mover.id);
  if (mover.cls == MoverClass::kDismount) {
    mesh->AddBox(st.xy, Eigen::Vector2d(0.5 * mover.length, 0.5 * mover.width), st.heading, z0 - 0.1, z0 + mover.height,
                 kPerson, kClassPerson, mover.albedo, id, kPerson, kClassPerson, std::min(0.6f, mover.albedo * 1.3f));
    return;
  }
  // Body and cabin; the cabin roof is painted metal (glints).
  const double body = 0.55 * mover.height;
  mesh->AddBox(st.xy, Eigen::Vector2d(0.5 * mover.length, 0.5 * mover.width), st.heading, z0 - 0.1, z0 + body,
               kVehicle, kClassVehicle, mover.albedo * 0.9f, id, kVehicle, kClassVehicle, mover.albedo);
  const Eigen::Vector2d dir(std::cos(st.heading), std::sin(st.heading));
  mesh->AddBox(st.xy - 0.08 * mover.length * dir, Eigen::Vector2d(0.3 * mover.length, 0.46 * mover.width), st.heading,
               z0 + body - 0.01, z0 + mover.height, kVehicle, kClassVehicle, 0.12f, id, kVehicle, kClassVehicle,
               mover.albedo);
}

Eigen::Vector3d MoverCentre(const City& city, const Mover& mover, const MoverState& st) {
  return {st.xy.x(), st.xy.y(), city.TerrainHeight(st.xy.x(), st.xy.y()) + 0.5 * mover.height};
}

}  // namespace wami::sim

// Vehicles and people: routes on the road graph, speed profiles with stops, parked vehicles, and their
// geometry at each frame. World frame (city.h); headings in radians counter-clockwise from east.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "wami/simulate/city.h"
#include "wami/simulate/sim_options.h"

namespace wami::sim {

enum class MoverClass { kVehicle, kDismount };
const char* MoverClassName(MoverClass c);

struct MoverState {
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();  // footprint centre
  double heading = 0;                            // radians, counter-clockwise from east
  double speed = 0;                              // m/s
};

struct Mover {
  int id = 0;
  MoverClass cls = MoverClass::kVehicle;
  bool parked = false;            // never moves (part of the static imagery-epoch scene)
  double length = 4.5, width = 1.8, height = 1.5;  // metres
  float albedo = 0.4f;
  std::vector<MoverState> states;  // one per frame (parked: one, repeated)

  const MoverState& At(std::size_t frame) const { return states[parked ? 0 : frame]; }
};

// `times_s`: frame times relative to the first frame. Deterministic in `seed`; with
// `options.traffic_seed` the moving vehicles and walkers come from that seed instead (ids renumbered:
// vehicles, parked, walkers), and the parked cars stay those of `seed`.
std::vector<Mover> SimulateMovers(const City& city, const SimMoverOptions& options, const std::vector<double>& times_s,
                                  std::uint64_t seed);

// Adds the mover's triangles (material kVehicle / kPerson, object = mover id) standing on the terrain.
void AddMoverGeometry(const City& city, const Mover& mover, const MoverState& state, SceneMesh* mesh);
// Centre of the mover's bounding box in the world frame.
Eigen::Vector3d MoverCentre(const City& city, const Mover& mover, const MoverState& state);

}  // namespace wami::sim

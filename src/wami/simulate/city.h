// The synthetic city: layout (roads, blocks, buildings, stacks, stadium, trees, parking), terrain, the
// appearance of every surface, and its triangle mesh for one epoch.
//
// Frame: the dataset's world frame (projected CRS minus the dataset origin): x east, y north, z up
// (ellipsoidal height), metres. The scene centre is at (0, 0).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "wami/simulate/sim_options.h"

namespace wami::sim {

// The imagery epoch (frames, truth) and the LIDAR epoch (reference LIDAR): the construction site differs.
enum class Epoch { kImagery, kLidar };

// Triangle materials: how SurfaceAt computes albedo and glint.
enum Material : std::uint8_t {
  kTerrain = 0, kRoof, kWall, kStack, kStands, kTree, kVehicle, kPerson, kConstruction, kRoofUnit, kMaterialCount
};

// Truth surface classes (class raster, the mesh's "class" vertex scalar). docs/simulator.md lists them.
enum SurfaceClass : std::uint8_t {
  kClassNone = 0, kClassBareGround = 1, kClassPaved = 2, kClassRoofTextured = 3, kClassRoofUniform = 4,
  kClassWall = 5, kClassTree = 6, kClassStack = 7, kClassStadium = 8, kClassVehicle = 9, kClassPerson = 10,
  kClassConstruction = 11
};
const char* SurfaceClassName(int cls);

enum class BlockKind { kBuildings, kParking, kPark, kIndustrial, kStadium, kConstruction };

struct Block {
  int i = 0, j = 0;  // column (east) and row (north) in the block grid
  BlockKind kind = BlockKind::kBuildings;
  Eigen::AlignedBox2d inner;  // inside the sidewalks
  bool plaza = false;         // paved rather than lawn around its buildings
};

struct Building {
  std::uint32_t id = 0;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  Eigen::Vector2d half = Eigen::Vector2d::Ones();  // half extents along its own axes
  double angle = 0;          // radians, counter-clockwise from east
  double base_z = 0;         // lowest ground under it (walls start a metre lower)
  double height = 10;        // eaves above base_z
  double ridge = 0;          // gable height above the eaves; 0 = flat roof
  bool uniform_roof = false; // no texture at all
  bool windows = false;      // rows of glass windows; on a roof unit: a glass skylight (glints)
  float roof_albedo = 0.4f, wall_albedo = 0.3f;
};

struct Stack {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double radius = 2.5, base_z = 0, height = 100;
};

struct Tree {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double radius = 3, crown_z = 8;  // crown centre height (absolute)
  std::uint32_t seed = 0;
};

struct ParkingStall {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double heading = 0;  // radians, counter-clockwise from east
};

struct Stadium {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double outer_a = 80, outer_b = 70;  // semi-axes (east, north) of the rim
  double inner_a = 50, inner_b = 40;  // semi-axes of the field
  double floor_z = 0, height = 22;
  Eigen::AlignedBox2d area;           // the 2 x 2 block region it replaces
};

struct City {
  SimSceneOptions options;
  std::uint32_t seed = 0;
  double half = 250;    // half the built-up square
  double extent = 600;  // half the whole terrain square
  std::vector<double> road_lines;  // centre-line coordinates, the same for x (north-south roads) and y
  int blocks_per_side = 0;
  std::vector<Block> blocks;       // blocks_per_side^2, index i + j * blocks_per_side
  std::vector<Building> buildings;
  std::vector<Building> roof_units;  // small boxes on textured roofs (HVAC), drawn as buildings
  std::vector<Stack> stacks;
  std::vector<Tree> trees;
  std::vector<ParkingStall> stalls;
  std::optional<Stadium> stadium;
  std::optional<Eigen::AlignedBox2d> construction;  // the construction block's inner box

  double TerrainHeight(double x, double y) const;  // smooth, analytic
  const Block* BlockAt(double x, double y) const;  // nullptr on roads, sidewalks and outside
  // Whether (x, y) lies on a carriageway / a sidewalk of the road grid.
  bool OnRoad(double x, double y) const;
  bool OnSidewalk(double x, double y) const;

  struct GroundLook {
    float albedo;
    SurfaceClass cls;
    bool vegetation;
  };
  GroundLook Ground(float x, float y) const;
};

City GenerateCity(const SimSceneOptions& options, std::uint64_t seed);

// Triangles with their appearance. Vertices in the world frame (float32 is plenty near the origin).
struct SceneMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<std::uint32_t, 3>> triangles;  // counter-clockwise seen from outside
  std::vector<std::uint8_t> material;                   // per triangle
  std::vector<std::uint8_t> cls;                        // per triangle, SurfaceClass
  std::vector<float> albedo;                            // per triangle base albedo
  std::vector<std::uint32_t> object;                    // per triangle: building index, vehicle id, ...

  std::size_t size() const { return triangles.size(); }
  void AddTriangle(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c, Material m,
                   SurfaceClass k, float albedo, std::uint32_t object);
  void AddQuad(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c, const Eigen::Vector3f& d,
               Material m, SurfaceClass k, float albedo, std::uint32_t object);
  // An oriented box on the ground: footprint centre, half extents, angle (counter-clockwise from east),
  // z from z0 to z1. Five faces (no bottom).
  void AddBox(const Eigen::Vector2d& centre, const Eigen::Vector2d& half, double angle, double z0, double z1,
              Material m, SurfaceClass k, float albedo, std::uint32_t object, Material top_material,
              SurfaceClass top_cls, float top_albedo);
};

// The static scene of an epoch: terrain, buildings, stacks, stadium, trees, construction.
SceneMesh BuildStaticMesh(const City& city, Epoch epoch);

// What a surface point looks like.
struct SurfaceLook {
  float albedo = 0;
  float specular = 0;  // 0 = matte; 1 = glass / car roof (glints)
  bool vegetation = false;
  std::uint8_t cls = kClassNone;  // SurfaceClass of the point (terrain: from the ground layout)
};
SurfaceLook SurfaceAt(const City& city, const SceneMesh& mesh, std::uint32_t triangle, const Eigen::Vector3f& p,
                      const Eigen::Vector3f& normal);

}  // namespace wami::sim

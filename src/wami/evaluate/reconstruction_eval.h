// Accuracy of a reconstruction against simulator truth (evaluation only: no estimating stage uses it).
//
// - LIDAR-like truth points: first surface hits of vertical rays on the truth mesh at `post_spacing_m`
//   (no wall returns, as a real LIDAR), inside the reconstruction's footprint; their closest-point
//   distance to the reconstructed mesh (what CloudCompare's cloud-to-mesh distance reports), overall and
//   per surface class of the truth mesh.
// - Wall points: uniform samples on truth wall triangles, distance to the mesh.
// - Per pixel of each depth map: the true depth (ray cast on the truth mesh) against the posterior:
//   height error of the mode, and how often the truth falls inside the predicted 90 % intervals
//   (depth interval [lo, hi], LE90 vertical, CE90 horizontal), which is the uncertainty's calibration.
// World frame: the dataset's (CRS - origin), metres.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "wami/raycast/ray_scene.h"
#include "wami/reconstruct/depth_filter.h"
#include "wami/reconstruct/surface.h"
#include "wami/scene/point_cloud.h"

namespace wami {

struct DistanceStats {
  std::size_t count = 0;
  double median = 0, mean = 0, rms = 0, p90 = 0, max = 0;
  double within_0_5m = 0, within_1m = 0;  // fractions
  nlohmann::ordered_json ToJson() const;
};
DistanceStats Summarise(std::vector<float> distances);

struct TruthSurface {
  TriangleMesh mesh;                 // world frame
  std::vector<std::uint8_t> face_class;  // per face (simulator class codes, docs/simulator.md)
};
// Reads truth/mesh.ply of a simulated collection into the world frame (minus `origin`).
TruthSurface ReadTruthSurface(const std::filesystem::path& mesh_ply, const Eigen::Vector3d& origin);

struct MeshAccuracy {
  DistanceStats all;                           // LIDAR-like points
  DistanceStats measured_cells, filled_cells;  // the same, split by the mesh cell: own points / hole-filled
  std::map<std::string, DistanceStats> by_class;  // "ground", "paved", "roof", "uniform_roof", "wall", ...
  nlohmann::ordered_json ToJson() const;
};
MeshAccuracy EvaluateMesh(const TriangleMesh& reconstructed, const HeightGrid& footprint, const TruthSurface& truth,
                          double post_spacing_m = 2.1336);

struct DepthAccuracy {
  std::size_t pixels = 0;                 // pixels with an estimate and a truth hit
  DistanceStats height_error;             // |height of the mode - true height| along the ray, m
  double inside_depth_interval = 0;       // fraction of true depths within [depth_lo, depth_hi]
  double inside_le90 = 0;                 // fraction with |dz| <= le90
  double inside_ce90 = 0;                 // fraction with horizontal error <= ce90
  nlohmann::ordered_json ToJson() const;
};
// `stride` subsamples the pixels. Only pixels passing `keep` (if given) count.
DepthAccuracy EvaluateDepthMap(const DepthMap& map, const RayScene& truth, int stride = 2);

const char* SurfaceClassName(int code);

}  // namespace wami

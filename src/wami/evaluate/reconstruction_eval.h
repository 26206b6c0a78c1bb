// Accuracy of a reconstruction against simulator truth (evaluation only: no estimating stage uses it).
//
// - LIDAR-like truth points: first surface hits of vertical rays on the truth mesh at `post_spacing_m`
//   (no wall returns, as a real LIDAR), inside the reconstruction's footprint; their closest-point
//   distance to the reconstructed mesh (what CloudCompare's cloud-to-mesh distance reports), overall and
//   per surface class of the truth mesh.
// - Wall points: uniform samples on truth wall triangles, distance to the mesh.
// - The DEM's uncertainty raster against the same posts: how often |DEM height at the post - true
//   height| <= the DEM's LE90 there (the calibration a user of dem.tif + dem_le90.tif relies on).
// - Per pixel of each depth map: the true depth (ray cast on the truth mesh) against the posterior:
//   height error of the mode, and how often the truth falls inside the predicted 90 % intervals
//   (depth interval [lo, hi], LE90 vertical, CE90 horizontal), which is the uncertainty's calibration.
// World frame: the dataset's (CRS - origin), metres.
#pragma once

#include <array>
#include <limits>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "wami/geometry/rigid3.h"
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
  // Share of the posts whose true height lies within the DEM cell's LE90 of its height (ideal 0.9):
  // over all posts with a DEM LE90, over those in measured cells, over those in hole-filled cells.
  double inside_dem_le90 = 0, inside_dem_le90_measured = 0, inside_dem_le90_filled = 0;
  nlohmann::ordered_json ToJson() const;
};
// One LIDAR-like post, for error maps.
struct MeshPost {
  float x = 0, y = 0, truth_z = 0;  // world frame
  float distance_m = 0;             // to the reconstructed mesh
  float dem_z = 0, dem_le90 = 0;    // the DEM cell holding the post (le90 NaN where it has none)
  std::uint8_t surface_class = 0;   // the truth's class code
  bool hole_filled = false;         // the DEM cell has no points of its own
};
// `posts` (optional) receives every scored post.
MeshAccuracy EvaluateMesh(const TriangleMesh& reconstructed, const HeightGrid& footprint, const TruthSurface& truth,
                          double post_spacing_m = 2.1336, std::vector<MeshPost>* posts = nullptr);

struct DepthAccuracy {
  std::size_t pixels = 0;                 // pixels with an estimate and a truth hit
  DistanceStats height_error;             // |height of the mode - true height| along the ray, m
  double inside_depth_interval = 0;       // fraction of true depths within [depth_lo, depth_hi]
  double inside_le90 = 0;                 // fraction with |dz| <= le90
  double inside_ce90 = 0;                 // fraction with horizontal error <= ce90
  std::array<double, 6> gaussian_coverage{};  // at kCoverageLevels: fraction with |depth error| <= z * depth_std
  double median_normalised_error = 0;     // median |depth error| / depth_std (0.674 when calibrated)
  // Calibration against sharpness: pixels binned by their predicted LE90.
  struct Le90Bin {
    double lo_m = 0, hi_m = 0;           // predicted LE90 range
    std::size_t pixels = 0;
    double p90_error_m = 0;              // observed 90th percentile of |height error| (ideal: within the range)
    double inside_le90 = 0;              // share with |height error| <= its LE90 (ideal: 0.9)
  };
  std::vector<Le90Bin> by_le90;
  nlohmann::ordered_json ToJson() const;
};
// Nominal coverages of DepthAccuracy::gaussian_coverage.
extern const std::array<double, 6> kCoverageLevels;
// `stride` subsamples the pixels; EvaluateDepthMaps pools the pixels of every map.
DepthAccuracy EvaluateDepthMap(const DepthMap& map, const RayScene& truth, int stride = 2);
// Only pixels with LE90 <= `max_le90_m` count (the fusion's cut keeps those).
DepthAccuracy EvaluateDepthMaps(const std::vector<const DepthMap*>& maps, const RayScene& truth, int stride = 2,
                                double max_le90_m = std::numeric_limits<double>::infinity());

// Reliability picture: observed against nominal coverage (the diagonal is perfect calibration), with the
// posterior's 90 % quantile, LE90 and CE90 intervals marked.
// `confident` (optional) is drawn as a second curve.
cv::Mat CalibrationPicture(const DepthAccuracy& accuracy, const DepthAccuracy* confident, const std::string& title);

// The map seen in another world frame (e.g. a georegistration's reference_from_model, in the world
// frame): the camera moves with the similarity and every depth and error scales with it.
DepthMap MoveDepthMap(const DepthMap& map, const Sim3d& new_from_old);

// The uncertainty's calibration of a run: every depth map in `depth_dir` (reconstruct's depth/, see
// reconstruct/depth_map_io.h) against the truth mesh (a simulator's truth/mesh.ply, CRS coordinates),
// optionally moved first by a georegistration (reference_from_model, CRS units) so that a calibration's
// datum error does not count as depth error. Throws wami::FileError for a folder without maps, maps of
// different world origins, or a CRS mismatch.
struct UncertaintyCalibration {
  DepthAccuracy pooled;
  DepthAccuracy confident;  // the pixels with LE90 <= confident_le90_m
  double confident_le90_m = 0;
  std::vector<std::pair<std::int64_t, DepthAccuracy>> per_map;  // frame id, accuracy
  bool georegistered = false;
  nlohmann::ordered_json ToJson() const;
};
UncertaintyCalibration EvaluateUncertainty(const std::filesystem::path& depth_dir, const std::filesystem::path& truth_mesh,
                                           const std::optional<Sim3d>& reference_from_model, int stride = 2,
                                           double confident_le90_m = 3.0);

const char* SurfaceClassName(int code);

}  // namespace wami

// `wami evaluate`: LIDAR-to-mesh accuracy (paper section 3, Figure 5).
//
// For every LIDAR point, its minimum distance to the mesh: exact point-to-triangle through Embree's BVH
// point query, or the paper's approximation (the facet of the three nearest mesh vertices, through a
// nanoflann k-d tree), and its signed vertical difference (LIDAR minus the mesh's highest surface below
// or above it). Statistics, a histogram (CSV and picture, axes labelled) and an error map (GeoTIFF and
// picture). Inputs in one CRS (units converted to metres with its unit); inside, a local frame about the
// mesh's centre so that float32 keeps well under a millimetre.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "wami/scene/point_cloud.h"
#include "wami/scene/raster.h"

namespace wami {

struct LidarToMeshOptions {
  std::string method = "exact";    // exact (point-to-triangle, BVH) or three_nearest (the paper's facet of the 3 nearest vertices)
  double max_distance_m = 50;      // points farther than this from the mesh are counted apart (outside)
  bool footprint_only = true;      // only points whose vertical line meets the mesh (the model's footprint)
  double histogram_bin_m = 0.1;    // histogram bin width
  double histogram_max_m = 5;      // histogram range [0, max); beyond goes to the last bin
  double error_map_cell_m = 2;     // error map cell size (median distance of the points in a cell)
  template <class V>
  void VisitFields(V& v) {
    v("method", method, "exact (BVH point-to-triangle) or three_nearest (the paper's approximation)");
    v("max_distance_m", max_distance_m, "points farther than this from the mesh count as outside, m");
    v("footprint_only", footprint_only, "only points whose vertical line meets the mesh");
    v("histogram_bin_m", histogram_bin_m, "histogram bin width, m");
    v("histogram_max_m", histogram_max_m, "histogram range, m (beyond: last bin)");
    v("error_map_cell_m", error_map_cell_m, "error map cell size, m");
  }
  void Check() const;
};

struct DistanceSummary {
  std::size_t count = 0;
  double mean = 0, median = 0, rmse = 0, p16 = 0, p50 = 0, p84 = 0, p90 = 0, p95 = 0, max = 0;
  nlohmann::ordered_json ToJson() const;
};
DistanceSummary SummariseDistances(std::vector<double> values);

struct LidarToMeshResult {
  std::string method;
  std::size_t lidar_points = 0, evaluated = 0, outside_footprint = 0, beyond_max = 0;
  DistanceSummary distance;          // unsigned minimum distance, m
  DistanceSummary vertical;          // signed vertical difference (LIDAR - mesh), m: its statistics
  DistanceSummary vertical_abs;      // |vertical difference|
  std::map<std::string, DistanceSummary> by_class;  // distance per ASPRS class of the LIDAR ("ground", "building", ...)
  std::vector<double> histogram_edges;   // bin edges, m
  std::vector<std::size_t> histogram;    // counts per bin
  Raster error_map;                  // median distance per cell (float32, NaN nodata), CRS units
  std::vector<std::uint32_t> indices;  // the evaluated LIDAR points, in cloud order
  std::vector<float> distances;        // their distances, m
  std::vector<float> dz;               // their vertical differences, m (NaN where the vertical misses the mesh)
  double seconds = 0, points_per_second = 0;
  nlohmann::ordered_json ToJson() const;
};

// Name of an ASPRS LAS classification code ("ground", "building", "high_vegetation", ..., "class_N").
std::string AsprsClassName(int code);

// Throws wami::Error for an empty mesh or cloud, or mismatched CRSs.
LidarToMeshResult LidarToMesh(const LidarToMeshOptions& options, const TriangleMesh& mesh, const PointCloud& lidar, int threads = 0);

// Histogram picture (bars, labelled axes, mean and median marked), like the paper's Figure 5.
cv::Mat HistogramPicture(const LidarToMeshResult& result, const std::string& title);
// Error map picture: Turbo colours from 0 to `max_m`, a colour bar and a caption.
cv::Mat ErrorMapPicture(const Raster& map, double max_m, const std::string& title);

// `wami evaluate`: with a mesh and a LIDAR, writes histogram.csv, histogram.png, error_map.tif,
// error_map.png and lidar_distances.las (the evaluated points with extra-bytes fields "distance" and
// "dz", metres); with cameras and the simulator's truth cameras, their accuracy (camera_eval.h, points
// from the truth mesh beside the truth file); with a DEM and the true DSM, dem_error.tif/png and
// statistics per class (dem_eval.h); with reconstruct's depth maps and the truth mesh, how often the
// truth falls in their predicted intervals (uncertainty_calibration.png); with the unregistered model, a
// transform and the true DSM, the georegistration's error (georegister_eval.h); with a detect folder and
// the simulator's movers, the detection scores (detection_eval.h); evaluate_report.json last.
struct EvaluateRequest {
  std::filesystem::path mesh, lidar;             // LIDAR-to-mesh, when both are given
  std::filesystem::path cameras, truth_cameras;  // cameras against truth, when both are given
  std::filesystem::path registered_cameras;      // with both: the georegistered ones (cameras_registered.json) scored the same way
  std::filesystem::path dataset;                 // with cameras: their centres against the dataset's GPS
  std::filesystem::path dem, truth_dsm;          // DEM against the true DSM, when both are given
  std::filesystem::path truth_classes;           // optional: surface classes on the true DSM's grid
  std::filesystem::path depth_maps, truth_mesh;  // the uncertainty's calibration: reconstruct's depth/ against the truth mesh
  std::filesystem::path transform;               // optional: transform.json (wami georegister) applied to the DEM and depth maps
  std::filesystem::path model;                   // the unregistered model: scores `transform` against `truth_dsm`
  std::filesystem::path detections, truth_movers;  // wami detect's folder against the simulator's truth/movers.csv
  bool score_nearest_first = false;                // detections: nearest pairs first over all movers (DetectionScoreOptions::targets_first off)
  std::filesystem::path out;
  int threads = 0;
};
nlohmann::ordered_json RunEvaluate(const LidarToMeshOptions& options, const EvaluateRequest& request);

}  // namespace wami

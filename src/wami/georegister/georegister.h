// `wami georegister`: 3D-to-3D registration of a reconstructed model (cloud or mesh) to LIDAR (paper
// section 3, then a 7-DOF refinement beyond it), and 3D-to-2D registration of the model's true ortho
// to a reference orthophoto.
//
// Inputs in their files' CRS units (UTM metres, US feet, ...); inside, a local frame in metres about a
// pivot near the overlap's centre. The result maps model coordinates to reference coordinates:
//   p_ref = ref_from_model * p_model   (Sim3d, CRS units),
// also stated about the pivot: p_ref = pivot + t + s R (p_model - pivot). Outputs (docs/georegister.md):
// transform.json, georegister_report.json, the registered model and cameras, grids and pictures.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/georegister/align.h"
#include "wami/georegister/altitude_grid.h"
#include "wami/scene/point_cloud.h"
#include "wami/scene/raster.h"

namespace wami {

struct GeoregisterOptions {
  double grid_spacing_m = 1.0;     // dUtm: Easting-Northing cell size
  double dist_thresh_m = 3.0;      // DistThresh: radius of the points that feed a cell
  bool top_surface = true;         // model: keep the points LIDAR would see from above (drops walls)
  double top_surface_cell_m = 0.5; // the top-surface filter's bucket size
  double top_surface_depth_m = 1.0;  // points this far below their bucket's highest are dropped
  std::string weight = "gaussian"; // cell weights by horizontal distance: gaussian (sigma DistThresh/2), linear, uniform
  int mi_bins = 32;                // histogram bins per image for the mutual information
  double max_offset_m = 40;        // horizontal search radius of the translation search
  double max_rotation_deg = 3;     // bound of the rotation about the vertical
  double max_scale_error = 0.01;   // bound of |scale - 1|
  int candidates = 3;              // peaks of the coarse search followed to the fine levels
  std::string search = "decoupled";  // decoupled (MI in x, y; altitude after) or joint (x, y, z together: the baseline)
  bool refine = true;              // final robust 7-DOF refinement (tilts included) on the grids
  int refine_iterations = 30;      // most Gauss-Newton iterations of the refinement
  int refine_max_cells = 200000;   // the refinement uses at most this many reference cells (evenly thinned)
  double refine_tolerance_m = 1e-3;  // the refinement stops when an iteration moves the model less than this
  double flat_std_m = 0.3;         // then the altitude and tilts again over the cells whose altitude std is below this in
                                   // both grids (edges left out); 0 = from every cell
  int bootstrap = 8;               // block-bootstrap resamplings for the uncertainty; 0 = none
  double bootstrap_block_m = 50;   // bootstrap block size
  int min_overlap_cells = 500;     // fewer overlapping cells: an error
  int low_overlap_cells = 5000;    // fewer: a warning and the low-confidence flag
  double min_relief_m = 1.0;       // overlap altitude spread (robust std) below this: flat, low confidence
  double max_uncertainty_m = 0.5;  // bootstrap horizontal RMS above this: low confidence
  std::uint64_t seed = 1;          // bootstrap resampling
  template <class V>
  void VisitFields(V& v) {
    v("grid_spacing_m", grid_spacing_m, "dUtm: Easting-Northing cell size, m");
    v("dist_thresh_m", dist_thresh_m, "DistThresh: radius of the points feeding a cell, m");
    v("top_surface", top_surface, "model: keep only the points LIDAR would see from above (drops walls)");
    v("top_surface_cell_m", top_surface_cell_m, "top-surface filter bucket size, m");
    v("top_surface_depth_m", top_surface_depth_m, "top-surface filter: drop points this far below the bucket's highest, m");
    v("weight", weight, "cell weights by horizontal distance: gaussian, linear or uniform");
    v("mi_bins", mi_bins, "mutual information histogram bins per image");
    v("max_offset_m", max_offset_m, "horizontal search radius, m");
    v("max_rotation_deg", max_rotation_deg, "bound of the rotation about the vertical, deg");
    v("max_scale_error", max_scale_error, "bound of |scale - 1|");
    v("candidates", candidates, "coarse-search peaks followed to the fine levels");
    v("search", search, "decoupled (MI in x,y then altitude) or joint (x,y,z together; baseline)");
    v("refine", refine, "final robust 7-DOF refinement, tilts included");
    v("refine_iterations", refine_iterations, "most iterations of the refinement");
    v("refine_max_cells", refine_max_cells, "most reference cells the refinement uses (evenly thinned)");
    v("refine_tolerance_m", refine_tolerance_m, "the refinement stops when an iteration moves the model less than this, m");
    v("flat_std_m", flat_std_m, "then altitude and tilts again over the cells with altitude std below this in both grids, m; 0 = every cell");
    v("bootstrap", bootstrap, "block-bootstrap resamplings for the uncertainty (0 = none)");
    v("bootstrap_block_m", bootstrap_block_m, "bootstrap block size, m");
    v("min_overlap_cells", min_overlap_cells, "fewer overlapping cells: error");
    v("low_overlap_cells", low_overlap_cells, "fewer overlapping cells: low confidence");
    v("min_relief_m", min_relief_m, "overlap altitude spread below this: flat, low confidence, m");
    v("max_uncertainty_m", max_uncertainty_m, "bootstrap horizontal RMS above this: low confidence, m");
    v("seed", seed, "bootstrap random seed");
  }
  void Check() const;  // throws InvalidOption naming the field and its bounds
};

// Displacement statistics of one similarity against another over a set of points, for uncertainty
// and for errors against truth.
struct TransformDifference {
  double horizontal_rms_m = 0, horizontal_max_m = 0, vertical_rms_m = 0, vertical_max_m = 0;
  double rotation_deg = 0, scale_error = 0;
};
// `points` in metres (any frame both transforms act on).
TransformDifference CompareTransforms(const Sim3d& a, const Sim3d& b, const std::vector<Eigen::Vector3d>& points);

struct GeoregisterReport {
  std::string crs_wkt;
  double metres_per_unit = 1;
  std::size_t model_points = 0, reference_points = 0;
  std::size_t model_top_points = 0;  // model points kept by the top-surface filter
  std::size_t model_cells = 0, reference_cells = 0, overlap_cells = 0;
  double relief_m = 0;  // robust altitude spread of the reference over the overlap
  int pyramid_levels = 0;
  double grid_spacing_m = 0, coarse_spacing_m = 0;
  std::string search;
  Eigen::Vector2d search_offset_m = Eigen::Vector2d::Zero();  // after the coarse-to-fine translation search
  double search_peak_ratio = 0;
  double search_peak_ratio_at_solution = 0;  // the same search about the solution's rotation and scale (re-measured when the first is ambiguous)
  double search_metric = 0;
  int search_evaluations = 0;
  Similarity2d horizontal;  // after the local MI optimisation (about pivot)
  double horizontal_metric = 0;
  double altitude_offset_m = 0;   // robust median altitude difference after the horizontal stage
  int refine_iterations = 0;
  std::size_t refine_cells = 0;
  std::size_t flat_cells = 0;      // the flat stage's cells (flat_std_m)
  bool flat_applied = false;       // its altitude and tilts taken (enough flat cells)
  double flat_vertical_step_m = 0, flat_tilt_step_deg = 0, flat_sigma_m = 0;  // what it changed at the pivot; its robust sigma
  double refine_inlier_fraction = 0, refine_sigma_m = 0, refine_rms_m = 0;
  Sim3d local_ref_from_model;     // metres, about the pivot (pivot at the local origin)
  Eigen::Vector3d pivot_crs = Eigen::Vector3d::Zero();
  Sim3d ref_from_model;           // CRS units, absolute coordinates
  TransformDifference uncertainty;  // 1-sigma from the block bootstrap (zero when not run)
  int bootstrap_samples = 0;
  bool low_confidence = false;
  std::vector<std::string> warnings;
  double prepare_seconds = 0, pyramid_seconds = 0, grid_seconds = 0, search_seconds = 0, local_seconds = 0, altitude_seconds = 0, refine_seconds = 0,
         bootstrap_seconds = 0, total_seconds = 0;
  nlohmann::ordered_json ToJson() const;
  nlohmann::ordered_json TransformJson() const;  // transform.json
};

struct GeoregisterResult {
  GeoregisterReport report;
  AltitudeGrid model_grid, reference_grid;  // level 0, local metres about the pivot (model grid before the transform)
  AlignResult align;
};

// Registers `model` to `reference` (both point clouds; for a mesh pass its vertices). Throws
// wami::Error naming what is wrong when the inputs do not overlap, have too few cells in common or
// differ in CRS; a weak solution is returned with low_confidence set and a warning.
GeoregisterResult Georegister(const GeoregisterOptions& options, const PointCloud& model, const PointCloud& reference,
                              int threads = 0);

// The similarity of a transform.json document (its "matrix"); throws wami::Error when it is missing or
// is not a positive scale times a rotation.
Sim3d SimilarityFromJson(const nlohmann::json& transform);
// Its "matrix": the similarity as 4 rows of 4 (CRS units), what SimilarityFromJson reads.
nlohmann::ordered_json SimilarityMatrixJson(const Sim3d& similarity);
// transform.json read from a file; throws FileError naming it.
Sim3d ReadSimilarity(const std::filesystem::path& path);

// Per reference-grid cell: the reference altitude minus the registered model's surface below it (metres,
// NaN where either is missing): the residual map after registration.
std::vector<float> ResidualMap(const GeoregisterResult& result);

// Points spread over a mesh's surface about one per `spacing` x `spacing` as seen from above (CRS
// units): each triangle cut into n x n equal sub-triangles (n from its longest edge's horizontal
// length, so walls get few), one point at each centroid.
// A mesh's vertices alone are no surface sample: a large flat triangle holds none inside.
PointCloud SampleSurface(const TriangleMesh& mesh, double spacing);

// A DSM raster (band 0, nodata and NaN skipped) as one point per pixel centre, CRS units.
PointCloud PointsFromRaster(const Raster& dsm);

// Applies a CRS-unit similarity: points and vertices move, normals rotate.
void ApplySimilarity(const Sim3d& ref_from_model, PointCloud* cloud);
void ApplySimilarity(const Sim3d& ref_from_model, TriangleMesh* mesh);
// A wami.cameras document with every pose moved by the similarity (world = CRS - origin, in CRS units):
// camera centres go through it, orientations turn with it; intrinsics are unchanged. With `turn_mount`
// the sensor-to-airframe mount (body_from_camera) is re-estimated in the new frame: the INS attitudes it
// relates the cameras to are in the reference's frame, not the calibration's, so the mount takes the
// similarity's rotation as each camera sees it, averaged over the frames (a tilt of the frame averages
// out over an orbit's changing headings; a turn about the vertical does not, and is what the
// calibration's frame leaves in its mount: docs/calibrate.md, "The boresight in the reference's frame").
nlohmann::json TransformCameras(const nlohmann::json& cameras, const Sim3d& ref_from_model, bool turn_mount = false);

// 3D-to-2D: the model's true ortho (band 0 of `model_ortho`, e.g. wami texture's ortho.tif) against a
// reference orthophoto (band 0, or the mean of its bands), north-up rasters in one CRS. MI is blind to
// the tone curve, so another sensor, season or an intensity reversal still register.
struct OrthoRegisterOptions {
  double max_offset_m = 40;       // translation search radius
  double max_rotation_deg = 3;    // bound of the rotation
  double max_scale_error = 0.01;  // bound of |scale - 1|
  bool similarity = true;         // false: translation only
  int mi_bins = 32;               // histogram bins
  template <class V>
  void VisitFields(V& v) {
    v("max_offset_m", max_offset_m, "translation search radius, m");
    v("max_rotation_deg", max_rotation_deg, "bound of the rotation, deg");
    v("max_scale_error", max_scale_error, "bound of |scale - 1|");
    v("similarity", similarity, "rotation and scale too (false: translation only)");
    v("mi_bins", mi_bins, "mutual information histogram bins");
  }
  void Check() const;
};
struct OrthoRegisterReport {
  Similarity2d transform;  // model -> reference in metres about pivot_crs
  Eigen::Vector2d pivot_crs = Eigen::Vector2d::Zero();
  double metres_per_unit = 1;
  double reference_pixel_m = 0;
  double metric = 0, peak_ratio = 0;
  std::size_t overlap_pixels = 0;
  int pyramid_levels = 0;
  bool low_confidence = false;
  std::vector<std::string> warnings;
  double seconds = 0;
  nlohmann::ordered_json ToJson() const;
};
OrthoRegisterReport RegisterOrtho(const OrthoRegisterOptions& options, const Raster& model_ortho, const Raster& reference,
                                  int threads = 0);

// A 3D-to-2D result counts as agreeing with the 3D one (georegister_2d's agrees_with_3d) when it is
// confident and its shift at its pivot lies within this of the 3D one's there (OrthoDifferenceFrom3d).
constexpr double kOrthoAgreesWith3dM = 3.0;
// The 3D registration's horizontal shift at the 3D-to-2D one's pivot (at height 0), metres.
Eigen::Vector2d ShiftAtOrthoPivot(const Sim3d& three_d, const OrthoRegisterReport& ortho);
// The 3D-to-2D registration's horizontal shift at its pivot against the 3D one's there, metres.
double OrthoDifferenceFrom3d(const Sim3d& three_d, const OrthoRegisterReport& ortho);
inline bool OrthoAgreesWith3d(const Sim3d& three_d, const OrthoRegisterReport& ortho) {
  return !ortho.low_confidence && OrthoDifferenceFrom3d(three_d, ortho) <= kOrthoAgreesWith3dM;
}

// The registration of the cameras' frame, which is the frame of what they see (texture, ortho,
// detections): the 3D one's tilt and heights, with the 3D-to-2D one's horizontal shift, rotation about
// the vertical and scale (an agreeing `ortho`). The texture lies where the cameras put it, so the ortho
// registration measures the cameras' frame, to 0.03 m on the demo, where the 3D one aligns the mesh's
// shape, which a reconstruction carries 0.1-0.5 m from its cameras' frame, and turns it about the
// vertical least surely (0.02-0.09 deg from the cameras' frame on seven demo cities, the ortho 0.001-0.008;
// docs/georegister.md). The result maps the 3D one's point at the ortho's pivot (at `pivot_z`, CRS units)
// to the ortho's horizontal and the 3D one's height; it scales heights by the ortho's scale too, as a
// frame scales (a camera 2 km above the pivot moves 5 m for 2.5e-3 of scale).
Sim3d FrameRegistration(const Sim3d& three_d, double pivot_z, const OrthoRegisterReport& ortho);

// The whole command: reads the inputs, registers, writes every output into `out` atomically.
struct GeoregisterRequest {
  std::filesystem::path model;      // .ply / .las / .obj (cloud or mesh)
  std::filesystem::path lidar;      // .las (or .ply) reference
  std::filesystem::path cameras;    // optional wami.cameras file to move with the model
  std::filesystem::path model_ortho, reference_ortho;  // optional 3D-to-2D pair
  std::filesystem::path out;
  int threads = 0;
};
nlohmann::ordered_json RunGeoregister(const GeoregisterOptions& options, const OrthoRegisterOptions& ortho_options,
                                      const GeoregisterRequest& request);

}  // namespace wami

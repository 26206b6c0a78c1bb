// Perspective-corrected features (paper section 2.1): each frame is warped onto a common ground
// projection with its current camera and terrain model (the plane z = ground_z, or a TerrainModel of
// heights built from the tie points of an earlier pass) before features are detected and described, so
// that descriptors match across the orbit's very different view directions; keypoints are mapped back to
// the original image through the same camera.
//
// Frames: world (dataset: CRS - origin), metres; pixels in the OpenCV convention (camera.h).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/scene/raster.h"
#include "wami/sensor/camera.h"

namespace wami {

// Terrain heights on a regular north-up grid (world x, y -> z, metres): cell (c, r) centre at
// (x0 + (c + 0.5) cell, y0 - (r + 0.5) cell), bilinear between centres, the edge cells' values beyond.
// Empty (no cells): the caller's plane.
struct TerrainModel {
  double x0 = 0, y0 = 0, cell = 1;
  int cols = 0, rows = 0;
  std::vector<float> z;  // rows * cols, row-major from the north; every cell has a height
  int measured = 0;      // cells with a height of their own (the others filled from them)
  bool empty() const { return z.empty(); }
  std::size_t Index(int col, int row) const { return std::size_t(row) * std::size_t(cols) + std::size_t(col); }
  double HeightAt(double x, double y) const;
  double Min() const;
  double Max() const;
};

// The terrain seen by a set of 3D points (the adjusted tie points: roofs and ground alike, what the
// ground views show): per `cell_m` cell holding at least `min_points`, the median height; cells without
// are filled from their filled neighbours, ring after ring, up to `fill_rings` rings, and beyond them
// with the median of the measured cells. Empty when fewer than 4 cells are measured.
TerrainModel TerrainFromPoints(const std::vector<Eigen::Vector3d>& points, double cell_m, int min_points = 3, int fill_rings = 8);

// A digital elevation model (band 0, heights in the raster's CRS units; north-up, square pixels; nodata
// and NaN cells filled like TerrainFromPoints' empty ones) as a terrain model in a local frame:
// world = raster CRS - origin. Throws InvalidOption naming `what` when the raster is not such a DEM.
TerrainModel TerrainFromRaster(const Raster& dem, const Eigen::Vector3d& origin, const std::string& what);

// `fine` on cells of `cell_m` (coarser than its own): per cell the median of the fine cells whose centres
// fall in it (every fine cell has a height, so every coarse one does).
TerrainModel CoarsenTerrain(const TerrainModel& fine, double cell_m);

// An orthographic north-up view of the terrain: pixel (c, r) centre at
// (x0 + (c + 0.5) gsd, y0 - (r + 0.5) gsd).
struct GroundView {
  cv::Mat image;   // CV_8U, 0 outside the frame
  cv::Mat valid;   // CV_8U, 255 where the frame covers the view
  double x0 = 0, y0 = 0, gsd = 1, ground_z = 0;  // ground_z: the plane, where there is no terrain model
  Eigen::Vector2d WorldXY(double col, double row) const { return {x0 + (col + 0.5) * gsd, y0 - (row + 0.5) * gsd}; }
};

struct GroundFeatureOptions {
  double gsd_m = 0;           // ground view pixel size; 0 = gsd_scale times the frame's own GSD at its aim point
  double gsd_scale = 1.0;     // < 1: views finer than the frame, which localise keypoints better, at more cost
  double ground_z = 0;        // terrain model: the plane z = ground_z (world frame)
  int max_features = 4000;    // SIFT features per frame, strongest first
  double contrast_threshold = 0.015;  // SIFT contrastThreshold (OpenCV's 0.04 finds few in dark WAMI frames)
  bool equalize = true;       // local contrast equalisation (CLAHE) of the ground view before detection
  int max_side = 3000;        // the ground view is at most this many pixels a side
  void Check() const;         // throws InvalidOption naming the field
};

// Warps `image` (grey, CV_8U) seen by `camera` at `cam_from_world` onto the ground: the terrain model
// where one is given (not empty), else the plane z = options.ground_z (which also sizes the footprint).
GroundView WarpToGround(const cv::Mat& image, const Camera& camera, const Rigid3d& cam_from_world,
                        const GroundFeatureOptions& options, const TerrainModel* terrain = nullptr);

struct GroundFeatures {
  std::vector<Eigen::Vector2d> pixel;   // in the original frame
  std::vector<Eigen::Vector2d> ground;  // world x, y on the terrain (plane or model)
  cv::Mat descriptors;                  // CV_32F, one SIFT row per feature
  double gsd = 0;                       // of the ground view they were found in
  std::size_t size() const { return pixel.size(); }
};

GroundFeatures DetectGroundFeatures(const cv::Mat& image, const Camera& camera, const Rigid3d& cam_from_world,
                                    const GroundFeatureOptions& options, const TerrainModel* terrain = nullptr);

// OpenCV's SIFT on `image` (CV_8U; `mask` may be empty) with options.max_features and
// options.contrast_threshold, keypoints in the OpenCV pixel convention. OpenCV 4.6 reports every
// keypoint 0.25 px right of and below the feature (its doubled first octave is resampled with the
// pixel-area convention and read back without it: opencv/opencv#23123); the positions returned here have
// that taken out.
std::vector<cv::KeyPoint> DetectSift(const cv::Mat& image, const cv::Mat& mask, const GroundFeatureOptions& options,
                                     cv::Mat* descriptors);

struct MatchOptions {
  double search_radius_m = 60;  // where a feature may be, around its position predicted by the metadata
                                // (calibrate: 0 = twice the metadata's stare spread, at least 60 m)
  double ratio = 0.8;           // Lowe's ratio test, among the candidates inside the window
  double inlier_m = 0;          // geometric verification tolerance on the ground; 0 = 3 ground pixels
  int min_inliers = 12;         // fewer verified matches: the pair is rejected
  double max_rotation_deg = 15; // the ground views of two frames agree to within this turn ...
  double max_scale_change = 0.15;  // ... and this relative scale, or the match is not taken
  void Check() const;
};

struct PairMatches {
  std::vector<std::pair<int, int>> matches;  // (index in a, index in b), verified
  int candidates = 0;                        // after the ratio test, before verification
  Eigen::Matrix<double, 2, 3> b_from_a = Eigen::Matrix<double, 2, 3>::Zero();  // ground similarity
};

// Guided matching: candidates within the search window, ratio test, then a RANSAC similarity between
// the two sets of ground positions (metadata errors shift and slightly turn one view against the other).
PairMatches MatchGroundFeatures(const GroundFeatures& a, const GroundFeatures& b, const MatchOptions& options);

}  // namespace wami

// `wami calibrate`: sensor auto-calibration (paper section 2.1), first version.
//
// Keyframes (one every `keyframe_interval_s`) get cameras from their GPS/INS and the nominal mount;
// each is warped onto the ground plane and described (perspective-corrected SIFT); every pair of
// keyframes whose footprints overlap is matched in the metadata's search window and verified; matches
// are chained into tracks across the whole orbit (so the last keyframes close the loop on the first);
// points are triangulated; and one bundle adjustment refines keyframe poses, shared intrinsics (focal,
// principal point, k1, k2) and the boresight under GPS/INS priors. Frames between keyframes start from
// the metadata camera corrected by the interpolated keyframe corrections; their own perspective-corrected
// features, matched to the neighbouring keyframes' tracked features, tie them to the adjusted points and
// their pose is resected (under the same GPS/INS priors about that start).
// Frames that find too few tie points (consecutive runs of them: stretches) are tracked at the full
// frame rate: each matched to its next frames and to the solved frames on either side, and one local
// bundle adjustment solves the stretch's poses and points with the solved cameras held fixed.
// Bootstrap: each pass after the first warps the keyframes again with the cameras of the last and onto
// a terrain model of the last pass's tie points (TerrainFromPoints), matches and adjusts; the frames
// between keyframes are warped onto the model the accepted pass's keyframe features were found on.
// After the last pass the tie points' observations are aligned on the keyframes' own pixels
// (patch_refine.h) and the keyframes adjusted again with each class of observations weighted by its fit;
// the frames between keyframes align theirs the same way before their resection.
// Not yet: a dense terrain model from reconstruct.
#pragma once

#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "wami/calibrate/bundle.h"
#include "wami/calibrate/ground_features.h"
#include "wami/calibrate/patch_refine.h"
#include "wami/scene/dataset.h"

namespace wami {

struct CalibrateOptions {
  double keyframe_interval_s = 10.0;  // ~0.1 Hz keyframes
  double ground_z = std::numeric_limits<double>::quiet_NaN();  // terrain plane, world z; NaN: from the stare geometry
  GroundFeatureOptions features;
  double keyframe_view_scale = 1.0;   // keyframes' ground views at this times their GSD (other frames: features.gsd_scale);
                                      // 0.7 localises keypoints better at 2x the feature cost, mixed results (docs/calibrate.md)
  int between_view_side = 0;          // the frames between keyframes' ground views at most this many pixels a side; 0 = as
                                      // the keyframes' (features.max_side). Smaller is faster on large frames: 2000 on the
                                      // clif-like preset, half the time of that stage, 0.164 -> 0.168 px (docs/calibrate.md)
  MatchOptions matching = [] {
    MatchOptions m;
    m.search_radius_m = 0;  // from the metadata's stare spread: a mount several degrees off needs hundreds of metres
    return m;
  }();
  BundleOptions bundle;
  double gps_sigma_m = 0;             // GPS prior; 0 = the metadata's claim (3 m when it claims none)
  double attitude_sigma_deg = 0;      // INS prior; 0 = the metadata's claim (0.3 deg when none)
  double ins_noise_deg = 0.01;        // INS drift model: white attitude noise per record, 1 sigma
  double ins_drift_deg_per_sqrt_s = 0.005;  // INS drift model: attitude random walk; 0 = no drift model (records independent)
  double gps_noise_m = 0.5;           // GPS drift model: white position noise per record, 1 sigma
  double gps_drift_m_per_sqrt_s = 0.15;  // GPS drift model: random walk of its bias; 0 = no drift model (records independent)
  int min_track_length = 2;
  int bootstrap_iterations = 2;       // passes of warp -> match -> adjust, each with the cameras of the last
  double bootstrap_radius_m = 20;     // matching window of the passes after the first
  bool terrain_model = true;          // passes after the first, and the other frames: warp onto a terrain model of the
                                      // last pass's tie points (else every view onto the plane ground_z)
  double terrain_cell_m = 20;         // that model's cell: the median height of the tie points in it
  std::string terrain_dem;            // a DEM (GeoTIFF, DTED; the dataset's CRS) every pass warps onto instead, as its median
                                      // per terrain_cell_m cell where finer; empty: none
  bool resect_between_keyframes = true;  // frames between keyframes: pose against the adjusted tie points (else interpolated)
  int min_resection_points = 15;      // fewer 2D-3D correspondences: the frame keeps the interpolated camera
  double resection_radius_m = 60;     // matching window of the frames between keyframes around their start camera
  bool resection_wide_retry = true;   // a frame that finds too few: again in the first pass's window over four keyframes
  int resection_rounds = 1;           // rounds: the frames resected in one start the rest of the next (CLIF 2007: round 2 adds 0-1 %)
  bool track_between_keyframes = true;  // frames the resection leaves: tracked through consecutive frames, local bundle
  int track_anchors = 3;              // solved frames on either side of such a stretch that anchor its local bundle
  int track_span = 2;                 // each frame of a stretch is matched to the next this many frames
  double track_radius_m = 60;         // matching window between the frames of a stretch, around their start cameras
  double track_max_shift_sigma = 5;   // a tracked centre this many GPS sigmas from its prior is not taken
  int refine_rounds = 1;              // after the last pass: rounds of aligning the keyframes' tie-point observations on
                                      // their full-resolution frames (patch_refine.h), each followed by an adjustment; 0 = none
  PatchRefineOptions patch_refine;
  int weight_iterations = 2;          // after each refinement: adjustments with the classes of observations reweighted by
                                      // their fit (ClassWeights), after the unweighted one
  bool absolute_weights = false;      // those weights as estimated (plain keypoints 1), not normalised to an RMS of 1: the
                                      // images then outweigh the GPS/INS more (docs/calibrate.md: better on the simulator,
                                      // centres further from the GPS on CLIF 2007)
  void Check() const;
};

// Where a frame's camera came from, best first.
enum class CameraSource { kNone, kKeyframe, kResected, kTracked, kInterpolated };
const char* CameraSourceName(CameraSource source);  // "none", "keyframe", "resected", "tracked", "interpolated"

// A tie point of the final keyframe adjustment, as written to points.las / points.ply and the COLMAP model.
struct TiePoint {
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();  // world frame (CRS - origin), metres
  std::vector<std::pair<int, Eigen::Vector2d>> observations;  // (frame index, pixel) of the keyframes that see it within
                                                              // bundle.outlier_px
  double rms_px = 0;      // their reprojection RMS
  double intensity = -1;  // mean grey value (0-255) of the keyframes' pixels there; -1: not read (refine_rounds 0)
};

struct CalibrateResult {
  std::vector<std::int64_t> frame_ids; // every frame: its dataset id (the report's "frame", as in cameras.json)
  std::vector<int> keyframes;          // frame indices
  std::vector<Rigid3d> cam_from_world; // every frame
  std::vector<CameraSource> source;    // every frame (kNone: no GPS/INS or an unreadable image: no camera)
  std::vector<std::string> unreadable; // every frame: why its image could not be used (empty: it could)
  Camera intrinsics;
  Eigen::Matrix3d body_from_camera = Eigen::Matrix3d::Identity();
  BundleSummary bundle;
  int features = 0, pairs_tried = 0, pairs_matched = 0, matches = 0, tracks = 0, loop_pairs = 0;
  int between_frames = 0, resected = 0;       // frames between keyframes, and those resected
  double resection_median_points = 0, resection_median_rms_px = 0;
  double resection_seconds = 0;
  std::int64_t resection_correspondences = 0, resection_aligned = 0;  // every resection try's, and those aligned (refine_rounds > 0)
  int stretches = 0, tracked = 0;             // runs of consecutive frames the resection left, and their frames tracked
  int weak_keyframes = 0;                     // keyframes with fewer tie points than a resection needs: tracked too
  int tracking_rejected = 0;                  // tracked frames not taken: centre beyond track_max_shift_sigma
  double tracking_median_points = 0, tracking_median_rms_px = 0, tracking_seconds = 0;
  std::vector<TiePoint> tie_points;    // the final adjustment's, seen by two keyframes or more
  std::vector<int> frame_points;       // every frame: observations its camera was solved from (kept), 0 if none
  std::vector<double> frame_rms_px;    // every frame: their reprojection RMS
  // Camera centres against the GPS, over the frames with a camera of their own: the mean of centre - GPS
  // (the GPS bias the imagery found, and datum), the RMS about it, and the RMS after the best similarity
  // (what a free network such as COLMAP's can be compared with).
  Eigen::Vector3d gps_offset_m = Eigen::Vector3d::Zero();
  double gps_rms_m = 0, gps_max_m = 0, gps_rms_after_similarity_m = 0;
  double ground_z = 0;       // the terrain plane used
  int terrain_cells = 0;     // the final terrain model's cells with a height of their own (0: the plane throughout)
  double terrain_cell_m = 0, terrain_min_z = 0, terrain_max_z = 0;
  double terrain_z = std::numeric_limits<double>::quiet_NaN();  // median height of the adjusted tie points
  std::vector<int> track_length_histogram;  // tie points by keyframes seeing them (index = count, the last: that many or more)
  double track_length_median = 0;
  int track_length_max = 0;
  int loop_tracks = 0, loop_observations = 0;  // tie points seen by keyframes more than half the orbit apart
  double loop_rms_px = 0;                      // their reprojection RMS: how well the loop closes
  double features_seconds = 0, matching_seconds = 0, bundle_seconds = 0;  // keyframe stages, every pass
  PatchRefineSummary patch_refine;             // the last refinement round (refine_rounds > 0)
  std::array<double, kObservationClasses> class_weights{1, 1, 1, 1, 1, 1};  // the last weights (ClassWeights)
  double patch_refine_seconds = 0;             // the keyframes' alignment, every round, images read included (its adjustments: bundle)
  double seconds = 0;
  // What `wami run`'s focal length check against the LIDAR found and did (pipeline/run.cc; null: not run).
  nlohmann::ordered_json lidar_focal;
  nlohmann::ordered_json ToJson() const;  // the report (no per-frame cameras)
};

CalibrateResult Calibrate(const CalibrateOptions& options, const Dataset& dataset);

// What a georegistration to LIDAR (`wami georegister --cameras`' output folder: its transform.json and
// cameras_registered.json) says of a model reconstructed with an earlier calibration's cameras. Throws
// FileError naming the file when either is missing or malformed, or the scale is beyond 10 %.
// Where the folder also holds a 3D-to-2D result (georegister_report.json's georegister_2d: the model's true
// ortho against a reference ortho) that is confident and agrees with the 3D one within 3 m, its scale is
// taken instead: the texture lies where the cameras put it, so the ortho's scale is that of the cameras'
// frame, which the focal length sets, without the reconstruction's own size (a mesh 0.36 % larger than
// its cameras' frame on the demo's seed 3). Its 1-sigma is kOrthoScaleSigma: on seven demo cities it lay
// 0.9e-5 to 1.3e-4 (1.1e-4 RMS) from the frame the images imply, where the 3D scale lay 0.2-2.6e-3 from it
// (docs/calibrate.md, "The focal length from the ortho's scale").
constexpr double kOrthoScaleSigma = 1.5e-4;
// A georegister_report.json's 3D-to-2D result when both registrations ran and the georegistration found
// them agreeing (agrees_with_3d: confident, and within georegister's kOrthoAgreesWith3dM); nullptr otherwise.
inline const nlohmann::json* AgreeingOrthoResult(const nlohmann::json& report) {
  if (!report.contains("georegister_3d") || !report.contains("georegister_2d")) return nullptr;
  const nlohmann::json& o = report["georegister_2d"];
  return o.value("agrees_with_3d", false) ? &o : nullptr;
}
struct RegistrationScale {
  std::filesystem::path transform;  // the file it was read from
  double scale = 1;                 // reference = scale x model
  double scale_sigma = 0;           // its 1-sigma: the 3D registration's bootstrap one (0 when it gave none), or kOrthoScaleSigma
  bool low_confidence = false;      // of the registration the scale is from
  double focal_px = 0;              // the focal length of the cameras the model was made with
  std::string source = "3d";        // "3d" or "3d-to-2d" (the ortho's scale)
  double scale_3d = 1;              // the 3D registration's scale, either way
};
RegistrationScale ReadRegistrationScale(const std::filesystem::path& folder);

// The focal length that registration implies. Through a narrow field of view a focal length short by e
// images a scene e larger about the stare point, and the LIDAR (like the GPS) is at the world's true
// scale, so f_true = focal_px / scale; `bundle` gets that as a tight prior (the registration's scale
// 1-sigma becomes the focal length's). Throws FileError naming the transform when the registration is
// flagged low confidence. Returns the prior's focal length.
double FocalPriorFromRegistration(const RegistrationScale& registration, BundleOptions* bundle);

// Writes out/cameras.json (schema "wami.cameras" v1: intrinsics, body_from_camera, per frame
// cam_from_world in the dataset's world frame, terrain_z: the tie points' median height), out/points.las
// and out/points.ply (the tie points in the dataset's CRS: intensity, track_length, reprojection_rms_px),
// out/colmap/ (COLMAP text, the keyframes' tie points as its points), out/krtd/NAME.krtd (one per
// frame, MAP-Tk / TeleSculptor) and out/calibrate_report.json.
void WriteCalibration(const std::filesystem::path& out, const Dataset& dataset, const CalibrateResult& result);

}  // namespace wami

// `wami detect`: moving target detection with 3D parallax mitigation (paper section 4).
//
// 3D method (default): every frame is compared with the textured model rendered from the frame's own
// camera (expected grey level and its per-texel spread, occlusion and un-occlusion from the 3D model),
// after the frame's gain/offset against the model; deviations become z-scores, blobs, and detections
// sized and classed with the local ground sample distance. 2D method: the homography + median
// background baseline (baseline2d.h), for measuring what parallax costs a 2D detector.
//
// Inputs: the dataset (images), cameras (wami.cameras), the texture model (3D). No truth is read.
// Outputs (docs/detect.md): detections.geojson (one Point per detection, WGS84 lon/lat), detections.csv,
// overlays/frame_N.png (red crosshairs), optional overlays/depth_N.png, detect_report.json.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "wami/detect/baseline2d.h"
#include "wami/detect/change.h"
#include "wami/detect/track.h"
#include "wami/io/cameras_io.h"
#include "wami/scene/dataset.h"
#include "wami/texture/texture.h"

namespace wami {

// Several texture models of one scene (3d), each learned from frames looking from some directions (the
// view azimuths its frames recorded): a frame is searched with the one learned most from its own direction,
// since a model predicts a reconstruction's faults (a fattened roof edge, ground the mesh lacks) the way
// they look from the directions it was learned from.
struct ModelChoiceOptions {
  double view_halfwidth_deg = 45;  // a model's frames within this of a frame's view azimuth are learned from its direction
  int min_view_frames = 30;        // a model needs this many of them to be chosen for being specific to the direction
  int max_loaded = 2;              // models read from files held in memory at once (the least recently chosen is
                                   // dropped and read again when chosen again; with learn, every one stays)
  void Check() const;
};

// A texture model for Detect: given loaded, or read from its file when a frame first chooses it.
struct DetectModel {
  TexturedModel* loaded = nullptr;  // used as given (and updated when learning); else `path` is read
  std::filesystem::path path;       // texture_model.bin
  TextureModelSummary summary;      // CRS, origin, frames (their view azimuths choose the model)
  static DetectModel Of(TexturedModel* model);                  // model->model must be set
  static DetectModel FromFile(const std::filesystem::path& path);  // reads only the summary now
};

// Which held models (held[i]; last chosen at frame index last_chosen[i]) to drop before reading one more
// so that at most max_loaded are held: the least recently chosen. None while learning (what a model
// learned would be lost).
std::vector<std::size_t> ModelsToDrop(const std::vector<bool>& held, const std::vector<std::int64_t>& last_chosen, int max_loaded,
                                      bool learning);

// The models `wami detect --model PATH` means: PATH's texture_model.bin (PATH itself when a file), then the
// view-sector models beside it (view_sector_*.bin, `wami texture --view_sectors`), in their sectors' order.
std::vector<std::filesystem::path> TextureModelFiles(const std::filesystem::path& path);

// Which of the models (each the view azimuths of its frames, degrees; NaN: unknown) searches a frame looking
// from `azimuth_deg`: of those with at least min_view_frames frames within view_halfwidth_deg of it, the one
// in which they are the largest share of its frames (learned most specifically from that direction); when
// none has that many, the one with the most (ties: the first). Never empty input.
std::size_t ChooseModelForView(const std::vector<std::vector<double>>& model_azimuths_deg, double azimuth_deg,
                               const ModelChoiceOptions& options);

struct DetectOptions {
  std::string method = "3d";    // 3d: against the textured model; 2d: homography + median background baseline
  int frame_step = 1;           // every n-th frame with a camera
  bool learn = false;           // 3d: add each frame to the model after detecting it (the background keeps learning)
  double learn_exclude_z = 3;   // learn: pixels this changed (|z|), and 2 px around them, are left out (0: learn all)
  int overlay_every = 10;       // an overlay picture every n-th processed frame; 0 = none
  bool depth_pictures = false;  // 3d: a depth-map picture beside each overlay
  double stationary_lookback_s = 0;    // a detection also found this long ago within stationary_radius_m is not moving (0 = off; the tracker tests motion better)
  double stationary_radius_m = 1.0;
  bool stationary_when_untracked = true;  // frames too far apart to track: a detection within track.min_speed_mps x the
                                          // frame interval (at most vehicle_gate_m) of one in the previous frame is stationary
  double structure_mask_radius_m = 4.0;   // 3d: pixels whose ray meets a vertical cylinder of this radius about a structure known
                                          // or found (structures.geojson) before it meets the model show that structure, not
                                          // what the model renders there: not searched (0 = off). A stack's radius (2.5 m) and
                                          // some slack for its axis; wider hides another stack's features in line with it
  double structure_mask_top_m = 10.0;     // ... up to this far above its highest feature
  double vehicle_centre_height_m = 0.75;  // positions are reported where a detection's ray passes this far above the surface it
                                          // meets: a car's centre (the ray through its image meets the road behind it, by
                                          // 0.6 m at 40 deg off nadir), as the simulator's truth has it (0 = on the surface)
  double dismount_centre_height_m = 0.9;  // ... the same for a walker
  BlobOptions blobs;
  TrackOptions track;
  std::vector<UnmodelledStructure> known_structures;  // tall structures an earlier run found (--structures, world frame of
                                                      // the dataset): the tracker knows them from the first frame
  ModelChangeOptions model;
  Baseline2dOptions baseline;
  ModelChoiceOptions models;
  template <class V>
  void VisitFields(V& v) {
    v("method", method, "3d (textured model) or 2d (homography + median background baseline)");
    v("frame_step", frame_step, "every n-th frame with a camera");
    v("learn", learn, "3d: add each frame to the model after detecting it");
    v("learn_exclude_z", learn_exclude_z, "learn: leave out pixels changed by this |z| and 2 px around them (0 = learn every pixel)");
    v("overlay_every", overlay_every, "overlay picture every n-th processed frame, 0 = none");
    v("depth_pictures", depth_pictures, "3d: depth-map picture beside each overlay");
    v("stationary_lookback_s", stationary_lookback_s, "drop detections also found this long ago at the same place, s (0 = off)");
    v("stationary_radius_m", stationary_radius_m, "same place for the stationary test, m");
    v("stationary_when_untracked", stationary_when_untracked, "frames too far apart to track: drop detections within track.min_speed_mps x the interval of one in the previous frame");
    v("structure_mask_radius_m", structure_mask_radius_m, "3d: pixels whose ray meets a vertical cylinder of this radius about a structure known or found before the model are not searched, m (0 = off)");
    v("structure_mask_top_m", structure_mask_top_m, "... which reaches this far above its highest feature, m");
    v("vehicle_centre_height_m", vehicle_centre_height_m, "positions reported where the detection's ray passes this far above the surface it meets: a car's centre, m (0 = on the surface)");
    v("dismount_centre_height_m", dismount_centre_height_m, "... the same for a walker, m");
    v("blobs.threshold", blobs.threshold, "a blob's score sqrt(sum z^2) must reach this");
    v("blobs.dismount_threshold", blobs.dismount_threshold, "a blob classed dismount must reach this score instead (0 = blobs.threshold)");
    v("blobs.grow_threshold", blobs.grow_threshold, "|z| of the pixels that make up blobs");
    v("blobs.merge_gap_px", blobs.merge_gap_px, "blobs closer than this merge, px");
    v("blobs.suppress_radius_m", blobs.suppress_radius_m, "weaker blobs within this of a stronger one are the same target, m");
    v("blobs.min_vehicle_area_m2", blobs.min_vehicle_area_m2, "smallest vehicle blob, m^2");
    v("blobs.max_vehicle_area_m2", blobs.max_vehicle_area_m2, "largest vehicle blob, m^2");
    v("blobs.max_vehicle_length_m", blobs.max_vehicle_length_m, "longest vehicle blob, m");
    v("blobs.min_dismount_area_m2", blobs.min_dismount_area_m2, "smallest dismount blob, m^2");
    v("blobs.max_dismount_area_m2", blobs.max_dismount_area_m2, "largest dismount blob, m^2");
    v("blobs.max_dismount_length_m", blobs.max_dismount_length_m, "longest dismount blob, m");
    v("blobs.max_blobs", blobs.max_blobs, "blobs per frame beyond which the frame is flagged");
    v("blobs.occluder_step_m", blobs.occluder_step_m, "a blob within 2 px of model surface this much nearer the camera is at an occluding edge, m");
    v("blobs.split_length_m", blobs.split_length_m, "a vehicle blob this long, cut in two along it, is two cars where a confirmed moving track expects one of them, m (0 = off)");
    v("blobs.faint_snr", blobs.faint_snr, "3d, tracked: a change no blob holds whose matched-filter SNR (|sum z| over a box, less its surroundings' mean, / sqrt(pixels)) reaches this is a faint candidate for a fast track (0 = off)");
    v("blobs.faint_side_m", blobs.faint_side_m, "... the box's side on the ground, m");
    v("track.enabled", track.enabled, "report only detections on confirmed moving tracks (false: every detection)");
    v("track.confirm_hits", track.confirm_hits, "detections a track needs before it is reported as a mover ...");
    v("track.confirm_frames", track.confirm_frames, "... within this many latest frames");
    v("track.max_missed_frames", track.max_missed_frames, "a track ends after this many frames in a row without a detection");
    v("track.fast_slack_mps", track.fast_slack_mps, "a track at least this fast may miss one of its confirming frames, m/s (0 = off)");
    v("track.vehicle_gate_m", track.vehicle_gate_m, "a detection joins a vehicle's track within this of its predicted position, m");
    v("track.gate_per_step", track.gate_per_step, "a confirmed track's gate grows by this fraction of its predicted step (0 = off)");
    v("track.score_weight_m", track.score_weight_m, "a confirmed track pairs by distance less this x ln(score / threshold) (0 = distance alone)");
    v("track.dismount_gate_m", track.dismount_gate_m, "the same for a dismount's track, m");
    v("track.vehicle_max_speed_mps", track.vehicle_max_speed_mps, "reach of a track's second detection, m/s");
    v("track.dismount_max_speed_mps", track.dismount_max_speed_mps, "the same after a dismount-like first detection; faster tracks are vehicles, m/s");
    v("track.min_speed_mps", track.min_speed_mps, "slower tracks are stationary changes, not movers, m/s");
    v("track.min_travel_m", track.min_travel_m, "tracks whose fitted motion covers less ground are not movers, m");
    v("track.parallax_tolerance_m", track.parallax_tolerance_m, "rays of a track meeting within this at a static point above the model: parallax, not a mover, m (0 = off)");
    v("track.parallax_min_area_m2", track.parallax_min_area_m2, "... tested on tracks whose median blob is at least this, m^2");
    v("track.parallax_min_height_m", track.parallax_min_height_m, "... at least this far above where they hit the model, m");
    v("track.parallax_max_height_m", track.parallax_max_height_m, "... and at most this far, m");
    v("track.parallax_ground_m", track.parallax_ground_m, "rays of a track that far above the ground plane meeting within structure_tolerance_m at a static point this near it: the ground seen through a model surface that is not there, m (0 = off)");
    v("track.structure_tolerance_m", track.structure_tolerance_m, "rays of any track meeting within this at a static point between those heights: a candidate feature of a tall structure the model lacks, m (0 = off)");
    v("track.structure_radius_m", track.structure_radius_m, "... two candidates this close horizontally ...");
    v("track.structure_height_gap_m", track.structure_height_gap_m, "... and this far apart in height are two features of one vertical structure, m");
    v("track.structure_min_hits", track.structure_min_hits, "... fitted from a track's this many detections on (its latest 8)");
    v("track.structure_min_tracks", track.structure_min_tracks, "... which it is once this many distinct tracks pair there; its candidates are parallax");
    v("track.border_confirm", track.border_confirm, "a track of blobs that all touch the image border is not confirmed");
    v("track.weak_factor", track.weak_factor, "blobs from this fraction of blobs.threshold up may extend a confirmed track, and start only a weak-born one (1 = off)");
    v("track.fit_hits", track.fit_hits, "latest positions in a track's straight-line velocity fit");
    v("track.continue_hits", track.continue_hits, "a track starting where a confirmed one lost its line is confirmed after this many");
    v("track.reacquire_s", track.reacquire_s, "... and a dismount track starting on the straight line of a confirmed one lost up to this long ago, s (0 = off)");
    v("track.guided_snr", track.guided_snr, "3d: a confirmed moving track no candidate continues is searched about its prediction for a change of its class's size with this matched-filter SNR, |sum z| / sqrt(pixels) (0 = off)");
    v("track.guided_radius_m", track.guided_radius_m, "... within this of the prediction, m");
    v("track.guided_max_run", track.guided_max_run, "... at most this many frames in a row");
    v("track.faint_min_speed_mps", track.faint_min_speed_mps, "a faint candidate (blobs.faint_snr) is taken, confirms a weak-born track and is taken back in only for a track this fast, m/s");
    v("track.weak_confirm_hits", track.weak_confirm_hits, "a track started by a weak blob may take weak blobs and is confirmed after this many detections on consecutive frames (0 = off: weak blobs start no track)");
    v("track.end_confirm_hits", track.end_confirm_hits, "on the stream's last frame a track is confirmed with this many detections (confirm_hits = off) ...");
    v("track.end_min_speed_mps", track.end_min_speed_mps, "... moving at least this fast, m/s");
    v("track.weak_min_speed_mps", track.weak_min_speed_mps, "... a vehicle's moving at least this fast, m/s");
    v("track.end_standing_mps", track.end_standing_mps, "on the stream's last frame a confirmed track that stands but whose latest recent_hits positions advance this fast is reported with its onset, m/s (0 = off)");
    v("track.pull_away", track.pull_away, "a car moving off from a stop also reports every frame since it left, from rest at a constant acceleration to where it is now");
    v("track.fill_gaps", track.fill_gaps, "a moving confirmed track's missed frames between two of its detections are reported, interpolated");
    v("track.report_onset", track.report_onset, "a confirmed track moving off from a stop also reports the frames it already advanced on");
    v("track.reject_spots", track.reject_spots, "a track at up to three still spots (a blob jumping between parked cars) is standing, not moving");
    v("track.reject_uncovering", track.reject_uncovering, "a slow vehicle track at an occluding edge whose far end stands while its blob grows (a parked car being uncovered) is standing");
    v("track.recent_hits", track.recent_hits, "a confirmed track reports a frame only while its latest this many positions advance (0 = off)");
    v("track.stopped_yield", track.stopped_yield, "a stopped confirmed track gives its blob up to a moving track passing over it");
    v("track.max_frame_interval_s", track.max_frame_interval_s, "frames further apart (median) are not tracked: every detection reported, s");
    v("model.neighbourhood_px", model.neighbourhood_px, "3d: residual against the closest prediction within +-n px");
    v("model.depth_edge_m", model.depth_edge_m, "3d: at occlusion edges (range spread over this within the neighbourhood) any grey level between the nearby predictions is no change, m (0 = off)");
    v("model.spread_floor_grey", model.spread_floor_grey, "3d: smallest sigma, grey levels");
    v("model.filled_spread_factor", model.filled_spread_factor, "3d: sigma factor on texels filled from neighbours");
    v("model.guessed_spread_factor", model.guessed_spread_factor, "3d: sigma factor on the ground skirt's texels (beyond the mesh)");
    v("model.fit_samples", model.fit_samples, "3d: about this many evenly strided pixels feed the gain/offset fit");
    v("models.view_halfwidth_deg", models.view_halfwidth_deg, "3d, several models: a model's frames within this of a frame's view azimuth are learned from its direction, deg");
    v("models.min_view_frames", models.min_view_frames, "3d, several models: a model needs this many such frames to be chosen as the direction's own");
    v("models.max_loaded", models.max_loaded, "3d, several models: models read from files held in memory at once (all when learning)");
    v("baseline.history_frames", baseline.history_frames, "2d: frames in the median background");
    v("baseline.max_features", baseline.max_features, "2d: ORB features per frame");
    v("baseline.ransac_px", baseline.ransac_px, "2d: homography RANSAC threshold, px");
    v("baseline.neighbourhood_px", baseline.neighbourhood_px, "2d: residual against the closest background within +-n px");
    v("baseline.ecc_iterations", baseline.ecc_iterations, "2d: ECC refinement iterations per homography, 0 = off");
  }
  void Check() const;
};

struct FrameReport {
  std::int64_t frame = 0;
  int detections = 0, vehicles = 0, dismounts = 0;  // reported: on confirmed mover tracks (all of them when not tracking)
  int interpolated = 0; // of those, a track's positions on a frame it missed (track.fill_gaps)
  int guided = 0;       // of those, faint movers found where their track expected them (track.guided_snr)
  int faint = 0;        // of those, faint changes no blob held that a fast track took (blobs.faint_snr)
  int candidates = 0;   // the frame's detections before tracking
  int stationary = 0;   // dropped: found at the same place stationary_lookback_s earlier
  int structure_px = 0;  // 3d: pixels showing a structure the model lacks, not searched (structure_mask_radius_m)
  BlobStats blobs;
  double gain = 1, offset = 0;
  bool normalised = false;
  double seconds = 0, render_seconds = 0;  // detection (render, change, blobs, tracking; not reading or learning); its render
  std::string skipped;  // why nothing was detected in it ("" when processed)
  int model = -1;       // 3d: index of the texture model that searched it
  double view_azimuth_deg = 0;  // the direction it looked from (ViewAzimuthDeg)
};

struct DetectReport {
  std::string method;
  std::vector<FrameReport> frames;
  std::vector<std::string> warnings;
  std::size_t detections = 0, vehicles = 0, dismounts = 0, interpolated = 0, guided = 0, faint = 0;
  std::size_t candidates = 0, tracks = 0;  // before tracking; confirmed mover tracks
  double seconds = 0, render_seconds = 0, megapixels = 0;
  double megapixels_per_second = 0;  // frame pixels processed / (detect time, render included; reading the images excluded)
  std::vector<std::size_t> frames_per_model;  // 3d: frames each texture model searched
  std::size_t model_loads = 0;                // 3d: models read from their files (again after being dropped)
  std::size_t unmodelled_structures = 0;      // tall structures the model lacks, found from their parallax (structures.geojson)
  nlohmann::ordered_json ToJson() const;
};

struct DetectResult {
  std::vector<Detection> detections;  // ordered by frame
  std::vector<Track> tracks;          // confirmed mover tracks
  std::vector<UnmodelledStructure> structures;  // tall structures the model lacks (track.structure_*), world frame
  DetectReport report;
};

// What follows the per-frame detector, frame by frame in time order: the stationary test, then the
// mover tracker. Detect runs it as frames arrive; scoring runs it again over saved candidates.
class MoverConfirmation {
 public:
  explicit MoverConfirmation(const DetectOptions& options);
  // The frame's candidates in, reported detections out (earlier frames' included, see MoverTracker).
  std::vector<Detection> Push(std::int64_t frame, double time_s, std::vector<Detection> candidates, int* stationary = nullptr);
  std::vector<Track> ConfirmedTracks() const { return tracker_.ConfirmedTracks(); }
  std::vector<TrackPrediction> Predictions(double time_s) const { return tracker_.Predictions(time_s); }
  void StreamEndsWithNextPush() { tracker_.StreamEndsWithNextPush(); }
  std::vector<UnmodelledStructure> Structures() const { return tracker_.Structures(); }

 private:
  bool stationary_on_;
  StationaryFilter stationary_;
  MoverTracker tracker_;
};
// The options tracking runs with on frames at these times (seconds, any order): track.enabled is turned
// off when the median time between consecutive frames exceeds track.max_frame_interval_s, and *warning
// then says why (else it is left alone). Then, with stationary_when_untracked and no stationary test of
// the caller's own, the stationary test runs one frame back with the radius a track.min_speed_mps mover
// covers in that time (at least 0.5 m, at most track.vehicle_gate_m).
DetectOptions TrackingForFrameTimes(const DetectOptions& options, std::vector<double> times_s, std::string* warning);

// Batch form over the candidates of many frames: ordered by frame; frames missing from frame_times dropped.
// Tracking as TrackingForFrameTimes decides for frame_times.
std::vector<Detection> ConfirmMovers(const DetectOptions& options, const std::vector<Detection>& candidates,
                                     const std::map<std::int64_t, double>& frame_times, std::vector<Track>* tracks = nullptr);

// Streams the frames in order. The 3D method needs at least one model (the one chosen for a frame is
// updated when options.learn); several must share their origin (one scene), and each frame is searched
// with ChooseModelForView's. Overlays go under out/overlays when out is not empty.
DetectResult Detect(const DetectOptions& options, const Dataset& dataset, const CameraSet& cameras,
                    std::vector<DetectModel> models, const std::filesystem::path& out, int threads = 0);
inline DetectResult Detect(const DetectOptions& options, const Dataset& dataset, const CameraSet& cameras,
                           TexturedModel* model, const std::filesystem::path& out, int threads = 0) {
  std::vector<DetectModel> models;
  if (model && model->model) models.push_back(DetectModel::Of(model));
  return Detect(options, dataset, cameras, std::move(models), out, threads);
}

// The point of the ray from `eye` through `world` (where it meets the model, or the ground plane) height_m
// above `world`: a target's centre rather than the ground behind it. `world` itself when height_m is 0 or the
// eye is unknown (NaN) or not that far above it.
Eigen::Vector3d CentreOnRay(const Eigen::Vector3d& world, const Eigen::Vector3d& eye, double height_m);

// detections.geojson (FeatureCollection of Points in WGS84 lon/lat/alt; properties frame, u, v, score,
// class, x, y, z (dataset CRS), area_m2, length_m, width_m, polarity, track), detections.csv (same
// columns), tracks.geojson (one LineString per confirmed track: id, class, speed_mps, heading_deg,
// first_frame, last_frame, detections, mean_score), structures.geojson (one Point per tall structure the
// model lacks: x, y (dataset CRS), features, min_height_m, max_height_m) and detect_report.json, each
// written atomically.
void WriteDetections(const std::filesystem::path& out, const Dataset& dataset, const DetectResult& result);
// The inverse of WriteDetections' CSV (pixels, score, class, size, polarity; `world` = x, y, z minus
// `origin`). Throws FileError naming the file and row on a wrong header or a malformed row.
std::vector<Detection> ReadDetectionsCsv(const std::filesystem::path& path, const Eigen::Vector3d& origin);
// The inverse of WriteDetections' structures.geojson (properties x, y in the dataset CRS, features,
// min_height_m, max_height_m; `at` = x, y minus the dataset's origin). Throws FileError naming the file and
// the feature on anything else, and where a Point's lon, lat do not land within 1 unit of its x, y in
// the dataset's CRS (a file written for another CRS).
std::vector<UnmodelledStructure> ReadStructuresGeoJson(const std::filesystem::path& path, const Dataset& dataset);

// Red crosshairs on the frame (larger for vehicles), as in the paper's Figure 6.
// `structure_px` (CV_8U, optional): pixels showing a structure the model lacks (StructureShaftPixels),
// outlined in yellow.
cv::Mat OverlayPicture(const cv::Mat& frame, const std::vector<Detection>& detections, const cv::Mat& structure_px = cv::Mat());
// Range coloured red (near) to blue (far), black where the model has no surface.
cv::Mat DepthPicture(const cv::Mat& range);

}  // namespace wami

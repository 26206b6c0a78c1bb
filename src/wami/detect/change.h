// Per-frame change detection: a signed z-score per pixel (observed grey level against a predicted
// background and its spread), then blobs: pixels above a z threshold, connected (gaps of merge_gap_px
// closed), scored by sqrt(sum z^2) (an energy detector: a target's pixels add up, isolated noise pixels
// do not), sized and classed from the local ground sample distance, geolocated through the depth map.
//
// Frames and units: pixels in the frame's image (camera.h conventions); world = dataset CRS - origin,
// metres; areas in square metres; grey levels of the frame.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <deque>
#include <opencv2/core.hpp>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/sensor/ray_grid.h"
#include "wami/texture/render.h"

namespace wami {

struct BlobOptions {
  double threshold = 20.0;         // a blob's score, sqrt(sum of z^2 over its pixels), must reach this
  double dismount_threshold = 0;   // a blob classed dismount must reach this instead (0 = threshold)
  double grow_threshold = 3.0;     // |z| of the pixels that make up blobs
  int merge_gap_px = 1;            // blobs closer than this many pixels merge
  double suppress_radius_m = 3.0;  // a blob within this of a stronger one is the same target (its shadow, a split)
  double min_vehicle_area_m2 = 2.0;   // vehicles: about 4.5 x 1.8 m, seen with their shadow
  double max_vehicle_area_m2 = 45.0;
  double max_vehicle_length_m = 14.0;
  double min_dismount_area_m2 = 0.05;  // dismounts: about 0.5 m across, with a shadow
  double max_dismount_area_m2 = 2.0;
  double max_dismount_length_m = 3.5;
  int max_blobs = 2000;            // per frame; beyond this the frame is flagged as changed as a whole
  double occluder_step_m = 5.0;    // a blob pixel within 2 px of model surface this much nearer the camera lies at an
                                   // occluding edge (Detection::at_occluder)
  double split_length_m = 8.5;     // a vehicle blob this long, cut in two along it, is two cars where a confirmed moving track
                                   // expects one of them (ExtractBlobs' `predicted`): two merged cars (0 = off)
  double faint_snr = 8.0;          // 3d, tracked: a change no blob holds, found by a matched filter (FaintDetections) at
                                   // this SNR or more, is a faint candidate (0 = off)
  double faint_side_m = 2.0;       // ... the filter's square box, m on the ground
  double DismountThreshold() const { return dismount_threshold > 0 ? dismount_threshold : threshold; }
  double ThresholdFor(const std::string& cls) const { return cls == "dismount" ? DismountThreshold() : threshold; }
  void Check() const;              // throws InvalidOption naming the field
};

struct Detection {
  std::int64_t frame = 0;
  double u = 0, v = 0;          // pixel of the blob's z-weighted centroid
  double score = 0;             // sqrt(sum of z^2) over the blob's pixels (one pixel at z: |z|)
  std::string cls;              // "vehicle" or "dismount"
  Eigen::Vector3d world = Eigen::Vector3d::Zero();  // where the centroid's ray meets the model (or ground plane)
  Eigen::Vector3d eye = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());  // that ray's camera centre (NaN: unknown, e.g. read from a CSV)
  double ground_z = std::numeric_limits<double>::quiet_NaN();  // the scene's ground plane height (world z) under it (NaN: unknown)
  double area_m2 = 0, length_m = 0, width_m = 0;
  int pixels = 0;
  bool bright = true;           // brighter than the background (else darker)
  bool clipped = false;         // the blob touches the image border: part of it may lie beyond, and its centroid moves with the border
  bool at_occluder = false;     // the blob touches an occluding edge of the model (blobs.occluder_step_m): part of what
                                // changed may be hidden, and the hidden part changes as the camera moves
  bool weak = false;            // scored below blobs.threshold (from track.weak_factor of it): only a confirmed track may take it
  bool faint = false;           // no blob: a matched filter's faint change (FaintDetections), its score the SNR; weak, and taken
                                // only by a track at track.faint_min_speed_mps or more
  std::int64_t for_track = -1;  // a guided detection (GuidedDetection) made for this confirmed track: only it may take it
  bool interpolated = false;    // no blob: a confirmed track's position on a frame it missed, between two of its detections (track.fill_gaps)
  std::int64_t track = -1;      // the mover track it belongs to (track.h), -1 when not tracked
};

struct BlobStats {
  int blobs = 0;                // components with a seed above the threshold of extraction (half blobs.threshold when tracking, track.weak_factor)
  int rejected_small = 0, rejected_large = 0, rejected_shape = 0, suppressed = 0;
  int split = 0;                // vehicle blobs split where a track expects one of two merged cars (blobs.split_length_m)
  bool saturated = false;       // more than max_blobs: nothing reported for the frame
};

// Blobs of `z` (CV_32F, NaN = no prediction) as detections. Ground sample distance and geolocation per
// pixel come from `range` (CV_32F metres from the camera centre, NaN where unknown) through `rays` and
// the frame's pose; where the range is unknown, from the plane z = ground_z. `predicted` (work frame x, y):
// where confirmed moving tracks expect their movers, for splitting merged cars (blobs.split_length_m; none:
// no split).
std::vector<Detection> ExtractBlobs(const cv::Mat& z, const cv::Mat& range, const RayGrid& rays,
                                    const Rigid3d& cam_from_world, double ground_z, const BlobOptions& options,
                                    std::int64_t frame, BlobStats* stats = nullptr, const std::vector<Eigen::Vector2d>* predicted = nullptr);

// Faint changes that no blob holds (a dark car on a road nearly its grey: every pixel at z -2, under the
// growth threshold): local maxima of a matched filter over the whole frame. Per pixel, the z of a square box
// about o.faint_side_m on the ground (reaching round(faint_side_m / 2 / GSD) pixels either side of the pixel,
// the ground sample distance taken at the image centre), each clamped to +-o.grow_threshold (a stronger pixel
// was the blobs' to find), summed less the mean of the predicted pixels of a box about 8x as wide (taken over
// blocks of half the box's side: a region's shared offset, such as a road the model holds a little
// brighter), over the square root of its pixels; |that| of o.faint_snr or more, and the largest within a
// box 2 px wider. Boxes that leave the image or hold an unpredicted pixel are not considered, nor a maximum
// within o.suppress_radius_m of a blob in `blobs` (world) scoring veto_score or more (a weaker one, such as
// a dismount's blob below a car track's weak floor, holds no car), or of a stronger maximum. Each is a weak
// vehicle detection marked faint, its score the SNR, placed as ExtractBlobs places a blob (world, eye,
// ground_z), its area the box's. Empty when o.faint_snr is 0. Runs on the calling thread's task arena.
std::vector<Detection> FaintDetections(const cv::Mat& z, const cv::Mat& range, const RayGrid& rays, const Rigid3d& cam_from_world,
                                       double ground_z, const BlobOptions& o, const std::vector<Detection>& blobs,
                                       std::int64_t frame, double veto_score = 0);

// A faint mover where a track predicts one: the placement within radius_m of `predicted` (world) of a
// footprint length_m x width_m along `heading` (unit world x, y) that maximises |sum z| over its pixels.
// nullopt when that matched-filter SNR, |sum z| / sqrt(pixels), is below min_snr, when the prediction is
// off the image. Pixels above strong_z (a change the blobs had their chance at; infinity: none) add nothing, and placements
// where over a third of the footprint is such, or under three quarters of it has a prediction, are not
// considered. The detection's score is
// the SNR, its pixels the footprint's, its position the footprint's centre (placed as ExtractBlobs does),
// clipped when part of the footprint lies beyond the image.
std::optional<Detection> GuidedDetection(const cv::Mat& z, const cv::Mat& range, const RayGrid& rays, const Rigid3d& cam_from_world,
                                         double ground_z, const Eigen::Vector3d& predicted, const Eigen::Vector2d& heading,
                                         double length_m, double width_m, double radius_m, double min_snr, double strong_z,
                                         std::int64_t frame);

struct ModelChangeOptions {
  int neighbourhood_px = 1;      // residual against the closest prediction within +-n px: absorbs model misregistration
  double depth_edge_m = 2.0;     // where the rendered range varies more than this within +-n px (an occlusion edge), a
                                 // pixel may mix the near and far surfaces: any grey level between the neighbourhood's
                                 // predictions is no change (0 = off)
  double spread_floor_grey = 1.5; // sigma never below this (grey levels of the model)
  double filled_spread_factor = 3; // texels filled from neighbours are trusted this much less
  double guessed_spread_factor = 1; // texels on the texture model's ground skirt (a surface guessed beyond the mesh)
  int fit_samples = 20000;       // about this many evenly strided pixels feed the frame's gain/offset fit (2 unknowns)
  void Check() const;
};

struct ModelChange {
  cv::Mat z;                     // CV_32F signed z-score; NaN where the model predicts nothing
  double gain = 1, offset = 0;   // frame = gain * model + offset
  double fit_sigma = 0;          // grey levels
  bool normalised = false;
};

// The 3D method: `view` is the textured model rendered from the frame's camera (expected, spread,
// q05/q95, mask). Positive deviations are scaled by the upper tail of the texel's distribution
// ((q95 - median) / 1.645, so glinting texels tolerate their glints), negative ones by the lower tail.
// At occlusion edges (view.range spread over depth_edge_m within the neighbourhood) the deviation is from
// the interval the neighbourhood's predictions span: the edge pixel sees part of each surface.
// Runs its rows in parallel in the calling task arena.
ModelChange ChangeAgainstModel(const cv::Mat& frame_grey, const RenderedView& view, const ModelChangeOptions& options);

// A vertical cylinder where the model has no surface (a tall structure the reconstruction missed: a stack),
// world frame, metres.
struct StructureShaft {
  Eigen::Vector2d at = Eigen::Vector2d::Zero();  // the axis's x, y
  double bottom_z = 0, top_z = 0;                 // its extent in height
  double radius_m = 0;
};

// The pixels (CV_8U, 255) whose ray meets one of `shafts` before it meets the model (`range`: metres from
// the camera centre along the pixel's ray, NaN on a miss): they show the structure, which the model cannot
// predict, over the ground it renders there (detect does not search them).
cv::Mat StructureShaftPixels(const std::vector<StructureShaft>& shafts, const RayGrid& rays, const Rigid3d& cam_from_world,
                             const cv::Mat& range);

// A change that was already there a while ago at the same place is not moving (a car parked or stopped
// since the model learned the scene). Keeps the detections of recent frames (the last 64).
class StationaryFilter {
 public:
  StationaryFilter(double lookback_s, double radius_m) : lookback_s_(lookback_s), radius_m_(radius_m) {}
  // Drops from *detections those within radius_m (ground distance) of a detection of the latest frame
  // at least lookback_s older; returns how many it dropped. Remembers all of them for later frames.
  int Apply(double time_s, std::vector<Detection>* detections);

 private:
  double lookback_s_, radius_m_;
  std::deque<std::pair<double, std::vector<Detection>>> history_;  // (time, every detection)
};

}  // namespace wami

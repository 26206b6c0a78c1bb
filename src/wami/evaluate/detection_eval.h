// Scores of `wami detect` against the simulator's movers (truth/movers.csv).
//
// Targets: movers that move (truth `moving`) and are at least `min_visible` visible in the frame.
// Matching, per frame, in pixels: a detection matches a mover within radius_m / GSD pixels of its truth
// pixel (GSD = the truth camera's distance to the mover / focal length), one to one: the pairs with a
// target first (`targets_first`), nearest first among them, then the rest nearest first. A blob merged
// with a standing car as a moving one passes it is the moving car's hit, not a false alarm on the
// standing one and a miss of the moving one (nearest first over all movers, before 2026-12-24, scored it so).
// A detection matched to a target is a hit; matched to a mover that is parked, or that moves on no frame
// within `still_window_s` of this one, it is a false alarm (a standing car or person reported as moving);
// matched to another mover (one just stopping or starting, one mostly hidden) it is ignored; unmatched but within twice the radius of a mover it is an extra blob of that mover (its
// shadow, a split), counted apart and not as a false alarm; otherwise it is a false alarm. False alarms per frame per km^2 of the frame's ground
// footprint (image corners on the truth DSM's median height). "Near tall structures": the false alarm's
// ground position lies within `tall_radius_m` of DSM relief (max - min) above `tall_relief_m`.
#pragma once

#include <cstdint>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "wami/detect/change.h"
#include "wami/io/cameras_io.h"
#include "wami/scene/dataset.h"
#include "wami/scene/raster.h"

namespace wami {

struct TruthMover {
  std::int64_t frame = 0;
  int id = 0;
  std::string cls;               // "vehicle" or "dismount"
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();  // CRS
  double u = 0, v = 0, visible = 0;
  bool moving = false, parked = false;
  double speed_mps = std::numeric_limits<double>::quiet_NaN();  // NaN where the file has no speed column
};
// Throws FileError naming the file on a malformed row.
std::vector<TruthMover> ReadMoversCsv(const std::filesystem::path& path);

struct DetectionScoreOptions {
  double vehicle_radius_m = 3.0;   // match radius for vehicles
  double dismount_radius_m = 1.5;  // match radius for dismounts
  double min_visible = 0.5;        // targets: at least this visible
  double still_window_s = 2.0;     // a mover not moving on any frame within this of a detection's stands (see above)
  bool targets_first = true;       // match detections to targets before other movers (false: nearest first over all)
  double tall_relief_m = 15;       // "tall structure": DSM relief above this ...
  double tall_radius_m = 25;       // ... within this distance
  std::vector<double> roc_thresholds = {4, 6, 8, 10, 12, 15, 20, 25, 30, 40, 60};
  std::vector<double> speed_bins_mps = {1, 2, 3, 5, 10};  // Pd per class is also given between these speeds (a minimum detectable velocity)
};

// What the scorer made of one detection (the report's counts at threshold 0 are over these).
struct DetectionOutcome {
  const Detection* detection = nullptr;
  std::string outcome;         // "hit" (a target), "ignored" (another mover: just stopping or starting, mostly
                               // hidden), "extra" (a second blob near a mover) or "false_alarm"
  int mover = -1;              // the mover it matched (TruthMover::id), -1 none
  bool near_tall = false;      // a false alarm near a tall structure
  bool on_standing = false;    // a false alarm on a parked or standing mover
};

// `frames`: the frames detection processed; `dsm`: the truth DSM (CRS) or empty for no footprint areas
// and no near-tall statistics. `outcomes` (optional): each scored detection's outcome, in frame order.
nlohmann::ordered_json ScoreDetections(const std::vector<Detection>& detections, const std::vector<TruthMover>& movers,
                                       const CameraSet& truth_cameras, const Dataset& dataset,
                                       const std::vector<std::int64_t>& frames, const Raster& dsm,
                                       const DetectionScoreOptions& options = {},
                                       std::vector<DetectionOutcome>* outcomes = nullptr);

// The outcomes as CSV: frame, u, v, score, class, track, outcome, mover, near_tall, on_standing.
std::string DetectionOutcomesCsv(const std::vector<DetectionOutcome>& outcomes);

}  // namespace wami

// `wami import`: a folder of frames with one AFRL POS record each (CLIF 2006/2007) into a dataset.
//
// The POS files do not say their altitude unit, so it is verified against what a persistent-surveillance
// collection must satisfy: the camera stares at one place on the ground. For each unit (metres, feet)
// the optical axes of all frames, from the GPS/INS through the nominal mount, are intersected with a
// ground plane whose height is searched within a plausible band ([ground_min_m, ground_max_m] and at
// least 300 m below the aircraft); the unit whose aim points cluster tightest is taken. (Without the
// band both units fit equally: scaling the altitude only moves the point the axes converge on up or
// down.) The same measure is reported for reversed roll and pitch signs, as evidence about the
// attitude convention, which is taken as `attitude_signs` says (AFRL: roll right wing down positive).
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "wami/scene/dataset.h"

namespace wami {

struct ImportOptions {
  std::string images;                 // folder of frames (jpg, png, tif), named like the POS files
  std::string pos;                    // folder of POS records, one .txt per frame
  double focal_px = 3750.0;           // nominal focal length (CLIF 2007 camera 0 at x4 downsampling)
  std::string altitude_unit = "auto"; // auto, m or ft
  std::string attitude_signs = "+roll+pitch";  // how to read the POS roll/pitch: as written or reversed
  double ground_min_m = -500;         // plausible ground heights (ellipsoidal) for the unit check
  double ground_max_m = 4000;
  std::string crs;                    // projected CRS of the dataset; empty: the UTM zone of the first frame
  double mount_roll_deg = 0;          // nominal sensor-to-airframe mount (boresight) angles
  double mount_pitch_deg = 0;
  double mount_yaw_deg = 0;
  void Check() const;  // throws InvalidOption naming the field
  template <class V> void VisitFields(V& v) {
    v("focal_px", focal_px, "nominal focal length, pixels");
    v("altitude_unit", altitude_unit, "POS altitude unit: auto, m or ft");
    v("attitude_signs", attitude_signs, "POS roll/pitch signs: +roll+pitch, -roll+pitch, +roll-pitch, -roll-pitch");
    v("ground_min_m", ground_min_m, "lowest plausible ground height for the unit check");
    v("ground_max_m", ground_max_m, "highest plausible ground height for the unit check");
    v("crs", crs, "projected CRS; empty: UTM zone of the first frame");
    v("mount_roll_deg", mount_roll_deg, "nominal mount roll");
    v("mount_pitch_deg", mount_pitch_deg, "nominal mount pitch");
    v("mount_yaw_deg", mount_yaw_deg, "nominal mount yaw");
  }
};

struct ImportHypothesis {
  std::string altitude_unit;   // "m" or "ft"
  std::string attitude_signs;  // "+roll+pitch", ...
  double ground_z = 0;         // ground plane height of the tightest cluster (ellipsoidal, m)
  double spread_m = 0;         // RMS distance of the aim points from their mean
};

struct ImportReport {
  int frames = 0;
  int skipped = 0;                       // POS records without a readable frame
  std::vector<std::string> problems;     // what was skipped and why
  std::string crs;
  double duration_s = 0, frame_rate_hz = 0;
  double mean_altitude_m = 0;            // above the ellipsoid, in the chosen unit
  std::vector<ImportHypothesis> hypotheses;  // every unit x sign reading, sorted, best first
  ImportHypothesis chosen;               // the best unit with the configured signs
  bool ambiguous = false;                // the other unit (same signs) within 1.5x of the chosen spread
  nlohmann::ordered_json ToJson() const;
};

// Reads the folders, writes `out/dataset.json` (frames referenced relative to `out`) and
// `out/import_report.json`. Throws FileError for unreadable input, InvalidOption for bad options.
ImportReport ImportPosCollection(const ImportOptions& options, const std::filesystem::path& out);

}  // namespace wami

// `wami run`: the stages chained over one output folder, each skipped when its outputs are up to date
// with its inputs and options, and a report people would rather look at than read.
//
// Output folder layout:
//   sim/                 the simulated collection with its truth (with --preset)
//   run_state/<stage>.json   what each finished stage was computed from (fingerprint) and produced
//   report.html, report_files/*.png   the report
//   summary.json         every stage's status, time and figures
// A stage's state file is written only after all of its outputs, so a killed run resumes at the stage it
// was in, and nothing finished is recomputed.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace wami {

struct RunOptions {
  std::string dataset;     // input dataset (folder or dataset.json); empty when simulating
  std::string preset;      // simulate first with this preset (demo, test, clif); empty: use `dataset`
  std::string sim_config;  // simulator JSON config (with a preset)
  std::vector<std::pair<std::string, std::string>> sim_overrides;  // simulator options (dotted name, value)
  std::string out;         // output folder
  bool force = false;      // recompute every stage even when up to date
  int threads = 0;         // worker threads, 0 = all cores
  // With a reference LIDAR, where the images hold the focal length to no better than 0.05 % (a narrow
  // field of view): the calibration is reconstructed and georegistered once (and textured, its true ortho
  // registered to the reference ortho, when the dataset has one: that scale is the cameras' frame's), and
  // when the registration's scale differs from 1 by more than twice its 1-sigma the calibration is run
  // again with the focal length that scale implies (docs/calibrate.md, "The focal length from the LIDAR's
  // scale", "... from the ortho's scale").
  bool lidar_focal = true;
  void Check() const;      // throws InvalidOption naming the field
};

struct StageRecord {
  std::string name;
  std::string status;  // "done", "up to date", "not built yet", "failed"
  double seconds = 0;  // of the computation (0 when up to date)
  std::string note;
  nlohmann::ordered_json summary = nlohmann::ordered_json::object();
};

struct RunReport {
  std::vector<StageRecord> stages;
  std::string dataset_path;
  std::string report_html;
  double total_seconds = 0;
  double peak_memory_mb = 0;  // peak resident set of the process so far (getrusage)
  std::vector<std::string> failures;  // stages that failed ("stage: why"); the run exits non-zero
  nlohmann::ordered_json ToJson() const;
};

RunReport RunPipeline(const RunOptions& options);

// Stable 64-bit fingerprint (FNV-1a) of a JSON value's canonical dump, as 16 hex digits.
std::string Fingerprint(const nlohmann::json& value);

}  // namespace wami

// `wami simulate`: a CLIF-like synthetic WAMI collection with complete ground truth.
//
// Writes, under the output folder (docs/simulator.md describes every file):
//   dataset.json               the collection as a real one would look (nominal intrinsics, GPS/INS)
//   frames/frame_NNNNNN.png    8-bit frames
//   reference/lidar.las        LIDAR-epoch first returns (LAS 1.4, CRS WKT)
//   reference/ortho.tif        reference orthophoto (another time of day and season)
//   truth/...                  cameras (JSON and COLMAP text), meshes, DSM, classes, ortho, movers CSV
//   simulate_report.json       what was made and how long it took
// dataset.json is written last: a folder without it is an interrupted run.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "wami/simulate/sim_options.h"

namespace wami {

struct SimulateReport {
  std::string out_dir;
  int frames = 0, width = 0, height = 0, samples_per_pixel = 0, threads = 0;
  std::size_t static_triangles = 0, lidar_points = 0;
  int buildings = 0, stacks = 0, trees = 0, vehicles = 0, parked = 0, dismounts = 0;
  double render_seconds = 0;        // frames only (rays, shading, sensor model), not file writing
  double render_mpx_per_s = 0;      // output pixels per second of render_seconds
  double total_seconds = 0;
  nlohmann::ordered_json stage_seconds = nlohmann::ordered_json::object();
  nlohmann::ordered_json ToJson() const;
};

// `threads` <= 0: all cores. `progress`: show frames done, rate and ETA on stderr.
SimulateReport Simulate(const SimulateOptions& options, const std::filesystem::path& out_dir, int threads = 0,
                        bool progress = true);

}  // namespace wami

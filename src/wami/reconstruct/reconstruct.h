// `wami reconstruct`: dense per-pixel 3D from a calibrated collection (paper section 2).
//
// Reference frames are spread evenly over the collection. For each, a DepthFilter over all its pixels
// is updated by the frames around it, one at a time, in order of increasing viewing-angle difference
// (the order in which a live orbit brings them: small baselines first, which resolve coarse height,
// then wider ones that sharpen it). The references' depth maps are fused into one cloud with per-point
// uncertainty, gridded into a 2.5D mesh and DEM, and written with the DEM's uncertainty and a DTED tile.
//
// Inputs: the dataset (images + metadata) and a camera file (wami.cameras: `wami calibrate`'s output).
// Outputs in the dataset's CRS (docs/reconstruct.md).
#pragma once

#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <vector>

#include "wami/io/cameras_io.h"
#include "wami/reconstruct/depth_filter.h"
#include "wami/reconstruct/fusion.h"
#include "wami/reconstruct/surface.h"
#include "wami/scene/dataset.h"

namespace wami {

struct ReconstructOptions {
  int references = 8;             // reference frames, spread evenly over the frames with cameras
  int max_neighbours = 16;        // frames that update each reference's filters
  double max_baseline_deg = 50;   // widest viewing-angle difference between a reference and a frame it uses
  double min_baseline_deg = 0.5;  // frames nearer in angle add nothing and are skipped
  double scale = 1.0;             // image scale used for matching (0.5: half resolution, a quarter of the work)
  double smoothing_sigma_px = 0.7;  // Gaussian smoothing of the frames before matching, px
  double ground_z = std::numeric_limits<double>::quiet_NaN();  // terrain prior plane (world z); NaN: the camera file's terrain_z, else the stare geometry
  std::int64_t seed = 1;          // particle draws
  bool dted = true;               // also write a DTED level 2 tile
  DepthFilterOptions filter;
  FusionOptions fusion;
  SurfaceOptions surface;
  template <class V>
  void VisitFields(V& v) {
    v("references", references, "reference frames, spread evenly over the collection");
    v("max_neighbours", max_neighbours, "frames that update each reference's filters");
    v("max_baseline_deg", max_baseline_deg, "widest viewing-angle difference to a reference, deg");
    v("min_baseline_deg", min_baseline_deg, "frames nearer in angle are skipped, deg");
    v("scale", scale, "image scale used for matching, (0, 1]");
    v("smoothing_sigma_px", smoothing_sigma_px, "Gaussian smoothing before matching, px");
    v("ground_z", ground_z, "terrain prior plane, world z; NaN = the camera file's terrain_z, else the stare geometry");
    v("seed", seed, "seed of the particle draws");
    v("dted", dted, "also write a DTED level 2 tile");
    v.Section("filter", filter);
    v.Section("fusion", fusion);
    v.Section("surface", surface);
  }
  void Check() const;
};

struct ReferenceReport {
  std::int64_t frame_id = 0;
  std::vector<std::int64_t> neighbours;  // in the order they updated the filters
  std::vector<double> baselines_deg;
  double informed_fraction = 0;  // mean over the frames
  double seconds = 0;
};

struct ReconstructReport {
  std::vector<ReferenceReport> references;
  std::vector<std::string> warnings;
  FusionStats fusion;
  double ground_z = 0;
  std::size_t points = 0, mesh_vertices = 0, mesh_faces = 0;
  int dem_cols = 0, dem_rows = 0;
  double filter_seconds = 0, fusion_seconds = 0, surface_seconds = 0, total_seconds = 0;
  double input_megapixels = 0;      // W x H of every frame that updated a filter, summed
  double megapixels_per_second = 0; // input_megapixels / filter_seconds
  double peak_filter_bytes = 0;     // particle state of one reference frame
  std::string dted_file;
  nlohmann::ordered_json ToJson() const;
};

struct ReconstructResult {
  std::vector<DepthMap> depth_maps;
  PointCloud cloud;      // world frame (CRS - origin)
  HeightGrid grid;       // world frame
  TriangleMesh mesh;     // world frame
  ReconstructReport report;
};

ReconstructResult Reconstruct(const ReconstructOptions& options, const Dataset& dataset, const CameraSet& cameras,
                              int threads = 0);

// Writes out/cloud.las, cloud.ply, mesh.ply, mesh.obj (CRS coordinates minus the stated offset), dem.tif,
// dem_le90.tif, the DTED tile, depth/ (per reference: depth and le90 as float GeoTIFF-less TIFFs) and
// reconstruct_report.json. Each file is written under a temporary name and renamed.
void WriteReconstruction(const std::filesystem::path& out, const ReconstructOptions& options, const Dataset& dataset,
                         ReconstructResult& result);

}  // namespace wami

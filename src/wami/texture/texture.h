// `wami texture` and `wami render`: the statistical texture model of a mesh from every frame of a
// calibrated collection (paper section 4), and renders of it to cameras and true orthophotos.
//
// Inputs: dataset (images + metadata), cameras (wami.cameras), a mesh in the dataset's CRS (PLY/OBJ as
// `wami reconstruct` writes it). Everything inside runs in the world frame (CRS - dataset origin), metres.
// Outputs (docs/texture.md): texture_model.bin, ortho.tif (true ortho GeoTIFF: expected grey, spread,
// height), ortho.png, oblique.png, texture_report.json.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "wami/io/cameras_io.h"
#include "wami/raycast/ray_scene.h"
#include "wami/scene/dataset.h"
#include "wami/scene/point_cloud.h"
#include "wami/scene/raster.h"
#include "wami/texture/render.h"
#include "wami/texture/texture_model.h"

namespace wami {

struct TextureOptions {
  double texel_size_m = 0;        // texel leg length; 0 = the collection's median ground sample distance
  int max_texel_resolution = 64;  // most texels along a triangle's longest edge (bounds long wall slivers)
  int frame_step = 1;             // every n-th frame with a camera feeds the model
  double view_azimuth_deg = 0;    // with view_halfwidth_deg < 180: only frames looking from within that of this
                                  // azimuth (their camera as seen from where they look; clockwise from grid north)
  double view_halfwidth_deg = 180;  // 180: frames from every direction
  int view_sectors = 0;           // N >= 2: also N models, of the frames looking from within 360/N deg of azimuth
                                  // -180 + k 360/N (each frame feeds two), beside the model as view_sector_<k>.bin,
                                  // for wami detect to choose among by each frame's direction (0 = none)
  int fill_passes = 8;            // rings of triangles over which never-seen texels borrow a value
  double ortho_gsd_m = 0;         // true-ortho pixel size; 0 = the texel size
  double oblique_elevation_deg = 45;  // the oblique picture's view elevation
  bool ground_skirt = true;       // a ground surface where the frames see beyond the mesh (ground_skirt.h)
  double skirt_cell_m = 4;        // its grid spacing
  double skirt_holes_max_m2 = 200;  // it also fills holes inside the mesh up to this area, m^2 (0 = none)
  TextureSampling sampling;
  template <class V>
  void VisitFields(V& v) {
    v("texel_size_m", texel_size_m, "texel leg length, m; 0 = median ground sample distance");
    v("max_texel_resolution", max_texel_resolution, "most texels along a triangle edge");
    v("frame_step", frame_step, "every n-th frame with a camera feeds the model");
    v("view_azimuth_deg", view_azimuth_deg, "with view_halfwidth_deg < 180: the direction the frames must look from, deg clockwise from grid north");
    v("view_halfwidth_deg", view_halfwidth_deg, "frames looking from within this of view_azimuth_deg feed the model, deg (180 = all)");
    v("view_sectors", view_sectors, "also this many models by view direction (view_sector_<k>.bin) for wami detect to choose among, >= 2 (0 = none)");
    v("fill_passes", fill_passes, "triangle rings over which unseen texels borrow a value");
    v("ortho_gsd_m", ortho_gsd_m, "true ortho pixel size, m; 0 = the texel size");
    v("oblique_elevation_deg", oblique_elevation_deg, "elevation of the oblique picture, deg");
    v("ground_skirt", ground_skirt, "add a ground surface where the frames see beyond the mesh");
    v("skirt_cell_m", skirt_cell_m, "ground skirt grid spacing, m");
    v("skirt_holes_max_m2", skirt_holes_max_m2, "the ground skirt also fills holes inside the mesh up to this area, m^2 (0 = none)");
    v("sampling.depth_tolerance_m", sampling.depth_tolerance_m, "visibility: range within this of the depth buffer, m");
    v("sampling.max_incidence_deg", sampling.max_incidence_deg, "skip texels seen more grazing than this, deg");
    v("sampling.two_sided", sampling.two_sided, "also sample faces seen from behind (inconsistent winding)");
    v("sampling.min_fit_texels", sampling.min_fit_texels, "gain/offset fit needs this many modelled texels");
    v("sampling.fit_stride", sampling.fit_stride, "every n-th seen texel feeds the gain/offset fit");
  }
  void Check() const;
};

struct TextureReport {
  std::size_t triangles = 0, texels = 0;
  double texel_size_m = 0;
  std::vector<FrameObservation> frames;  // this run's frames, in order
  std::vector<std::string> warnings;
  double observed_area_fraction = 0;  // of the mesh's area, texels with own observations
  double filled_area_fraction = 0;    // texels valued from neighbours
  double median_observations = 0;     // per observed texel
  double median_spread = 0;           // grey levels, observed texels
  std::size_t skirt_triangles = 0;  // of the ground skirt added beyond the mesh
  double skirt_area_m2 = 0;
  double model_bytes = 0;
  double input_megapixels = 0, accumulate_seconds = 0, megapixels_per_second = 0;
  double total_seconds = 0;
  struct ViewSector {
    double azimuth_deg = 0, halfwidth_deg = 0;
    std::size_t frames = 0;  // 0: no frame looks from it, no file
    std::string file;        // beside texture_model.bin
  };
  std::vector<ViewSector> view_sectors;  // options.view_sectors
  nlohmann::ordered_json ToJson() const;
};

// The model with what renders need: its ray scene and statistics.
struct TexturedModel {
  std::unique_ptr<TextureModel> model;
  std::unique_ptr<RayScene> scene;
  TexelStats stats;
  TexturedSurface surface() const { return {&model->atlas(), &stats, model->skirt_face_flags().empty() ? nullptr : &model->skirt_face_flags()}; }
};

// Builds a model from the mesh (CRS coordinates; shifted into the world frame here), or adds this
// collection's frames to `existing` (frames it already holds are skipped). Frames without a camera are
// skipped with a warning. `holdout` frames are left out (for evaluation).
TexturedModel BuildTexture(const TextureOptions& options, const Dataset& dataset, const CameraSet& cameras,
                           const TriangleMesh& mesh_crs, std::unique_ptr<TextureModel> existing, TextureReport* report,
                           int threads = 0, const std::vector<std::int64_t>& holdout = {});

// options.view_sectors models of the mesh (CRS coordinates), built one at a time as BuildTexture does with
// view_azimuth_deg -180 + k 360/N and view_halfwidth_deg 360/N, saved as out/view_sector_<k>.bin; sectors
// that no frame looks from are listed with 0 frames and no file. Appends to report->view_sectors.
void WriteViewSectors(const TextureOptions& options, const Dataset& dataset, const CameraSet& cameras,
                      const TriangleMesh& mesh_crs, const std::filesystem::path& out, TextureReport* report, int threads = 0);

// Loads texture_model.bin and prepares it for rendering.
TexturedModel LoadTexturedModel(const std::filesystem::path& path, int fill_passes = 8, int threads = 0);

// The mesh's north-up bounding grid at `gsd`.
OrthoGrid OrthoGridOver(const TextureModel& model, double gsd);
// A true ortho as a GeoTIFF raster: bands expected, spread, height (float32, NaN nodata), CRS coordinates.
Raster OrthoRaster(const RenderedView& view, const OrthoGrid& grid, const Eigen::Vector3d& origin, const std::string& crs_wkt);
// 8-bit picture of a rendered intensity, stretched from its 1st to 99th percentile (NaN = dark slate).
cv::Mat IntensityPicture(const cv::Mat& expected);
// A virtual pinhole camera `width` pixels wide looking at the mesh's median vertex from azimuth/elevation
// (deg), framing 97 % of the vertices.
std::pair<Camera, Rigid3d> ViewpointCamera(const TextureModel& model, double azimuth_deg, double elevation_deg, int width);

// The model's true ortho (options.ortho_gsd_m, 0: its texel size) as a GeoTIFF raster (OrthoRaster); `view`
// (optional) gets the render.
Raster TrueOrthoRaster(const TextureOptions& options, const TexturedModel& textured, int threads = 0, RenderedView* view = nullptr);

// Writes texture_model.bin, ortho.tif, ortho.png, oblique.png and texture_report.json into `out`.
void WriteTexture(const std::filesystem::path& out, const TextureOptions& options, const TexturedModel& textured,
                  const TextureReport& report, int threads = 0);

// `wami render`: the model rendered to one camera or as a true ortho, written to `out`:
// perspective: <name>.tif (float32 bands expected, spread, range, normal_x, normal_y, normal_z; NaN
// nodata), <name>.png (intensity picture), <name>_mask.png (255 observed, 160 filled, 80 unknown, 0 no
// surface); ortho: ortho.tif (GeoTIFF bands expected, spread, height), ortho.png.
struct RenderRequest {
  std::filesystem::path model;         // texture_model.bin, or the folder holding it
  std::filesystem::path cameras;       // wami.cameras file (perspective renders)
  std::optional<std::int64_t> frame;   // its frame to render; unset: the file must hold exactly one
  bool ortho = false;
  double gsd_m = 0;                    // ortho pixel size, metres; 0 = the texel size
  std::filesystem::path out;
  int threads = 0;
};
nlohmann::ordered_json RenderToFiles(const RenderRequest& request);

}  // namespace wami

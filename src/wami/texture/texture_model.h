// The statistical texture model (paper section 4): for every texel of the mesh, a histogram of the
// grey levels seen at it from every frame that sees it, after the frame's photometric normalisation.
//
// - Visibility: the frame's depth buffer (rendered by ray casting the same mesh); a texel is seen when its
//   range is within a tolerance of the buffer at its pixel, and the view is not too grazing.
// - Photometric normalisation: grey level o of a frame = gain * m + offset, with m the model's median at
//   the texels the frame sees, fitted by least squares with two rounds of 3-sigma (MAD) rejection. The
//   first frame fixes the scale (gain 1, offset 0); a frame that sees too few modelled texels keeps gain
//   1, offset 0 and is flagged.
// - Histogram: 64 bins of 4 grey levels over [0, 256) per texel, 8-bit counts; when a bin would pass 255
//   the texel's counts are halved, so the model keeps its shape and slowly forgets (a persistent stare
//   can run for hours). Quantiles interpolate within a bin. 66 bytes per texel.
// - Incremental: AddFrame any time; Stats() summarises; Save/Load keep the model with its mesh.
//
// Frames and units: mesh vertices in the world frame (dataset CRS - origin), metres, float32; grey levels
// of 8-bit frames (16-bit frames are scaled by 1/256).
#pragma once

#include <tbb/task_arena.h>

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/raycast/ray_scene.h"
#include "wami/sensor/ray_grid.h"
#include "wami/texture/texel_atlas.h"
#include "wami/texture/texel_stats.h"

namespace wami {

inline constexpr int kTextureBins = 64;
inline constexpr float kTextureBinWidth = 256.0f / kTextureBins;

struct TextureSampling {
  double depth_tolerance_m = 0.5;  // visible when range - buffer <= this + 0.75 GSD tan(incidence)
  double max_incidence_deg = 80;   // texels seen more grazing than this (angle to the normal) are skipped
  bool two_sided = false;          // also sample faces seen from behind (meshes with inconsistent winding)
  int min_fit_texels = 500;        // gain/offset are fitted only on at least this many modelled texels
  int fit_stride = 4;              // every n-th seen texel feeds the fit
  int min_fit_count = 1;           // a texel feeds the fit once it has this many observations
};

// One frame's contribution.
struct FrameObservation {
  std::int64_t frame_id = 0;
  double gain = 1, offset = 0;  // observed = gain * model + offset
  bool normalised = false;      // false: too few modelled texels (first frame, new ground): gain 1, offset 0
  std::uint32_t texels_seen = 0;
  std::uint32_t fit_candidates = 0;  // seen texels the model already held (every fit_stride-th)
  std::uint32_t fit_texels = 0;      // of those, the fit's inliers
  double fit_rms = 0;           // grey levels, inliers of the fit
  double seconds = 0;
  double view_azimuth_deg = std::numeric_limits<double>::quiet_NaN();  // ViewAzimuthDeg of its camera (NaN: a model
                                                                         // saved before 2026-12-24 did not keep it)
};

// The direction a frame looks from: the azimuth of its camera seen along its optical axis reversed, degrees
// clockwise from grid north (world y), in (-180, 180]. A camera south of what it looks at: 180.
double ViewAzimuthDeg(const Rigid3d& cam_from_world);
// Whether a view azimuth lies within halfwidth_deg of centre_deg, around the circle (NaN: never).
bool LooksFromWithin(double view_azimuth_deg, double centre_deg, double halfwidth_deg);

// What a saved model says of itself without its mesh and histograms (TextureModel::ReadSummary).
struct TextureModelSummary {
  std::string crs;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  std::vector<FrameObservation> frames;  // with their view azimuths (NaN before version 3)
};

class TextureModel {
 public:
  // The mesh (world frame) and the texel size; triangles too large for `max_resolution` texels along an
  // edge are subdivided first (the model keeps its own copy). Throws wami::Error on an empty mesh.
  // The last `skirt_vertices` vertices are a ground skirt's (ground_skirt.h): the faces made of them
  // alone are guessed surface, and their texels are kTexelGuessed in Stats().
  TextureModel(std::vector<Eigen::Vector3f> vertices, std::vector<std::array<std::uint32_t, 3>> faces,
               double texel_size_m, int max_resolution, std::uint32_t skirt_vertices = 0);

  // Samples `image` (1-channel 8- or 16-bit, or 3-channel, turned grey) through the camera `rays` at pose
  // `cam_from_world` into every texel it sees. `scene` must be the ray scene of this model's mesh.
  // `exclude` (optional, CV_8U of the image's size): texels seen at its nonzero pixels are not sampled
  // (what detection found changed there, so that movers do not enter the background).
  FrameObservation AddFrame(std::int64_t frame_id, const cv::Mat& image, const RayGrid& rays,
                            const Rigid3d& cam_from_world, const RayScene& scene, const TextureSampling& sampling,
                            tbb::task_arena& arena, const cv::Mat& exclude = cv::Mat());

  // Summary per texel; never-seen texels take the mean of their triangle's seen texels, else of the
  // triangles around them over up to `fill_passes` rings (kTexelFilled), else stay kTexelUnknown.
  TexelStats Stats(int fill_passes, tbb::task_arena& arena) const;

  const TexelAtlas& atlas() const { return atlas_; }
  const std::vector<Eigen::Vector3f>& vertices() const { return vertices_; }
  const std::vector<std::array<std::uint32_t, 3>>& faces() const { return faces_; }
  const std::vector<FrameObservation>& frames() const { return frames_; }
  bool HasFrame(std::int64_t id) const;
  bool IsSkirtVertex(std::uint32_t v) const { return v >= skirt_begin_ && v < skirt_end_; }
  bool IsSkirtFace(std::uint32_t t) const { return !skirt_face_.empty() && skirt_face_[t]; }
  std::size_t skirt_faces() const;
  const std::vector<std::uint8_t>& skirt_face_flags() const { return skirt_face_; }  // per face, or empty
  std::size_t memory_bytes() const;

  // Georeference carried with the model (the renderer's GeoTIFFs need it): products' CRS and origin.
  std::string crs;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();

  // Binary file "WAMITEX1" (docs/texture.md): mesh, skirt range, atlas, frames (with their view azimuths),
  // counts and histograms; atomic write. Version 1 (no skirt) and 2 (no view azimuths) files still load.
  void Save(const std::filesystem::path& path) const;
  // Throws FileError naming the file on a wrong magic or version, truncation or inconsistent counts.
  static TextureModel Load(const std::filesystem::path& path);
  // The CRS, origin and frames of a saved model, read without the rest (a few KB of a file of hundreds of
  // MB). Throws FileError as Load does on a wrong magic or version or a truncated file.
  static TextureModelSummary ReadSummary(const std::filesystem::path& path);

  // Quantile q in [0, 1] of one texel's histogram (NaN when empty).
  float Quantile(std::uint32_t texel, float q) const;

 private:
  TextureModel() = default;
  std::vector<Eigen::Vector3f> vertices_;
  std::vector<std::array<std::uint32_t, 3>> faces_;
  TexelAtlas atlas_;
  std::vector<std::uint8_t> bins_;     // texel_count x kTextureBins
  std::vector<std::uint16_t> count_;   // observations per texel, saturating
  std::vector<FrameObservation> frames_;
  std::vector<float> scratch_;         // one frame's samples per texel (NaN = not seen)
  std::uint32_t skirt_begin_ = 0, skirt_end_ = 0;  // the ground skirt's vertices
  std::vector<std::uint8_t> skirt_face_;          // per face: made of skirt vertices alone (empty: no skirt)
  void FlagSkirtFaces();
};

// Quantile of a 64-bin histogram with `total` counts (linear inside the bin; NaN when total is 0).
float HistogramQuantile(const std::uint8_t* bins, int total, float q);

}  // namespace wami

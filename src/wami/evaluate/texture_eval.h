// Accuracy of rendered intensities (texture stage) against observed frames or the simulator's truth
// ortho. Intensities are compared after a robust gain/offset fit (observed = gain * predicted + offset;
// inliers |residual| <= 4 MAD-sigma (at least 0.25 grey levels), three rounds), because the model's photometric scale is its
// first frame's. Units: grey levels.
#pragma once

#include <tbb/task_arena.h>

#include <cstddef>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <vector>

#include "wami/texture/texture.h"

namespace wami {

struct IntensityComparison {
  std::size_t pixels = 0;
  double gain = 1, offset = 0;
  double rms = 0, rms_inliers = 0, inlier_fraction = 0, median_abs = 0, p90_abs = 0;
  std::vector<double> abs_residual;  // per pixel, after the fit
  std::vector<char> inlier;
  nlohmann::ordered_json ToJson() const;
};

// Needs at least 100 pairs; fewer give pixels only (gain 1, offset 0, no statistics).
IntensityComparison CompareIntensities(const std::vector<float>& predicted, const std::vector<float>& observed);
// The statistics of residuals gathered from several comparisons (each with its own fit).
IntensityComparison PoolComparisons(const std::vector<IntensityComparison>& parts);

// The model's true ortho rendered on the grid of `truth_ortho` (a GeoTIFF in the model's CRS) against it,
// over pixels whose texel was observed; with `classes` (a class raster, simulator codes), the model's
// spread and the error per surface class. Throws FileError for unreadable rasters.
nlohmann::ordered_json EvaluateTrueOrtho(const TexturedModel& model, const std::filesystem::path& truth_ortho,
                                         const std::filesystem::path& classes, tbb::task_arena& arena,
                                         RenderedView* rendered = nullptr);

}  // namespace wami

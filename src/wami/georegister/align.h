// Mutual-information alignment of two gridded images under a 2D similarity, coarse to fine: an
// exhaustive translation search on the coarsest pyramid level, then local (Nelder-Mead) optimisation of
// translation, rotation and scale level by level. Shared by the 3D-to-3D registration (bands: altitude
// and altitude std of the height grids, paper section 3) and the 3D-to-2D one (band: ortho grey).
//
// Frames: both grids in one local horizontal frame, metres. The transform maps the moving ("model")
// image onto the fixed ("reference") one: p_ref = pivot + t + s R(theta) (p_model - pivot).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <vector>

#include "wami/georegister/altitude_grid.h"
#include "wami/georegister/mutual_info.h"
#include "wami/core/random.h"

namespace wami {

// Bands of one grid and the mask of cells where every band is valid.
struct BandGrid {
  GridSpec spec;
  std::vector<std::vector<float>> bands;
  std::vector<std::uint8_t> mask;
  std::size_t Valid() const;
};

// The height grid's altitude and std as a BandGrid.
BandGrid BandsOf(const AltitudeGrid& grid);
// 2 x 2 mean of the masked children per band (used for images; height grids use Downsample()).
BandGrid DownsampleMean(const BandGrid& grid);

struct Similarity2d {
  Eigen::Vector2d translation = Eigen::Vector2d::Zero();  // metres
  double angle = 0;                                       // radians, counter-clockwise seen from above
  double scale = 1;
  // model -> reference about `pivot`
  Eigen::Vector2d Apply(const Eigen::Vector2d& p, const Eigen::Vector2d& pivot) const;
  Eigen::Vector2d Invert(const Eigen::Vector2d& p, const Eigen::Vector2d& pivot) const;
};

struct AlignOptions {
  double max_offset_m = 40;       // translation search radius
  double max_rotation_deg = 3;    // bound of the local optimisation
  double max_scale_error = 0.01;  // bound of |scale - 1|
  int candidates = 3;             // peaks of the coarse search followed to the fine levels
  int finest_level = 0;           // the local optimisation stops at this pyramid level
  double tolerance_cells = 0.02;  // each level's Nelder-Mead stops when its simplex is this small, in that level's cells
  std::size_t max_samples = 0;    // the local optimisation's MI from at most about this many reference cells (0: all)
  bool similarity = true;         // false: translation only
  int bins = 32;                  // histogram bins per band
  int min_cells = 200;            // overlap below this at a level: that level is skipped
  double recheck_below_ratio = 1.05;  // a coarse peak ratio below this is measured again at the solution's rotation and scale
};

struct AlignResult {
  Similarity2d transform;
  double metric = 0;        // summed MI over the bands at the finest level, nats
  double peak_ratio = 0;    // coarse search: best MI over the best at least 3 cells away (1 = flat)
  double peak_ratio_at_solution = 0;  // the same search about the solution, with its rotation and scale (when
                                      // peak_ratio < recheck_below_ratio; else peak_ratio)
  std::size_t overlap_cells = 0;  // finest level
  int coarsest_level = 0;
  double coarse_spacing_m = 0;
  // The coarse search's metric over (dx, dy): rows north (dy > 0) to south, cols west to east, step
  // coarse_spacing_m, centre = zero offset.
  std::vector<float> surface;
  int surface_side = 0;
  int evaluations = 0;
  double search_seconds = 0, local_seconds = 0;
};

// Metric evaluator over a (reference, model) pair of BandGrids with bins fixed from each side's own
// values (so an additive shift of a band, e.g. altitude, does not change the metric).
class MiMetric {
 public:
  // `max_samples` > 0: at most about that many reference cells take part, chosen by a hash of their
  // index (an even, fixed subset: MI from a sample of the overlap, as Mattes MI samples).
  MiMetric(const BandGrid& reference, const BandGrid& model, const std::vector<Binning>& ref_bins,
           const std::vector<Binning>& model_bins, const Eigen::Vector2d& pivot, std::size_t max_samples = 0);
  // Summed MI of the bands; *overlap receives the cells that took part.
  double operator()(const Similarity2d& t, std::size_t* overlap = nullptr) const;

 private:
  const BandGrid& ref_;
  const BandGrid& model_;
  std::vector<Binning> ref_bins_, model_bins_;
  Eigen::Vector2d pivot_;
  // Samples at fixed random sub-cell positions of the reference (values interpolated there): with
  // samples on the cell centres, integer shifts would sample the model without interpolation, and
  // MI would prefer them (the interpolation artefact); jittered samples are smoothed alike at any shift.
  std::vector<Eigen::Vector2f> ref_samples_;          // continuous reference cell coordinates
  std::vector<std::vector<float>> ref_positions_;     // per band, bin position of each sample
};

// Pyramids: level 0 = the given grids; level k+1 from level k by `downsample`.
using Downsampler = std::function<BandGrid(const BandGrid&)>;
AlignResult AlignMutualInformation(const AlignOptions& options, const std::vector<BandGrid>& reference_pyramid,
                                   const std::vector<BandGrid>& model_pyramid, const Eigen::Vector2d& pivot);

// Number of pyramid levels so that the coarsest spacing is about max_offset / 8 (at least 1 level, at most 6)
// while keeping at least `min_cells` cells in the smaller grid.
int PyramidLevels(double spacing, double max_offset, std::size_t cells, int min_cells = 400);

// Minimises f over x with the Nelder-Mead simplex from x0 with per-coordinate initial steps.
Eigen::VectorXd NelderMead(const std::function<double(const Eigen::VectorXd&)>& f, const Eigen::VectorXd& x0,
                           const Eigen::VectorXd& steps, int max_evaluations, double tolerance, int* evaluations = nullptr);

}  // namespace wami

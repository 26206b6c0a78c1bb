// Robust straight-line fit y = gain * x + offset: least squares, then rounds that keep only the pairs
// whose |residual| is within k MAD-sigmas (1.4826 x the median |residual|, at least `min_sigma`).
// Used for photometric gain/offset between a frame and a model, and for evaluation.
#pragma once

#include <cstddef>
#include <vector>

namespace wami {

struct RobustLineFit {
  double gain = 1, offset = 0;
  double sigma = 0;            // MAD-sigma of the residuals in the last round
  double rms_inliers = 0;
  std::size_t inliers = 0;
  bool ok = false;             // false: fewer than 3 pairs or no spread in x (gain 1, offset 0)
  std::vector<double> abs_residual;  // per pair, after the final fit
  std::vector<char> inlier;          // per pair
};

RobustLineFit FitLineRobust(const std::vector<float>& x, const std::vector<float>& y, int rounds = 3, double k_sigma = 3,
                            double min_sigma = 0.5);

}  // namespace wami

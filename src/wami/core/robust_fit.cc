#include "wami/core/robust_fit.h"

#include <algorithm>
#include <cmath>

#include "wami/core/error.h"
#include "wami/core/statistics.h"

namespace wami {

RobustLineFit FitLineRobust(const std::vector<float>& x, const std::vector<float>& y, int rounds, double k_sigma,
                            double min_sigma) {
  WAMI_CHECK(x.size() == y.size() && rounds >= 1);
  RobustLineFit fit;
  std::vector<char> keep(x.size(), 1);
  std::vector<double> res(x.size());
  for (int round = 0; round < rounds; ++round) {
    double sx = 0, sy = 0, sxx = 0, sxy = 0, n = 0;
    for (std::size_t i = 0; i < x.size(); ++i)
      if (keep[i]) {
        const double a = x[i], b = y[i];
        sx += a, sy += b, sxx += a * a, sxy += a * b, n += 1;
      }
    const double det = n * sxx - sx * sx;
    if (n < 3 || det <= 1e-9 * n * n) break;
    fit.gain = (n * sxy - sx * sy) / det;
    fit.offset = (sy - fit.gain * sx) / n;
    fit.ok = true;
    for (std::size_t i = 0; i < x.size(); ++i) res[i] = std::abs(y[i] - (fit.gain * x[i] + fit.offset));
    fit.sigma = std::max(min_sigma, 1.4826 * Median(res));
    for (std::size_t i = 0; i < x.size(); ++i) keep[i] = res[i] <= k_sigma * fit.sigma;
  }
  if (!fit.ok) return fit;
  double ss = 0;
  fit.inliers = 0;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (keep[i]) ss += res[i] * res[i], ++fit.inliers;
  fit.rms_inliers = fit.inliers ? std::sqrt(ss / double(fit.inliers)) : 0;
  fit.abs_residual = std::move(res);
  fit.inlier = std::move(keep);
  return fit;
}

}  // namespace wami

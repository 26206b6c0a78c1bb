// Mutual information of paired samples, from a joint histogram with linear (two-bin) assignment so
// the value changes smoothly with sub-bin changes of the samples. Used for the height grids (3D-to-3D)
// and for orthophotos (3D-to-2D).
#pragma once

#include <vector>

namespace wami {

// Maps values to continuous bin positions in [0, bins - 1]: `bins` equal bins from lo to hi, values
// beyond clamped to the end bins.
struct Binning {
  int bins = 32;
  double lo = 0, hi = 1;
  double Position(double v) const {
    const double u = (v - lo) / (hi - lo) * (bins - 1);
    return u < 0 ? 0 : (u > bins - 1 ? bins - 1 : u);
  }
  // lo/hi at the `low`/`high` quantiles (0-1) of the finite values; a constant gives a unit range.
  static Binning FromQuantiles(std::vector<float> values, int bins, double low = 0.01, double high = 0.99);
};

// A joint histogram of two binned quantities.
class JointHistogram {
 public:
  explicit JointHistogram(int bins_a = 32, int bins_b = 32);
  // Adds one sample at continuous bin positions (Binning::Position) with weight w.
  void Add(double ua, double ub, double w = 1.0) {
    const int ia = int(ua), ib = int(ub);
    const double fa = ua - ia, fb = ub - ib;
    const int ja = ia + 1 < na_ ? ia + 1 : ia, jb = ib + 1 < nb_ ? ib + 1 : ib;
    double* row_i = &h_[std::size_t(ia) * nb_];
    double* row_j = &h_[std::size_t(ja) * nb_];
    row_i[ib] += w * (1 - fa) * (1 - fb);
    row_i[jb] += w * (1 - fa) * fb;
    row_j[ib] += w * fa * (1 - fb);
    row_j[jb] += w * fa * fb;
  }
  void Merge(const JointHistogram& other);
  void Clear();
  double Total() const;
  // Mutual information in nats; 0 for an empty histogram.
  double MutualInformation() const;

 private:
  int na_, nb_;
  std::vector<double> h_;
};

}  // namespace wami

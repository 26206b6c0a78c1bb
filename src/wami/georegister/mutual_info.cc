#include "wami/georegister/mutual_info.h"

#include <algorithm>
#include <cmath>

namespace wami {

Binning Binning::FromQuantiles(std::vector<float> values, int bins, double low, double high) {
  values.erase(std::remove_if(values.begin(), values.end(), [](float v) { return !std::isfinite(v); }), values.end());
  Binning b;
  b.bins = bins;
  if (values.empty()) return b;
  auto at = [&](double q) {
    const std::size_t k = std::min(values.size() - 1, std::size_t(q * double(values.size() - 1) + 0.5));
    std::nth_element(values.begin(), values.begin() + k, values.end());
    return double(values[k]);
  };
  b.lo = at(low);
  b.hi = at(high);
  if (!(b.hi > b.lo)) b.hi = b.lo + 1;
  return b;
}

JointHistogram::JointHistogram(int bins_a, int bins_b) : na_(bins_a), nb_(bins_b), h_(std::size_t(bins_a) * bins_b, 0.0) {}

void JointHistogram::Merge(const JointHistogram& other) {
  for (std::size_t i = 0; i < h_.size(); ++i) h_[i] += other.h_[i];
}

void JointHistogram::Clear() { std::fill(h_.begin(), h_.end(), 0.0); }

double JointHistogram::Total() const {
  double t = 0;
  for (double v : h_) t += v;
  return t;
}

double JointHistogram::MutualInformation() const {
  const double total = Total();
  if (!(total > 0)) return 0;
  std::vector<double> pa(na_, 0.0), pb(nb_, 0.0);
  for (int a = 0; a < na_; ++a)
    for (int b = 0; b < nb_; ++b) {
      const double p = h_[std::size_t(a) * nb_ + b] / total;
      pa[a] += p;
      pb[b] += p;
    }
  double mi = 0;
  for (int a = 0; a < na_; ++a)
    for (int b = 0; b < nb_; ++b) {
      const double p = h_[std::size_t(a) * nb_ + b] / total;
      if (p > 0) mi += p * std::log(p / (pa[a] * pb[b]));
    }
  return mi;
}

}  // namespace wami

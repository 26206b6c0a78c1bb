#include "wami/geometry/point_sets.h"

#include <algorithm>
#include <cmath>

#include "wami/core/error.h"

namespace wami {

PointSetAgreement ComparePointSets(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  WAMI_CHECK(a.cols() == b.cols() && a.cols() >= 3);
  const Eigen::Vector3d about = b.col(0);
  const Eigen::Matrix3Xd src = a.colwise() - about, dst = b.colwise() - about;
  PointSetAgreement g;
  g.mean_offset = (src - dst).rowwise().mean();
  const Sim3d s = Sim3d::Align(src, dst, true);
  for (Eigen::Index i = 0; i < a.cols(); ++i) {
    g.about_mean.push_back(src.col(i) - dst.col(i) - g.mean_offset);
    g.after_similarity.push_back((s * Eigen::Vector3d(src.col(i)) - dst.col(i)).norm());
  }
  // Back from about the pivot: p + S(x - p) = S(x) + p - s R p.
  g.b_from_a = s;
  g.b_from_a.translation += about - s.scale * (s.rotation * about);
  return g;
}

double PointSetAgreement::RmsAboutMean() const {
  double s2 = 0;
  for (const Eigen::Vector3d& d : about_mean) s2 += d.squaredNorm();
  return about_mean.empty() ? 0 : std::sqrt(s2 / double(about_mean.size()));
}

double PointSetAgreement::MaxAboutMean() const {
  double m = 0;
  for (const Eigen::Vector3d& d : about_mean) m = std::max(m, d.norm());
  return m;
}

double PointSetAgreement::RmsAfterSimilarity() const {
  double s2 = 0;
  for (double d : after_similarity) s2 += d * d;
  return after_similarity.empty() ? 0 : std::sqrt(s2 / double(after_similarity.size()));
}

}  // namespace wami

// How one set of points sits on another, matched point for point (camera centres on their GPS fixes):
// the mean offset, the offsets about it, and the distances left after the best similarity. Any frame and
// unit the caller's points share; coordinates may be large (CRS): the fit runs about the first point of
// `b` for precision.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "wami/geometry/rigid3.h"

namespace wami {

struct PointSetAgreement {
  Eigen::Vector3d mean_offset = Eigen::Vector3d::Zero();  // mean of a - b
  std::vector<Eigen::Vector3d> about_mean;                // a - b - mean_offset, per point
  Sim3d b_from_a;                                         // the best similarity S (a -> b)
  std::vector<double> after_similarity;                   // |S a - b|, per point
  double RmsAboutMean() const;
  double MaxAboutMean() const;
  double RmsAfterSimilarity() const;
};

// `a` and `b` have the same number of columns (at least 3). CHECKs that they do.
PointSetAgreement ComparePointSets(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b);

}  // namespace wami

// Fusion of the depth maps of many reference frames into one cloud (paper section 2): a pixel's estimate
// is kept when enough other reference frames see the same surface at the same depth (cross-view
// consistency) and no more of them see through it (free space), and carries its uncertainty as point
// attributes.
//
// Points are in the dataset's world frame (CRS - origin), metres; the caller adds the origin when writing.
#pragma once

#include <vector>

#include "wami/reconstruct/depth_filter.h"
#include "wami/scene/point_cloud.h"

namespace wami {

struct FusionOptions {
  int min_consistent_views = 1;     // other reference frames that must agree with a point
  double consistency_m = 1.0;       // smallest depth disagreement still counted as agreement, m
  double consistency_sigmas = 3.0;  // or this many combined depth standard deviations, if larger
  double max_le90_m = 3.0;          // points less certain than this (vertical 90 %) are dropped, m
  bool free_space_check = true;     // drop points that more views see through than agree with
  int min_evidence_frames = 0;      // frames with photometric evidence a point's own pixel needs (0: any)
  int pixel_stride = 1;             // keep every n-th pixel in each direction (bounds the cloud's size)
  double pixel_sigma_px = 0.5;      // 1-sigma camera error across the ray, for the covariance, px
  template <class V>
  void VisitFields(V& v) {
    v("min_consistent_views", min_consistent_views, "other reference frames that must agree with a point");
    v("consistency_m", consistency_m, "smallest depth disagreement counted as agreement, m");
    v("consistency_sigmas", consistency_sigmas, "or this many combined depth sigmas, if larger");
    v("max_le90_m", max_le90_m, "drop points with a larger vertical 90 % error, m");
    v("free_space_check", free_space_check, "drop points that more views see through than agree with");
    v("min_evidence_frames", min_evidence_frames, "frames with photometric evidence a point's pixel needs");
    v("pixel_stride", pixel_stride, "keep every n-th pixel in each direction");
    v("pixel_sigma_px", pixel_sigma_px, "1-sigma camera error across the ray, px");
  }
  void Check() const;
};

struct FusionStats {
  std::size_t candidates = 0;     // valid pixels considered
  std::size_t uncertain = 0;      // dropped for le90
  std::size_t inconsistent = 0;   // dropped for too few agreeing views
  std::size_t kept = 0;
};

// Attributes of the cloud: intensity (reference grey level x 256), point_source_id (reference frame id),
// scalars le90, ce90 (m), depth_std (m), mean_dx/dy/dz (posterior mean minus mode, m), cov_xx, cov_xy,
// cov_xz, cov_yy, cov_yz, cov_zz (world covariance, m^2), views (agreeing reference frames), evidence.
PointCloud FuseDepthMaps(const FusionOptions& options, const std::vector<DepthMap>& maps,
                         const std::vector<cv::Mat>& reference_images, FusionStats* stats);

}  // namespace wami

// Patch correlation of a reference frame's pixels against another frame, many depths at a time
// (the depth filter's inner loop).
//
// The other frame is resampled once into the reference's pixel grid through the ground plane's
// homography (`WarpedFrame`). There, a reference patch of (2r+1)^2 taps at a stride of s px is again a
// (2r+1)^2 grid at stride s around the depth's projection (exactly for ground-level points, to within the
// plane's affinity change elsewhere: the same approximation as warping each patch by the ground's local
// affinity), so every tap shares one set of bilinear weights. The grid is stored split by column phase
// (column x lives in plane x mod s at x / s), which makes each row of taps a contiguous run that the
// kernel reads with vector loads.
//
// Coordinates: reference pixels, centres at integers (OpenCV convention).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

namespace wami {

class WarpedFrame {
 public:
  // Resamples `frame` (CV_32F) over the reference pixels [x_begin, x_begin + width) x [y_begin, y_begin +
  // height): reference pixel (x, y) takes frame pixel `frame_from_ref` * (x, y, 1) (bicubic; zero outside).
  // `stride` and `radius` are the patches' (DepthFilterOptions::patch_stride_px, patch_radius).
  void Build(const cv::Mat& frame, const Eigen::Matrix3d& frame_from_ref, int x_begin, int y_begin, int width,
             int height, int stride, int radius);

  // Whether a patch centred on reference position (x, y) lies wholly inside the resampled area.
  bool Holds(float x, float y) const {
    return x >= x_lo_ && x <= x_hi_ && y >= y_lo_ && y <= y_hi_;
  }

  int stride() const { return stride_; }
  int radius() const { return radius_; }

  // For each of `count` positions (x[i], y[i]), all inside (`Holds`): the zero-mean normalised
  // cross-correlation of the reference patch with the frame's patch there,
  //   ncc = sum(ref * s) / sqrt(sum(w s^2) - sum(w s)^2 / taps + noise_taps),
  // where `ref` holds the reference's zero-mean, unit-norm weighted samples and `support` their weights w
  // ((2r+1)^2 each, row-major), s the frame's bilinear samples.
  void Correlate(const float* ref, const float* support, float noise_taps, const float* x, const float* y,
                 int count, float* ncc) const;

 private:
  std::vector<float> data_;  // stride_ planes of rows_ rows of plane_pitch_ floats, zero-padded
  int stride_ = 1, radius_ = 1;
  int x_begin_ = 0, y_begin_ = 0, rows_ = 0, plane_pitch_ = 0;
  float x_lo_ = 1, x_hi_ = 0, y_lo_ = 1, y_hi_ = 0;
};

}  // namespace wami

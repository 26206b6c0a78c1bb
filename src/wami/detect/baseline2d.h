// The 2D baseline of `wami detect --method 2d` (after Reilly, Idrees and Shah, ECCV 2010, on CLIF 2006):
// frame-to-frame homographies (ORB features, ratio test, RANSAC, refined by ECC intensity alignment),
// chained over a short history; the
// history warped onto the current frame; a per-pixel median background; the current frame's robust
// gain/offset against it; z = (residual against the closest background value within +-n px) / that
// residual's MAD-sigma over the frame. No 3D: whatever stands above the ground plane
// the homographies align moves between frames (parallax) and shows as change.
#pragma once

#include <deque>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

namespace wami {

struct Baseline2dOptions {
  int history_frames = 10;    // frames in the median background
  int max_features = 4000;    // ORB features per frame
  double ransac_px = 2.0;     // homography RANSAC inlier threshold
  int ecc_iterations = 30;    // sub-pixel refinement of each homography by ECC intensity alignment (0 = off)
  int neighbourhood_px = 1;   // residual against the closest background value within +-n px (as the 3D method)
  void Check() const;         // throws InvalidOption naming the field
};

struct Baseline2dFrame {
  cv::Mat z;                  // CV_32F; NaN where fewer than half the history covers the pixel; empty while the history fills
  int inliers = 0;            // homography inliers to the previous frame (0: lost, history restarted)
  double sigma = 0;           // MAD-sigma of the neighbourhood residual, grey levels (at least 0.5)
};

class Baseline2d {
 public:
  explicit Baseline2d(const Baseline2dOptions& options);
  // Detects change in `grey` (CV_8U) against the history, then adds it to the history.
  Baseline2dFrame Push(const cv::Mat& grey);

 private:
  struct Past {
    cv::Mat image;            // CV_32F
    cv::Mat current_from_past;  // 3x3 CV_64F homography onto the latest frame
  };
  Baseline2dOptions options_;
  cv::Ptr<cv::ORB> orb_;
  std::deque<Past> history_;
  cv::Mat last_image_;        // CV_8U
  std::vector<cv::KeyPoint> last_keypoints_;
  cv::Mat last_descriptors_;
};

}  // namespace wami

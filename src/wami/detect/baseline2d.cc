#include "wami/detect/baseline2d.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/video/tracking.hpp>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/robust_fit.h"
#include "wami/core/statistics.h"

namespace wami {

void Baseline2dOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("detect: " + what); };
  if (history_frames < 3 || history_frames > 100) fail(fmt::format("baseline.history_frames must be in [3, 100], got {}", history_frames));
  if (max_features < 100) fail("baseline.max_features must be >= 100");
  if (!(ransac_px > 0 && ransac_px < 50)) fail("baseline.ransac_px must be in (0, 50)");
  if (ecc_iterations < 0 || ecc_iterations > 1000) fail("baseline.ecc_iterations must be in [0, 1000]");
  if (neighbourhood_px < 0 || neighbourhood_px > 5) fail("baseline.neighbourhood_px must be in [0, 5]");
}

Baseline2d::Baseline2d(const Baseline2dOptions& options) : options_(options), orb_(cv::ORB::create(options.max_features)) {}

Baseline2dFrame Baseline2d::Push(const cv::Mat& grey) {
  WAMI_CHECK(grey.type() == CV_8U);
  Baseline2dFrame out;
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  orb_->detectAndCompute(grey, cv::noArray(), keypoints, descriptors);
  cv::Mat current_from_last;
  if (!last_descriptors_.empty() && !descriptors.empty()) {
    cv::BFMatcher matcher(cv::NORM_HAMMING);
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(last_descriptors_, descriptors, knn, 2);
    std::vector<cv::Point2f> from, to;
    for (const auto& m : knn)
      if (m.size() == 2 && m[0].distance < 0.8f * m[1].distance)
        from.push_back(last_keypoints_[std::size_t(m[0].queryIdx)].pt), to.push_back(keypoints[std::size_t(m[0].trainIdx)].pt);
    if (from.size() >= 12) {
      cv::Mat inlier_mask;
      current_from_last = cv::findHomography(from, to, cv::RANSAC, options_.ransac_px, inlier_mask, 2000, 0.999);
      out.inliers = current_from_last.empty() ? 0 : cv::countNonZero(inlier_mask);
      // Sub-pixel refinement by intensity alignment (ECC), from the feature homography.
      if (out.inliers >= 12 && options_.ecc_iterations > 0) {
        cv::Mat warp;
        current_from_last.convertTo(warp, CV_32F);
        warp = warp.inv();  // ECC maps template (current) coordinates into the input (last)
        try {
          cv::findTransformECC(grey, last_image_, warp, cv::MOTION_HOMOGRAPHY,
                               cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, options_.ecc_iterations, 1e-5),
                               cv::noArray(), 3);
          cv::Mat refined;
          cv::Mat(warp.inv()).convertTo(refined, CV_64F);
          current_from_last = refined;
        } catch (const cv::Exception&) {
          // ECC did not converge: keep the feature homography.
        }
      }
    }
  }
  if (out.inliers < 12) history_.clear();  // lost: start the history again
  else
    for (Past& p : history_) p.current_from_past = current_from_last * p.current_from_past;

  cv::Mat current;
  grey.convertTo(current, CV_32F);
  if (int(history_.size()) >= options_.history_frames) {
    const int rows = grey.rows, cols = grey.cols, k = int(history_.size());
    std::vector<cv::Mat> warped(static_cast<std::size_t>(k));
    const float nan = std::numeric_limits<float>::quiet_NaN();
    for (int i = 0; i < k; ++i)
      cv::warpPerspective(history_[std::size_t(i)].image, warped[std::size_t(i)], history_[std::size_t(i)].current_from_past,
                          grey.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(nan));
    cv::Mat background(rows, cols, CV_32F, cv::Scalar(nan));
    std::vector<float> v(static_cast<std::size_t>(k));
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        int m = 0;
        for (int i = 0; i < k; ++i)
          if (const float x = warped[std::size_t(i)].at<float>(r, c); !std::isnan(x)) v[std::size_t(m++)] = x;
        if (2 * m < k) continue;
        std::nth_element(v.begin(), v.begin() + m / 2, v.begin() + m);
        background.at<float>(r, c) = v[std::size_t(m / 2)];
      }
    std::vector<float> xs, ys;
    for (int r = 0; r < rows; r += 3)
      for (int c = 0; c < cols; c += 3)
        if (const float b = background.at<float>(r, c); !std::isnan(b)) xs.push_back(b), ys.push_back(current.at<float>(r, c));
    const RobustLineFit fit = FitLineRobust(xs, ys, 3, 3, 0.5);
    out.z.create(rows, cols, CV_32F);
    const float g = float(fit.ok ? fit.gain : 1), b = float(fit.ok ? fit.offset : 0);
    // As the 3D method does: the residual against the closest background value within +-n px, so that
    // sub-pixel misregistration and resampling blur at edges do not read as change.
    const int n = options_.neighbourhood_px;
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        if (std::isnan(background.at<float>(r, c))) {
          out.z.at<float>(r, c) = nan;
          continue;
        }
        const float o = current.at<float>(r, c);
        float best = o - (g * background.at<float>(r, c) + b);
        for (int dr = -n; dr <= n; ++dr)
          for (int dc = -n; dc <= n; ++dc) {
            const int rr = r + dr, cc = c + dc;
            if (rr < 0 || cc < 0 || rr >= rows || cc >= cols) continue;
            const float bg = background.at<float>(rr, cc);
            if (std::isnan(bg)) continue;
            const float d = o - (g * bg + b);
            if (std::abs(d) < std::abs(best)) best = d;
          }
        out.z.at<float>(r, c) = best;
      }
    // Scale by the spread of that residual itself (it is narrower than the plain residual's).
    std::vector<float> sample;
    for (int r = 0; r < rows; r += 2)
      for (int c = 0; c < cols; c += 2)
        if (const float x = out.z.at<float>(r, c); !std::isnan(x)) sample.push_back(std::abs(x));
    if (!sample.empty()) out.sigma = std::max(0.5, 1.4826 * Median(std::move(sample)));
    out.z *= 1.0 / out.sigma;
  }
  history_.push_back({current, cv::Mat::eye(3, 3, CV_64F)});
  while (int(history_.size()) > options_.history_frames) history_.pop_front();
  last_image_ = grey.clone();
  last_keypoints_ = std::move(keypoints);
  last_descriptors_ = descriptors;
  return out;
}

}  // namespace wami

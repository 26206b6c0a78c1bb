#include "wami/reconstruct/patch_ncc.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <algorithm>
#include <cmath>
#include <random>

namespace wami {
namespace {

// The correlation tap by tap, sampling `image` (reference pixel coordinates, zero outside) bilinearly:
// what WarpedFrame::Correlate must give.
float BilinearAt(const cv::Mat& image, float x, float y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const float fx = x - float(x0), fy = y - float(y0);
  auto at = [&](int u, int v) {
    return u >= 0 && v >= 0 && u < image.cols && v < image.rows ? image.at<float>(v, u) : 0.0f;
  };
  const float top = at(x0, y0) + fx * (at(x0 + 1, y0) - at(x0, y0));
  const float bottom = at(x0, y0 + 1) + fx * (at(x0 + 1, y0 + 1) - at(x0, y0 + 1));
  return top + fy * (bottom - top);
}

float PatchNccReference(const cv::Mat& image, int stride, int radius, const float* ref, const float* support,
                        float noise_taps, float x, float y) {
  const int span = 2 * radius + 1, taps = span * span;
  float sum = 0, sum2 = 0, cross = 0;
  for (int j = 0; j < span; ++j)
    for (int i = 0; i < span; ++i) {
      const int t = j * span + i;
      const float sample = BilinearAt(image, x + float((i - radius) * stride), y + float((j - radius) * stride));
      sum += support[t] * sample;
      sum2 += support[t] * sample * sample;
      cross += ref[t] * sample;
    }
  const float var_n = std::max(sum2 - sum * sum / float(taps) + noise_taps, 1e-12f);
  return cross / std::sqrt(var_n);
}

// A reference patch of random samples and positive weights.
struct Patch {
  std::vector<float> ref, support;
};

Patch RandomPatch(int radius, std::mt19937& rng) {
  const int taps = (2 * radius + 1) * (2 * radius + 1);
  std::uniform_real_distribution<float> value(-1, 1), weight(0.2f, 1.8f);
  Patch p;
  float total = 0;
  for (int t = 0; t < taps; ++t) p.ref.push_back(value(rng)), p.support.push_back(weight(rng)), total += p.support.back();
  for (float& w : p.support) w *= float(taps) / total;  // as the filter's: weights summing to the tap count
  // Zero mean and unit norm, as the filter's, so correlations lie in [-1, 1].
  float mean = 0, norm = 0;
  for (float r : p.ref) mean += r / float(taps);
  for (float& r : p.ref) r -= mean, norm += r * r;
  for (float& r : p.ref) r /= std::sqrt(norm);
  return p;
}

cv::Mat RandomImage(int w, int h, std::mt19937& rng) {
  cv::Mat image(h, w, CV_32F);
  std::uniform_real_distribution<float> grey(0, 255);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) image.at<float>(v, u) = grey(rng);
  return image;
}

// The split-by-phase vector kernel computes the same correlation as the tap-by-tap reference, for every
// stride and radius the options allow (one and two vector chunks per row), on a grid offset from the
// reference's origin.
TEST(WarpedFrame, CorrelatesLikeTheTapByTapReference) {
  std::mt19937 rng(7);
  const cv::Mat image = RandomImage(120, 90, rng);
  for (int stride = 1; stride <= 4; ++stride)
    for (int radius = 1; radius <= 5; ++radius) {
      WarpedFrame warped;
      // The grid starts at reference (-6, -4): an identity homography makes grid = image shifted.
      warped.Build(image, Eigen::Matrix3d::Identity(), -6, -4, 130, 98, stride, radius);
      const Patch p = RandomPatch(radius, rng);
      std::uniform_real_distribution<float> px(0, 119), py(0, 89);
      std::vector<float> xs, ys;
      while (xs.size() < 50) {
        const float x = px(rng), y = py(rng);
        const int reach = radius * stride;
        // Inside the grid, and far enough inside the image that its zero border plays no part.
        if (warped.Holds(x, y) && x >= reach && y >= reach && x <= 118 - reach && y <= 88 - reach)
          xs.push_back(x), ys.push_back(y);
      }
      std::vector<float> ncc(xs.size());
      warped.Correlate(p.ref.data(), p.support.data(), 25.0f, xs.data(), ys.data(), int(xs.size()), ncc.data());
      for (std::size_t i = 0; i < xs.size(); ++i) {
        const float expected =
            PatchNccReference(image, stride, radius, p.ref.data(), p.support.data(), 25.0f, xs[i], ys[i]);
        ASSERT_NEAR(ncc[i], expected, 1e-4f * std::max(1.0f, std::abs(expected)))
            << "stride " << stride << " radius " << radius << " at " << xs[i] << ", " << ys[i];
      }
    }
}

// The resampling follows the homography: a frame that is the reference shifted by (+3.5, -2) px gives,
// at the shifted position, the correlation the reference image gives at the original one.
TEST(WarpedFrame, ResamplesThroughTheHomography) {
  std::mt19937 rng(11);
  cv::Mat image = RandomImage(100, 80, rng);
  cv::GaussianBlur(image, image, cv::Size(0, 0), 1.5);  // smooth enough for bicubic to be near exact
  cv::Mat shifted;
  const cv::Matx23d shift(1, 0, 3.5, 0, 1, -2);
  cv::warpAffine(image, shifted, shift, image.size(), cv::INTER_CUBIC);
  Eigen::Matrix3d frame_from_ref = Eigen::Matrix3d::Identity();
  frame_from_ref(0, 2) = 3.5;
  frame_from_ref(1, 2) = -2;
  WarpedFrame warped;
  warped.Build(shifted, frame_from_ref, 0, 0, 100, 80, 2, 2);
  const Patch p = RandomPatch(2, rng);
  for (float x = 20; x < 70; x += 7.3f) {
    const float y = 30 + 0.37f * (x - 20);
    float ncc = 0;
    warped.Correlate(p.ref.data(), p.support.data(), 25.0f, &x, &y, 1, &ncc);
    EXPECT_NEAR(ncc, PatchNccReference(image, 2, 2, p.ref.data(), p.support.data(), 25.0f, x, y), 0.02f) << x;
  }
}

}  // namespace
}  // namespace wami

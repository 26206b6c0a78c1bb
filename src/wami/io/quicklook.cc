#include "wami/io/quicklook.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace wami {

cv::Mat Hillshade(const cv::Mat& heights, double gsd_m) {
  cv::Mat h;
  heights.convertTo(h, CV_32F);
  cv::Mat filled = h.clone();
  filled.setTo(0, filled != filled);
  cv::Mat dx, dy;
  cv::Sobel(filled, dx, CV_32F, 1, 0, 3, 1.0 / (8 * gsd_m), 0, cv::BORDER_REPLICATE);
  cv::Sobel(filled, dy, CV_32F, 0, 1, 3, 1.0 / (8 * gsd_m), 0, cv::BORDER_REPLICATE);
  // Sun from the north-west (image up-left), 45 deg above the horizon.
  const float sx = -0.5f, sy = -0.5f, sz = 0.7071f;
  cv::Mat shade(h.size(), CV_8U);
  for (int r = 0; r < h.rows; ++r)
    for (int c = 0; c < h.cols; ++c) {
      const float gx = dx.at<float>(r, c), gy = dy.at<float>(r, c);
      const float norm = std::sqrt(gx * gx + gy * gy + 1.0f);
      // Normal (-gx, -gy, 1) in image axes (x right, y down).
      const float v = (-gx * sx - gy * sy + sz) / norm;
      shade.at<std::uint8_t>(r, c) = std::uint8_t(std::clamp(v, 0.0f, 1.0f) * 255.0f);
    }
  return shade;
}

cv::Mat ColourDem(const Raster& dem) {
  if (dem.bands.empty()) return cv::Mat();
  cv::Mat heights;
  dem.bands[0].convertTo(heights, CV_32F);
  if (!dem.nodata.empty() && dem.nodata[0])
    heights.setTo(std::numeric_limits<float>::quiet_NaN(), heights == float(*dem.nodata[0]));
  return ColourHeights(heights, dem.geo_transform ? std::abs(dem.geo_transform->gt[1]) : 1.0);
}

cv::Mat ColourHeights(const cv::Mat& heights, double gsd_m, bool shade) {
  cv::Mat h;
  heights.convertTo(h, CV_32F);
  std::vector<float> valid;
  valid.reserve(h.total());
  for (int r = 0; r < h.rows; ++r)
    for (int c = 0; c < h.cols; ++c)
      if (std::isfinite(h.at<float>(r, c))) valid.push_back(h.at<float>(r, c));
  cv::Mat out(h.size(), CV_8UC3, cv::Scalar(0, 0, 0));
  if (valid.empty()) return out;
  auto pct = [&](double q) {
    auto it = valid.begin() + std::ptrdiff_t(q * (valid.size() - 1));
    std::nth_element(valid.begin(), it, valid.end());
    return *it;
  };
  const float lo = pct(0.02), hi = std::max(pct(0.98), lo + 1e-3f);
  cv::Mat grey(h.size(), CV_8U);
  for (int r = 0; r < h.rows; ++r)
    for (int c = 0; c < h.cols; ++c) {
      const float v = h.at<float>(r, c);
      grey.at<std::uint8_t>(r, c) = std::isfinite(v) ? std::uint8_t(std::clamp((v - lo) / (hi - lo), 0.0f, 1.0f) * 255) : 0;
    }
  cv::applyColorMap(grey, out, cv::COLORMAP_TURBO);
  const cv::Mat hs = shade ? Hillshade(h, gsd_m) : cv::Mat();
  for (int r = 0; r < h.rows; ++r)
    for (int c = 0; c < h.cols; ++c) {
      cv::Vec3b& px = out.at<cv::Vec3b>(r, c);
      if (!std::isfinite(h.at<float>(r, c))) {
        px = cv::Vec3b(0, 0, 0);
        continue;
      }
      if (shade) {
        const float f = 0.45f + 0.55f * hs.at<std::uint8_t>(r, c) / 255.0f;
        for (int k = 0; k < 3; ++k) px[k] = std::uint8_t(std::min(255.0f, px[k] * f));
      }
    }
  return out;
}

cv::Mat RasteriseMaxHeight(const PointCloud& cloud, double gsd_m, int max_side) {
  if (cloud.empty()) return cv::Mat(1, 1, CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  const Eigen::AlignedBox3d b = cloud.Bounds();
  double gsd = gsd_m;
  const double side = std::max(b.sizes().x(), b.sizes().y());
  if (side / gsd > max_side) gsd = side / max_side;
  const int w = std::max(1, int(std::ceil(b.sizes().x() / gsd)) + 1), h = std::max(1, int(std::ceil(b.sizes().y() / gsd)) + 1);
  cv::Mat out(h, w, CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  for (const auto& p : cloud.xyz) {
    const int c = std::clamp(int((p.x() - b.min().x()) / gsd), 0, w - 1);
    const int r = std::clamp(int((b.max().y() - p.y()) / gsd), 0, h - 1);
    float& v = out.at<float>(r, c);
    if (!(v >= float(p.z()))) v = float(p.z());
  }
  // Close one-cell gaps left by jittered posts with the highest neighbour.
  cv::Mat filled = out.clone();
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      if (std::isfinite(out.at<float>(r, c))) continue;
      float best = std::numeric_limits<float>::quiet_NaN();
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc) {
          const int rr = r + dr, cc = c + dc;
          if (rr < 0 || cc < 0 || rr >= h || cc >= w) continue;
          const float v = out.at<float>(rr, cc);
          if (std::isfinite(v) && !(best >= v)) best = v;
        }
      filled.at<float>(r, c) = best;
    }
  return filled;
}

cv::Mat ColourSigned(const cv::Mat& v, double range) {
  cv::Mat out(v.size(), CV_8UC3);
  for (int r = 0; r < v.rows; ++r)
    for (int c = 0; c < v.cols; ++c) {
      const float x = v.at<float>(r, c);
      if (!std::isfinite(x)) {
        out.at<cv::Vec3b>(r, c) = {50, 50, 50};
        continue;
      }
      const double t = std::clamp(x / range, -1.0, 1.0);
      const auto k = uchar(255 * (1 - std::abs(t)));
      out.at<cv::Vec3b>(r, c) = t > 0 ? cv::Vec3b(k, k, 255) : cv::Vec3b(255, k, k);
    }
  return out;
}

}  // namespace wami

#include "wami/reconstruct/patch_ncc.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"

namespace wami {

namespace {

constexpr int kLanes = 8;
constexpr int kMaxChunks = 2;  // rows of up to 16 taps: patch_radius <= 7 (options allow 5)

// The helpers pass vectors by value but are always inlined, so no call ever uses the AVX calling
// convention GCC warns about.
#pragma GCC diagnostic ignored "-Wpsabi"

// Eight floats. GCC's vector extension: two SSE registers on x86-64-v2, one AVX register in the
// x86-64-v3 clone of the kernel below.
typedef float Lanes __attribute__((vector_size(kLanes * sizeof(float))));

[[gnu::always_inline]] inline Lanes Load(const float* p) {
  Lanes v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

[[gnu::always_inline]] inline float Sum(Lanes v) {
  return ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]));
}

struct CorrelateArgs {
  const float* planes;  // the WarpedFrame's data
  int rows, pitch, stride, radius, x_begin, y_begin;
  int chunks;            // vectors per row of taps: 1 or kMaxChunks
  const float* ref;      // (2r+1) rows x chunks * kLanes, zero-padded
  const float* support;  // the same layout
  float noise_taps;
  int taps;
  const float* x;
  const float* y;
  int count;
  float* ncc;
};

template <int kChunks>
[[gnu::always_inline]] inline void CorrelateBody(const CorrelateArgs& a) {
  const int s = a.stride, r = a.radius, span = 2 * r + 1;
  const std::ptrdiff_t plane_size = std::ptrdiff_t(a.rows) * a.pitch, row_step = std::ptrdiff_t(s) * a.pitch;
  for (int i = 0; i < a.count; ++i) {
    const float gx = a.x[i] - float(a.x_begin), gy = a.y[i] - float(a.y_begin);
    const int x0 = int(gx), y0 = int(gy);  // >= 0 (WarpedFrame::Holds): truncation is the floor
    const float fx = gx - float(x0), fy = gy - float(y0);
    // Column x0 + k s lies in plane x0 mod s; its right neighbour x0 + 1 + k s in the next plane.
    const int phase = x0 % s, first = x0 / s - r;
    const int phase1 = phase + 1 == s ? 0 : phase + 1, first1 = phase + 1 == s ? first + 1 : first;
    const float* left = a.planes + phase * plane_size + std::ptrdiff_t(y0 - r * s) * a.pitch + first;
    const float* right = a.planes + phase1 * plane_size + std::ptrdiff_t(y0 - r * s) * a.pitch + first1;
    Lanes sum = {}, sum2 = {}, cross = {};
    const float* ref = a.ref;
    const float* support = a.support;
    for (int j = 0; j < span; ++j, left += row_step, right += row_step) {
      for (int c = 0; c < kChunks; ++c, ref += kLanes, support += kLanes) {
        const Lanes tl = Load(left + c * kLanes), tr = Load(right + c * kLanes);
        const Lanes bl = Load(left + a.pitch + c * kLanes), br = Load(right + a.pitch + c * kLanes);
        const Lanes top = tl + (tr - tl) * fx, bottom = bl + (br - bl) * fx;
        const Lanes sample = top + (bottom - top) * fy;
        const Lanes weighted = Load(support) * sample;
        sum += weighted;
        sum2 += weighted * sample;
        cross += Load(ref) * sample;
      }
    }
    const float s1 = Sum(sum);
    const float var_n = std::max(Sum(sum2) - s1 * s1 / float(a.taps) + a.noise_taps, 1e-12f);
    a.ncc[i] = Sum(cross) / std::sqrt(var_n);
  }
}

// One clone per instruction set, picked once at load time (glibc ifunc).
__attribute__((target_clones("arch=x86-64-v3", "default"))) void CorrelateKernel(const CorrelateArgs& a) {
  if (a.chunks == 1) CorrelateBody<1>(a);
  else CorrelateBody<kMaxChunks>(a);
}

}  // namespace

void WarpedFrame::Build(const cv::Mat& frame, const Eigen::Matrix3d& frame_from_ref, int x_begin, int y_begin,
                        int width, int height, int stride, int radius) {
  WAMI_CHECK(frame.type() == CV_32F && width > 0 && height > 0 && stride >= 1 && radius >= 1 &&
             2 * radius + 1 <= kMaxChunks * kLanes);
  stride_ = stride;
  radius_ = radius;
  x_begin_ = x_begin;
  y_begin_ = y_begin;
  rows_ = height;
  const int plane_width = (width + stride - 1) / stride;
  plane_pitch_ = plane_width + kMaxChunks * kLanes;  // vector reads past a row's last tap land in padding
  data_.assign(std::size_t(stride) * rows_ * plane_pitch_, 0.0f);

  // warpPerspective's inverse map: grid pixel (X, Y) = reference (X + x_begin, Y + y_begin).
  Eigen::Matrix3d shift = Eigen::Matrix3d::Identity();
  shift(0, 2) = x_begin;
  shift(1, 2) = y_begin;
  const Eigen::Matrix3d map = frame_from_ref * shift;
  cv::Matx33d m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) = map(i, j);
  cv::Mat grid;
  cv::warpPerspective(frame, grid, m, cv::Size(width, height), cv::INTER_CUBIC | cv::WARP_INVERSE_MAP,
                      cv::BORDER_CONSTANT, 0);
  for (int v = 0; v < height; ++v) {
    const float* row = grid.ptr<float>(v);
    for (int phase = 0; phase < stride; ++phase) {
      float* out = &data_[(std::size_t(phase) * rows_ + v) * plane_pitch_];
      for (int x = phase, k = 0; x < width; x += stride, ++k) out[k] = row[x];
    }
  }
  // A patch at (x, y) reads columns floor(x) - r s .. floor(x) + r s + 1, and the same rows.
  const int reach = radius * stride;
  x_lo_ = float(x_begin + reach);
  x_hi_ = float(x_begin + width - 2 - reach);
  y_lo_ = float(y_begin + reach);
  y_hi_ = float(y_begin + height - 2 - reach);
}

void WarpedFrame::Correlate(const float* ref, const float* support, float noise_taps, const float* x, const float* y,
                            int count, float* ncc) const {
  const int span = 2 * radius_ + 1;
  const int chunks = span <= kLanes ? 1 : kMaxChunks;
  // The reference patch laid out as the kernel reads it: rows padded to whole vectors with zero weights.
  alignas(32) float ref_rows[kMaxChunks * kLanes * (kMaxChunks * kLanes)];
  alignas(32) float support_rows[kMaxChunks * kLanes * (kMaxChunks * kLanes)];
  const int row_len = chunks * kLanes;
  std::fill(ref_rows, ref_rows + span * row_len, 0.0f);
  std::fill(support_rows, support_rows + span * row_len, 0.0f);
  for (int j = 0; j < span; ++j)
    for (int i = 0; i < span; ++i) {
      ref_rows[j * row_len + i] = ref[j * span + i];
      support_rows[j * row_len + i] = support[j * span + i];
    }
  const CorrelateArgs a{data_.data(), rows_,        plane_pitch_, stride_,     radius_, x_begin_, y_begin_, chunks,
                        ref_rows,     support_rows, noise_taps,   span * span, x,       y,        count,    ncc};
  CorrelateKernel(a);
}

}  // namespace wami

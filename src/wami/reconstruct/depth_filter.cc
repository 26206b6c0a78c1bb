#include "wami/reconstruct/depth_filter.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/core/random.h"

namespace wami {

namespace {

constexpr float kLogFloor = -80.0f;    // log-weights below this are as good as zero (and stay normal floats)
constexpr int kLikelihoodTable = 257;  // entries of the log-likelihood table over ZNCC in [-1, 1]
constexpr int kDraws = 2;              // particles a pixel offers its neighbours' resampling per frame

// Silverman's rule for a 1-D Gaussian kernel over n equally weighted samples: h = (4 / 3n)^(1/5) sigma.
double SilvermanFactor(int n) { return std::pow(4.0 / (3.0 * n), 0.2); }

// exp(x) for x < 88 (log-weights and kernel terms; 0 below -87), to 5e-6 relative: the library's exp was a tenth of
// the filter's time. 2^k by the exponent bits, e^y for |y| <= ln(2)/2 by its Taylor series to y^6.
[[gnu::always_inline]] inline float FastExp(float x) {
  x = std::max(x, -87.0f);
  const float k = std::floor(x * 1.44269504f + 0.5f);
  const float y = x - k * 0.693147181f;
  float p = 1.0f / 720;
  p = p * y + 1.0f / 120;
  p = p * y + 1.0f / 24;
  p = p * y + 1.0f / 6;
  p = p * y + 0.5f;
  p = p * y + 1.0f;
  p = p * y + 1.0f;
  return p * std::bit_cast<float>(std::int32_t(int(k) + 127) << 23);
}

// A draw of zero mean and unit variance for the resampling jitter: the sum of four uniforms (Irwin-Hall,
// near Gaussian within +-3.5 sigma) from one 64-bit draw, instead of Box-Muller's log, cos and sqrt.
[[gnu::always_inline]] inline float KernelNoise(Rng& rng) {
  const std::uint64_t bits = rng.Bits();
  const float sum = float((bits & 0xffff) + ((bits >> 16) & 0xffff) + ((bits >> 32) & 0xffff) + (bits >> 48));
  return (sum * (1.0f / 65536) - 2.0f) * 1.7320508f;
}

// The particle a running sum of `weights` (n of them) passes `target` at: a draw by weight for a target
// uniform in [0, their sum); the last particle where rounding leaves the target unreached.
int IndexByWeight(const float* weights, int n, double target) {
  int k = 0;
  for (; k < n - 1; ++k)
    if ((target -= weights[k]) < 0) break;
  return k;
}

}  // namespace

MatchView MakeMatchView(const cv::Mat& image, const Camera& camera, const Rigid3d& cam_from_world,
                        std::int64_t frame_id, double scale, double smoothing_sigma_px) {
  if (image.empty()) throw Error(fmt::format("frame {}: empty image", frame_id));
  if (!(scale > 0 && scale <= 1)) throw InvalidOption(fmt::format("reconstruct: scale must be in (0, 1], got {}", scale));
  cv::Mat grey;
  if (image.channels() == 3) cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  else if (image.channels() == 4) cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  else grey = image;
  cv::Mat grey_f;
  grey.convertTo(grey_f, CV_32F);
  if (grey_f.cols != camera.width || grey_f.rows != camera.height)
    throw Error(fmt::format("frame {}: image is {} x {}, its camera {} x {}", frame_id, grey_f.cols, grey_f.rows,
                            camera.width, camera.height));

  cv::Matx33d k(camera.fx(), 0, camera.cx(), 0, camera.fy(), camera.cy(), 0, 0, 1);
  using namespace camera_param;
  const cv::Vec<double, 5> dist(camera.params[kK1], camera.params[kK2], camera.params[kP1], camera.params[kP2],
                                camera.params[kK3]);
  cv::Mat map_x, map_y, undistorted;
  cv::initUndistortRectifyMap(k, dist, cv::noArray(), k, grey_f.size(), CV_32FC1, map_x, map_y);
  cv::remap(grey_f, undistorted, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);

  MatchView view;
  view.frame_id = frame_id;
  view.cam_from_world = cam_from_world;
  view.K << camera.fx(), 0, camera.cx(), 0, camera.fy(), camera.cy(), 0, 0, 1;
  if (scale < 1) {
    const cv::Size size(std::max(1, int(std::lround(grey_f.cols * scale))), std::max(1, int(std::lround(grey_f.rows * scale))));
    cv::resize(undistorted, view.image, size, 0, 0, cv::INTER_AREA);
    const double sx = double(size.width) / grey_f.cols, sy = double(size.height) / grey_f.rows;
    // Pixel centres at integers: u' + 0.5 = (u + 0.5) * s.
    view.K(0, 0) *= sx;
    view.K(0, 2) = (view.K(0, 2) + 0.5) * sx - 0.5;
    view.K(1, 1) *= sy;
    view.K(1, 2) = (view.K(1, 2) + 0.5) * sy - 0.5;
  } else {
    view.image = undistorted;
  }
  if (smoothing_sigma_px > 0) cv::GaussianBlur(view.image, view.image, cv::Size(0, 0), smoothing_sigma_px);
  return view;
}

void DepthFilterOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("reconstruct: " + what); };
  if (particles < 2 || particles > 256) fail(fmt::format("filter.particles must be in [2, 256], got {}", particles));
  if (!(min_height_m < max_height_m)) fail("filter.min_height_m must be below filter.max_height_m");
  if (patch_radius < 1 || patch_radius > 5) fail(fmt::format("filter.patch_radius must be in [1, 5], got {}", patch_radius));
  if (patch_stride_px < 1 || patch_stride_px > 4) fail(fmt::format("filter.patch_stride_px must be in [1, 4], got {}", patch_stride_px));
  if (!(min_texture_dn >= 0)) fail("filter.min_texture_dn must be >= 0");
  if (!(ncc_scale > 0)) fail(fmt::format("filter.ncc_scale must be > 0, got {}", ncc_scale));
  if (!(noise_dn >= 0)) fail("filter.noise_dn must be >= 0");
  if (!(support_intensity_dn >= 0)) fail("filter.support_intensity_dn must be >= 0");
  if (!(min_match_ncc >= -1 && min_match_ncc < 1)) fail(fmt::format("filter.min_match_ncc must be in [-1, 1), got {}", min_match_ncc));
  if (!(dense_gap_px > 0) || !(dense_step_px > 0) || dense_max_depths < 2 || dense_max_depths > 4096)
    fail("filter.dense_gap_px and dense_step_px must be > 0, dense_max_depths in [2, 4096]");
  if (!(outlier_probability > 0 && outlier_probability < 1)) fail("filter.outlier_probability must be in (0, 1)");
  if (!(ess_fraction > 0 && ess_fraction <= 1)) fail("filter.ess_fraction must be in (0, 1]");
  if (!(neighbour_fraction >= 0 && neighbour_fraction <= 1)) fail("filter.neighbour_fraction must be in [0, 1]");
  if (neighbour_max_offset_px < 1 || neighbour_max_offset_px > 1024) fail("filter.neighbour_max_offset_px must be in [1, 1024]");
  if (!(neighbour_intensity_dn > 0)) fail("filter.neighbour_intensity_dn must be > 0");
  if (!(min_jitter_m > 0)) fail("filter.min_jitter_m must be > 0");
  if (!(pixel_sigma_px >= 0)) fail("filter.pixel_sigma_px must be >= 0");
}

DepthFilter::DepthFilter(const DepthFilterOptions& options, MatchView reference, double ground_z, std::uint64_t seed)
    : o_(options), ref_(std::move(reference)), ground_z_(ground_z), seed_(seed) {
  o_.Check();
  WAMI_CHECK(ref_.image.type() == CV_32F && ref_.image.isContinuous());
  n_ = o_.particles;
  const int r = o_.patch_radius, s = o_.patch_stride_px;
  taps_ = (2 * r + 1) * (2 * r + 1);
  margin_ = r * s + 1;
  const int w = ref_.width(), h = ref_.height();
  const std::size_t pixels = std::size_t(w) * h;
  const Eigen::Matrix3d rot = ref_.cam_from_world.RotationMatrix();
  centre_ = -(rot.transpose() * ref_.cam_from_world.translation);
  up_cam_ = rot * Eigen::Vector3d::UnitZ();
  const Eigen::Matrix3d k_inv = ref_.K.inverse();

  patch_.assign(pixels * taps_, 0.0f);
  support_.assign(pixels * taps_, 1.0f);
  textured_.assign(pixels, 0);
  rise_.assign(pixels, 0.0f);
  z_lo_.assign(pixels, std::numeric_limits<float>::quiet_NaN());
  z_hi_.assign(pixels, std::numeric_limits<float>::quiet_NaN());
  depth_.assign(pixels * n_, std::numeric_limits<float>::quiet_NaN());
  logw_.assign(pixels * n_, 0.0f);
  weight_.assign(pixels * n_, 1.0f);
  weight_sum_.assign(pixels, float(n_));
  depth_next_.assign(pixels * n_, 0.0f);
  logw_next_.assign(pixels * n_, 0.0f);
  spread_.assign(pixels, 0.0f);
  evidence_.assign(pixels, 0);
  dense_span_.assign(pixels, 0.0f);
  draw_height_.assign(pixels * kDraws, 0.0f);

  const float* img = ref_.image.ptr<float>();
  const double min_var = o_.min_texture_dn * o_.min_texture_dn;
  const double noise_var = o_.noise_dn * o_.noise_dn;
  const double inv_support = o_.support_intensity_dn > 0 ? 1.0 / o_.support_intensity_dn : 0.0;
  tbb::parallel_for(tbb::blocked_range<int>(margin_, h - margin_), [&](const tbb::blocked_range<int>& rows) {
    std::vector<float> samples(taps_);
    std::vector<double> support(taps_);
    for (int v = rows.begin(); v < rows.end(); ++v) {
      for (int u = margin_; u < w - margin_; ++u) {
        const std::size_t pix = std::size_t(v) * w + u;
        const Eigen::Vector3d q = k_inv * Eigen::Vector3d(u, v, 1);
        const double rise = q.dot(up_cam_);  // world dz per metre of camera depth
        if (rise > -1e-6) continue;          // looks at or above the horizon
        rise_[pix] = float(rise);
        // Higher heights are nearer the camera.
        z_lo_[pix] = float((ground_z_ + o_.max_height_m - centre_.z()) / rise);
        z_hi_[pix] = float((ground_z_ + o_.min_height_m - centre_.z()) / rise);
        if (!(z_lo_[pix] > 0)) z_lo_[pix] = 1.0f;  // the camera is inside the prior's height range
        double sum = 0, sum2 = 0;
        int t = 0;
        for (int j = -r; j <= r; ++j)
          for (int i = -r; i <= r; ++i) {
            const float value = img[(v + j * s) * w + u + i * s];
            samples[t++] = value;
            sum += value;
            sum2 += double(value) * value;
          }
        const double mean = sum / taps_;
        const double var = std::max(0.0, sum2 / taps_ - mean * mean);
        textured_[pix] = var >= min_var && var > 1e-6;
        // Adaptive support: taps unlike the centre pixel (likely another surface) count less, so a patch
        // straddling a roof edge does not drag the pixel to the edge's depth. Weights sum to taps_.
        const float centre_value = samples[taps_ / 2];
        double weight_total = 0;
        for (int k = 0; k < taps_; ++k) {
          support[k] = inv_support > 0 ? std::exp(-std::abs(samples[k] - centre_value) * inv_support) : 1.0;
          weight_total += support[k];
        }
        double wmean = 0;
        for (int k = 0; k < taps_; ++k) wmean += (support[k] *= taps_ / weight_total) * samples[k];
        wmean /= taps_;
        double wvar = 0;
        for (int k = 0; k < taps_; ++k) wvar += support[k] * (samples[k] - wmean) * (samples[k] - wmean);
        wvar /= taps_;
        // Noise-regularised normalisation: a patch barely above the noise correlates weakly with anything.
        const double norm = std::sqrt((wvar + noise_var) * taps_);
        for (int k = 0; k < taps_; ++k) {
          patch_[pix * taps_ + k] = norm > 0 ? float(support[k] * (samples[k] - wmean) / norm) : 0.0f;
          support_[pix * taps_ + k] = float(support[k]);
        }
        // Stratified draws from the prior, uniform in height.
        Rng rng(Hash(seed_, pix, 0x1917));
        const double h_span = o_.max_height_m - o_.min_height_m;
        for (int k = 0; k < n_; ++k) {
          const double height = o_.min_height_m + h_span * (k + rng.Uniform()) / n_;
          const double z = (ground_z_ + height - centre_.z()) / rise;
          depth_[pix * n_ + k] = float(std::clamp(z, double(z_lo_[pix]), double(z_hi_[pix])));
        }
        for (int d = 0; d < kDraws; ++d) draw_height_[pix * kDraws + d] = depth_[pix * n_ + d * n_ / 2] * rise_[pix];
      }
    }
  });
}

FrameUpdateStats DepthFilter::Update(const MatchView& frame) {
  const auto t0 = std::chrono::steady_clock::now();
  WAMI_CHECK(frame.image.type() == CV_32F && frame.image.isContinuous());
  const int w = ref_.width(), h = ref_.height();
  const int fw = frame.width(), fh = frame.height();
  const Eigen::Matrix3d r_ref = ref_.cam_from_world.RotationMatrix();
  const Eigen::Matrix3d r_new = frame.cam_from_world.RotationMatrix();
  const Eigen::Matrix3d r_rel = r_new * r_ref.transpose();
  const Eigen::Vector3d t_rel = frame.cam_from_world.translation - r_rel * ref_.cam_from_world.translation;
  const Eigen::Matrix3d k_inv = ref_.K.inverse();
  const Eigen::Matrix3d m = frame.K * r_rel * k_inv;       // depth-scaled ray -> homogeneous pixel
  const Eigen::Vector3d h0 = frame.K * t_rel;
  const double plane_dist = ground_z_ - centre_.z();
  const Eigen::Matrix3d hg = frame.K * (r_rel + t_rel * up_cam_.transpose() / plane_dist) * k_inv;  // ground homography

  const int r = o_.patch_radius, s = o_.patch_stride_px;
  const Eigen::Matrix3d ref_from_frame = hg.inverse();  // new-frame pixel -> reference pixel of its ground point
  const Eigen::Vector3d q0 = ref_from_frame * h0;
  // The frame resampled onto the reference's grid through the ground homography, over the area any
  // pixel's prior depth range can reach: the box of the image corners' rays between the prior's lowest
  // and highest points (the rays of the other pixels lie within their hull), at most 1024 px beyond the
  // reference. Depths that land outside it count as outside the frame.
  {
    const double cap = 1024;
    double x_min = 0, x_max = w - 1, y_min = 0, y_max = h - 1;
    for (const int cu : {margin_, w - 1 - margin_})
      for (const int cv : {margin_, h - 1 - margin_}) {
        const std::size_t pix = std::size_t(cv) * w + cu;
        if (!(z_hi_[pix] > 0)) continue;
        const Eigen::Vector3d a = ref_from_frame * (m * Eigen::Vector3d(cu, cv, 1));
        for (const float z : {z_lo_[pix], z_hi_[pix]}) {
          const Eigen::Vector3d q = a * z + q0;
          if (!(q.z() > 1e-9)) {
            x_min = -cap, x_max = w - 1 + cap, y_min = -cap, y_max = h - 1 + cap;
            continue;
          }
          x_min = std::min(x_min, q.x() / q.z()), x_max = std::max(x_max, q.x() / q.z());
          y_min = std::min(y_min, q.y() / q.z()), y_max = std::max(y_max, q.y() / q.z());
        }
      }
    const int pad = r * s + 2;
    const int x0 = int(std::floor(std::max(x_min, -cap))) - pad, x1 = int(std::ceil(std::min(x_max, w - 1 + cap))) + pad;
    const int y0 = int(std::floor(std::max(y_min, -cap))) - pad, y1 = int(std::ceil(std::min(y_max, h - 1 + cap))) + pad;
    warped_.Build(frame.image, hg, x0, y0, x1 - x0 + 1, y1 - y0 + 1, s, r);
  }
  const float eps = float(o_.outlier_probability);
  const float inv_scale = float(1.0 / o_.ncc_scale);
  const float log_out = std::log(eps);
  std::array<float, kLikelihoodTable> table;
  for (int i = 0; i < kLikelihoodTable; ++i) {
    const double ncc = -1.0 + 2.0 * i / (kLikelihoodTable - 1);
    table[i] = float(std::log(eps + (1 - eps) * std::exp(-(1 - ncc) * inv_scale)));
  }
  // The log-likelihood of the weakest match a frame must offer some depth to count for a pixel.
  const bool match_bar = o_.min_match_ncc > -1;
  const float min_match_ll =
      match_bar ? float(std::log(eps + (1 - eps) * std::exp(-(1 - o_.min_match_ncc) * inv_scale))) : 0.0f;
  const float noise_taps = float(o_.noise_dn * o_.noise_dn * taps_);
  const int n = n_, taps = taps_;
  const double ess_limit = o_.ess_fraction * n;
  const double silverman = SilvermanFactor(n);

  const float dense_gap = float(o_.dense_gap_px), dense_step = float(o_.dense_step_px);
  const int dense_max = o_.dense_max_depths;
  const float dense_regrowth = 1.5f;
  std::vector<std::uint8_t> needs(std::size_t(w) * h, 0);
  std::atomic<std::int64_t> informed{0}, resampled{0}, dense{0};
  // One of a pixel's particles drawn by its weights (`total` their sum): what its neighbours' resampling
  // takes from it, kept in one compact array so those scattered reads stay in cache.
  const std::uint64_t draw_seed = Hash(seed_, std::uint64_t(frames_), 0xd7a3);
  auto DrawByWeight = [&](const float* depth, const float* weights, double total, std::size_t pix, float rise) {
    const std::uint64_t bits = Hash(draw_seed, pix);
    for (int d = 0; d < kDraws; ++d) {
      const double target = double((bits >> (32 * d)) & 0xffffffffu) * 0x1.0p-32 * total;
      draw_height_[pix * kDraws + d] = depth[IndexByWeight(weights, n, target)] * rise;
    }
  };
  tbb::parallel_for(tbb::blocked_range<int>(margin_, h - margin_), [&](const tbb::blocked_range<int>& rows) {
    const int most = std::max(dense_max, n);
    std::vector<float> ll(n), wts(n), prior(most), zs(most), grid_ll(most), qx(most), qy(most), ncc(most);
    std::vector<int> slot(most);
    std::vector<double> post(most);
    std::int64_t informed_local = 0, resampled_local = 0, dense_local = 0;
    for (int v = rows.begin(); v < rows.end(); ++v) {
      for (int u = margin_; u < w - margin_; ++u) {
        const std::size_t pix = std::size_t(v) * w + u;
        if (!(z_hi_[pix] > 0)) continue;
        float* depth = &depth_[pix * n];
        float* logw = &logw_[pix * n];
        if (textured_[pix]) {
          const Eigen::Vector3d p(u, v, 1);
          const Eigen::Vector3d md = m * p;
          const Eigen::Vector3d g = hg * p;
          if (!(g.z() > 1e-9)) continue;  // the ground plane is behind the new camera: nothing to learn
          // Half extent of the patch in the new frame, by the ground's local affinity there.
          float max_x = 0, max_y = 0;
          {
            const double gx = g.x() / g.z(), gy = g.y() / g.z();
            const double j00 = (hg(0, 0) - gx * hg(2, 0)) / g.z(), j01 = (hg(0, 1) - gx * hg(2, 1)) / g.z();
            const double j10 = (hg(1, 0) - gy * hg(2, 0)) / g.z(), j11 = (hg(1, 1) - gy * hg(2, 1)) / g.z();
            max_x = float(r * s * (std::abs(j00) + std::abs(j01)));
            max_y = float(r * s * (std::abs(j10) + std::abs(j11)));
          }
          const float* ref_patch = &patch_[pix * taps];
          const float* ref_support = &support_[pix * taps];
          const float mx = float(md.x()), my = float(md.y()), mz = float(md.z());
          const float hx0 = float(h0.x()), hy0 = float(h0.y()), hz0 = float(h0.z());
          const Eigen::Vector3d qd = ref_from_frame * md;  // reference-grid position per metre of depth
          const float qax = float(qd.x()), qay = float(qd.y()), qaz = float(qd.z());
          const float qbx = float(q0.x()), qby = float(q0.y()), qbz = float(q0.z());
          const float lo_x = max_x, hi_x = float(fw - 1) - max_x - 1e-3f;
          const float lo_y = max_y, hi_y = float(fh - 1) - max_y - 1e-3f;
          auto pixel_of = [&](float z, float* px, float* py) {
            const float hz = hz0 + z * mz;
            if (!(hz > 1e-6f)) return false;
            *px = (hx0 + z * mx) / hz, *py = (hy0 + z * my) / hz;
            return true;
          };
          // Log-likelihoods of `count` depths; `inside` counts those whose patch lies inside the frame. When
          // no depth reaches min_match_ncc, the pixel's surface is likely hidden in this frame, whose best
          // (partial) match would pull it towards the occluder's depth (fattened edges): the frame tells it
          // nothing (all zero, none inside).
          auto logliks = [&](const float* z, int count, float* out, int* inside) {
            int held = 0;
            for (int k = 0; k < count; ++k) {
              out[k] = log_out;
              float px, py;
              if (!pixel_of(z[k], &px, &py)) continue;
              if (!(px >= lo_x && px <= hi_x && py >= lo_y && py <= hi_y)) continue;
              const float qz = qbz + z[k] * qaz;
              if (!(qz > 1e-6f)) continue;
              const float gx = (qbx + z[k] * qax) / qz, gy = (qby + z[k] * qay) / qz;
              if (!warped_.Holds(gx, gy)) continue;
              qx[held] = gx, qy[held] = gy, slot[held++] = k;
            }
            warped_.Correlate(ref_patch, ref_support, noise_taps, qx.data(), qy.data(), held, ncc.data());
            for (int i = 0; i < held; ++i) {
              // Log-likelihood from a table over ZNCC in [-1, 1] (linear between entries): two
              // transcendental calls per particle were a third of the update.
              const float t = std::clamp((ncc[i] + 1.0f) * float(kLikelihoodTable - 1) * 0.5f, 0.0f,
                                         float(kLikelihoodTable - 1) - 1e-3f);
              const int i0 = int(t);
              out[slot[i]] = table[i0] + (t - float(i0)) * (table[i0 + 1] - table[i0]);
            }
            if (match_bar && count > 0 && !(*std::max_element(out, out + count) >= min_match_ll)) {
              std::fill(out, out + count, 0.0f);
              return;
            }
            *inside += held;
          };
          // How far apart the particles land in this frame: sparser than it resolves -> dense proposal.
          float z_min = std::numeric_limits<float>::infinity(), z_max = -z_min;
          for (int k = 0; k < n; ++k)
            if (logw[k] > -12.0f) z_min = std::min(z_min, depth[k]), z_max = std::max(z_max, depth[k]);
          // Kernel of the particles' density: the regularised filter's Silverman width, but never wider
          // than the particles' mean gap (a multi-modal set would otherwise be smeared into one lump).
          const float gap = n > 1 && z_max > z_min ? (z_max - z_min) / float(n - 1) : float(o_.min_jitter_m);
          const float bandwidth = std::max(float(o_.min_jitter_m), std::min(float(silverman) * spread_[pix], gap));
          float a = frames_ == 0 ? z_lo_[pix] : std::max(z_lo_[pix], z_min - 2 * bandwidth);
          float b = frames_ == 0 ? z_hi_[pix] : std::min(z_hi_[pix], z_max + 2 * bandwidth);
          float ax, ay, bx, by;
          const bool both = pixel_of(a, &ax, &ay) && pixel_of(b, &bx, &by);
          const float span_px = both ? std::hypot(bx - ax, by - ay) : float(dense_max);
          int inside = 0;
          // Particles that all land within a twentieth of a pixel get the same likelihood: nothing to learn.
          {
            float sx, sy, tx, ty;
            if (frames_ > 0 && pixel_of(z_min, &sx, &sy) && pixel_of(z_max, &tx, &ty) &&
                std::hypot(tx - sx, ty - sy) < 0.05f && sx >= lo_x && sx <= hi_x && sy >= lo_y && sy <= hi_y) {
              ++informed_local;
              if (evidence_[pix] < 255) ++evidence_[pix];
              continue;
            }
          }
          // A dense pass again only once the frames' parallax has grown well beyond that of the last one:
          // a pixel whose likelihood stays flat gains nothing from re-sweeping the same support.
          if (frames_ == 0 || (span_px > dense_gap * float(n) && span_px > dense_regrowth * dense_span_[pix])) {
            dense_span_[pix] = span_px;
            const int grid = std::clamp(int(std::ceil(span_px / dense_step)), n, dense_max);
            const float dz = (b - a) / float(grid);
            // Prior on the grid: uniform at the start, else the particles' kernel density.
            std::fill(prior.begin(), prior.begin() + grid, frames_ == 0 ? 1.0f : 0.0f);
            if (frames_ > 0) {
              const float sigma_cells = bandwidth / dz;
              const int reach = std::min(grid, int(std::ceil(3 * sigma_cells)));
              const float sigma = std::max(sigma_cells, 0.5f);
              const float step_ratio = FastExp(-1.0f / (sigma * sigma));
              for (int k = 0; k < n; ++k) {
                if (!(logw[k] > -12.0f)) continue;  // as good as no weight (as for the span above)
                const float wk = FastExp(logw[k]);
                const float c = (depth[k] - a) / dz - 0.5f;
                const int c0 = int(std::lround(c));
                const int first = std::max(0, c0 - reach), last = std::min(grid - 1, c0 + reach);
                // The Gaussian along the cells by recurrence, exp(-d^2/2) from one cell to the next:
                // its ratio falls by exp(-1/sigma^2) a cell (three exps a particle instead of one a cell).
                const float d = (float(first) - c) / sigma;
                float kernel = wk * FastExp(-0.5f * d * d);
                float ratio = FastExp(-d / sigma - 0.5f / (sigma * sigma));
                for (int g2 = first; g2 <= last; ++g2) {
                  prior[g2] += kernel;
                  kernel *= ratio;
                  ratio *= step_ratio;
                }
              }
            }
            int live = 0;
            for (int g2 = 0; g2 < grid; ++g2)
              if (prior[g2] > 0) zs[live++] = a + (float(g2) + 0.5f) * dz;
            int inside_grid = 0;
            logliks(zs.data(), live, grid_ll.data(), &inside_grid);
            double total = 0;
            for (int g2 = 0, k = 0; g2 < grid; ++g2)
              post[g2] = total += prior[g2] > 0 ? double(prior[g2]) * FastExp(grid_ll[k++]) : 0.0;
            inside = inside_grid * n / grid;
            if (total > 0) {
              // Systematic draws from the grid posterior, uniform within a cell.
              Rng rng(Hash(seed_, pix, std::uint64_t(frames_) + 0xde45e));
              const double step = total / n;
              double pos = rng.Uniform() * step;
              int g2 = 0;
              for (int k = 0; k < n; ++k, pos += step) {
                while (g2 < grid - 1 && post[g2] < pos) ++g2;
                depth[k] = std::clamp(a + (float(g2) + float(rng.Uniform())) * dz, z_lo_[pix], z_hi_[pix]);
                ll[k] = 0;
                logw[k] = 0;
              }
            } else {
              std::fill(ll.begin(), ll.end(), 0.0f);
            }
            ++dense_local;
          } else {
            logliks(depth, n, ll.data(), &inside);
          }
          if (inside * 2 >= n) {
            ++informed_local;
            if (evidence_[pix] < 255) ++evidence_[pix];
          }
          float max_lw = -std::numeric_limits<float>::infinity();
          for (int k = 0; k < n; ++k) max_lw = std::max(max_lw, logw[k] += ll[k]);
          double sw = 0, sw2 = 0, swz = 0;
          for (int k = 0; k < n; ++k) {
            logw[k] = std::max(kLogFloor, logw[k] - max_lw);
            wts[k] = FastExp(logw[k]);
            weight_[pix * n + k] = wts[k];
            sw += wts[k];
            sw2 += double(wts[k]) * wts[k];
            swz += wts[k] * depth[k];
          }
          const double mean = swz / sw;
          double var = 0;
          for (int k = 0; k < n; ++k) var += wts[k] * (depth[k] - mean) * (depth[k] - mean);
          spread_[pix] = float(std::sqrt(var / sw));
          weight_sum_[pix] = float(sw);
          if (sw * sw < ess_limit * sw2) needs[pix] = 1;
          DrawByWeight(depth, wts.data(), sw, pix, rise_[pix]);
        } else {
          // No texture: no evidence of its own; the spatial prior (its neighbours) refills it.
          double sw = 0, swz = 0, swz2 = 0;
          for (int k = 0; k < n; ++k) {
            const double wk = weight_[pix * n + k];
            sw += wk, swz += wk * depth[k], swz2 += wk * depth[k] * depth[k];
          }
          const double mean = swz / sw;
          spread_[pix] = float(std::sqrt(std::max(0.0, swz2 / sw - mean * mean)));
          needs[pix] = 2;
          DrawByWeight(depth, &weight_[pix * n], sw, pix, rise_[pix]);
        }
        resampled_local += needs[pix] != 0;
      }
    }
    informed += informed_local;
    resampled += resampled_local;
    dense += dense_local;
  });
  Resample(needs, Hash(seed_, std::uint64_t(frame.frame_id), std::uint64_t(frames_) + 0x5eed));
  ++frames_;
  FrameUpdateStats stats;
  stats.frame_id = frame.frame_id;
  const double interior = double(std::max(0, w - 2 * margin_)) * std::max(0, h - 2 * margin_);
  stats.informed_fraction = interior > 0 ? double(informed) / interior : 0;
  stats.resampled_fraction = interior > 0 ? double(resampled) / interior : 0;
  stats.dense_fraction = interior > 0 ? double(dense) / interior : 0;
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return stats;
}

void DepthFilter::Resample(const std::vector<std::uint8_t>& needs, std::uint64_t step_seed) {
  const int w = ref_.width(), h = ref_.height();
  const int n = n_;
  const double silverman = SilvermanFactor(n);
  const float* img = ref_.image.ptr<float>();
  int levels = 1;
  while ((1 << levels) <= o_.neighbour_max_offset_px) ++levels;  // offsets 1, 2, 4, ..., <= max
  static constexpr int kDx[8] = {1, 1, 0, -1, -1, -1, 0, 1};
  static constexpr int kDy[8] = {0, 1, 1, 1, 0, -1, -1, -1};
  const double inv_dn = 1.0 / o_.neighbour_intensity_dn;

  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& rows) {
    std::vector<double> cdf(n);
    for (int v = rows.begin(); v < rows.end(); ++v) {
      for (int u = 0; u < w; ++u) {
        const std::size_t pix = std::size_t(v) * w + u;
        float* out_z = &depth_next_[pix * n];
        float* out_w = &logw_next_[pix * n];
        const float* in_z = &depth_[pix * n];
        const float* in_w = &logw_[pix * n];
        if (!needs[pix]) {
          std::copy(in_z, in_z + n, out_z);
          std::copy(in_w, in_w + n, out_w);
          continue;
        }
        Rng rng(Hash(step_seed, pix));
        // Own weights' cumulative distribution.
        double total = 0;
        const float* in_lin = &weight_[pix * n];
        for (int k = 0; k < n; ++k) cdf[k] = total += in_lin[k];
        const int from_neighbours = needs[pix] == 2 ? n : int(std::lround(o_.neighbour_fraction * n));
        const int own = n - from_neighbours;
        const double own_jitter = std::max(o_.min_jitter_m, silverman * spread_[pix]);
        // Systematic resampling of the own share.
        const double step = total / std::max(own, 1);
        double pos = rng.Uniform() * step;
        int idx = 0;
        for (int k = 0; k < own; ++k, pos += step) {
          while (idx < n - 1 && cdf[idx] < pos) ++idx;
          out_z[k] = float(in_z[idx] + own_jitter * KernelNoise(rng));
        }
        const float intensity = img[pix];
        for (int k = own; k < n; ++k) {
          std::size_t q = pix;
          for (int attempt = 0; attempt < 4; ++attempt) {
            // Direction, distance and the acceptance draw from one 64-bit draw (3 bits, 32 bits scaled to
            // the levels without a division, 24 bits).
            const std::uint64_t bits = rng.Bits();
            const int dir = int(bits & 7);
            const int dist = 1 << int(((bits >> 3) & 0xffffffffu) * std::uint64_t(levels) >> 32);
            const float accept = float(bits >> 40) * 0x1.0p-24f;
            const int qu = u + kDx[dir] * dist, qv = v + kDy[dir] * dist;
            if (qu < 0 || qv < 0 || qu >= w || qv >= h) continue;
            const std::size_t cand = std::size_t(qv) * w + qu;
            if (!(z_hi_[cand] > 0)) continue;
            // Similar intensity (likely the same surface), and a tighter posterior than this pixel's own:
            // unresolved pixels (roof interiors) pull from the resolved ones (their textured edges).
            const float confidence = spread_[cand] <= spread_[pix] ? 1.0f : spread_[pix] / spread_[cand];
            if (accept < confidence * FastExp(-std::abs(img[cand] - intensity) * float(inv_dn))) {
              q = cand;
              break;
            }
          }
          // One particle of pixel q, drawn by its weight, carried over at the same height: a neighbour's
          // is the one it drew at this frame's update (a particle per neighbour and frame).
          double z;
          if (q != pix) {
            z = double(draw_height_[q * kDraws + (rng.Bits() >> 63)]) / rise_[pix];
          } else {
            z = in_z[IndexByWeight(in_lin, n, rng.Uniform() * weight_sum_[pix])];
          }
          const double jitter = std::max(o_.min_jitter_m, silverman * spread_[q]);
          out_z[k] = float(z + jitter * KernelNoise(rng));
        }
        for (int k = 0; k < n; ++k) {
          out_z[k] = std::clamp(out_z[k], z_lo_[pix], z_hi_[pix]);
          out_w[k] = 0.0f;
        }
      }
    }
  });
  depth_.swap(depth_next_);
  logw_.swap(logw_next_);
  // The resampled sets are equally weighted (after every pixel has read its neighbours' old weights).
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, needs.size()), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t pix = r.begin(); pix < r.end(); ++pix)
      if (needs[pix]) {
        std::fill(&weight_[pix * n], &weight_[pix * n] + n, 1.0f);
        weight_sum_[pix] = float(n);
      }
  });
}

DepthMap DepthFilter::Estimate() const {
  const int w = ref_.width(), h = ref_.height();
  const std::size_t pixels = std::size_t(w) * h;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  DepthMap map;
  map.width = w;
  map.height = h;
  map.K = ref_.K;
  map.cam_from_world = ref_.cam_from_world;
  map.frame_id = ref_.frame_id;
  for (auto* field : {&map.depth, &map.depth_mean, &map.depth_std, &map.depth_lo, &map.depth_hi, &map.le90, &map.ce90})
    field->assign(pixels, nan);
  map.evidence = evidence_;
  const Eigen::Matrix3d k_inv = ref_.K.inverse();
  const Eigen::Matrix3d world_from_cam = ref_.cam_from_world.RotationMatrix().transpose();
  const int n = n_;
  const double silverman = SilvermanFactor(n);
  const double focal = ref_.K(0, 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& rows) {
    std::vector<double> wts(n);
    std::vector<int> order(n);
    for (int v = rows.begin(); v < rows.end(); ++v) {
      for (int u = 0; u < w; ++u) {
        const std::size_t pix = std::size_t(v) * w + u;
        if (!(z_hi_[pix] > 0) || std::isnan(depth_[pix * n])) continue;
        const float* z = &depth_[pix * n];
        const float* lw = &logw_[pix * n];
        double sw = 0, swz = 0;
        for (int k = 0; k < n; ++k) {
          wts[k] = std::exp(double(lw[k]));
          sw += wts[k];
          swz += wts[k] * z[k];
        }
        const double mean = swz / sw;
        double var = 0;
        for (int k = 0; k < n; ++k) var += wts[k] * (z[k] - mean) * (z[k] - mean);
        var /= sw;
        const double bandwidth = std::max(o_.min_jitter_m, silverman * std::sqrt(var));
        // Mode of the particles' kernel density (Epanechnikov kernel of the Silverman width: no exp).
        double best = -1, mode = mean;
        const double inv_h2 = 1.0 / (bandwidth * bandwidth);
        for (int k = 0; k < n; ++k) {
          double density = 0;
          for (int j = 0; j < n; ++j) density += wts[j] * std::max(0.0, 1.0 - (z[k] - z[j]) * (z[k] - z[j]) * inv_h2);
          if (density > best) best = density, mode = z[k];
        }
        // 5 % and 95 % quantiles, widened by the kernel.
        std::iota(order.begin(), order.end(), 0);
        std::sort(order.begin(), order.end(), [&](int a, int b) { return z[a] < z[b]; });
        double acc = 0, q05 = z[order[0]], q95 = z[order[n - 1]];
        bool have05 = false;
        for (int k = 0; k < n; ++k) {
          acc += wts[order[k]] / sw;
          if (!have05 && acc >= 0.05) q05 = z[order[k]], have05 = true;
          if (acc >= 0.95) {
            q95 = z[order[k]];
            break;
          }
        }
        const double kernel90 = 1.645 * bandwidth;
        const double lo = mode - std::hypot(std::max(0.0, mode - q05), kernel90);
        const double hi = mode + std::hypot(std::max(0.0, q95 - mode), kernel90);
        const Eigen::Vector3d dir = world_from_cam * (k_inv * Eigen::Vector3d(u, v, 1));  // world metres per metre of depth
        const double half90 = std::max(hi - mode, mode - lo);
        const double sigma_perp = o_.pixel_sigma_px * mode * dir.norm() / focal;
        const double sin_off_nadir = dir.head<2>().norm() / dir.norm();
        map.depth[pix] = float(mode);
        map.depth_mean[pix] = float(mean);
        map.depth_std[pix] = float(std::sqrt(var + bandwidth * bandwidth));
        map.depth_lo[pix] = float(lo);
        map.depth_hi[pix] = float(hi);
        map.le90[pix] = float(std::hypot(half90 * std::abs(dir.z()), 1.645 * sigma_perp * sin_off_nadir));
        map.ce90[pix] = float(std::hypot(half90 * dir.head<2>().norm(), 2.146 * sigma_perp));
      }
    }
  });
  return map;
}

std::size_t DepthFilter::StateBytes() const {
  const std::size_t per_particle = 5 * sizeof(float);  // depth, log-weight, their next copies, linear weight
  const std::size_t per_pixel = 2 * taps_ * sizeof(float) + (7 + kDraws) * sizeof(float) + 2;  // patch, support, rise, bounds, spread, sums, span, draws
  return std::size_t(ref_.width()) * ref_.height() * (n_ * per_particle + per_pixel);
}

Eigen::Matrix3d DepthMap::WorldCovariance(int u, int v, double pixel_sigma_px) const {
  const std::size_t pix = std::size_t(v) * width + u;
  const Eigen::Vector3d q = K.inverse() * Eigen::Vector3d(u, v, 1);
  const double z = depth[pix];
  const double sd = depth_std[pix];
  const Eigen::Vector3d qn = q.normalized();
  const double sigma_perp = pixel_sigma_px * z * q.norm() / K(0, 0);
  const Eigen::Matrix3d cam = sd * sd * q * q.transpose() +
                              sigma_perp * sigma_perp * (Eigen::Matrix3d::Identity() - qn * qn.transpose());
  const Eigen::Matrix3d r = cam_from_world.RotationMatrix();
  return r.transpose() * cam * r;
}

}  // namespace wami

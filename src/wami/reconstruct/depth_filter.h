// Dense per-pixel depth by recursive Bayesian particle filtering (paper section 2).
//
// Every pixel of a reference frame holds a set of particles over depth along its ray (depth = camera-frame
// z, metres), drawn from a terrain prior (heights above a ground plane). Each further frame reweights them
// by a photometric likelihood: the zero-mean normalised cross-correlation (ZNCC) of a small patch around
// the pixel with the patch at the particle's projection (regularised by the image noise, so faint patches
// correlate weakly instead of randomly), warped by the ground plane's local affinity, in a
// robust mixture whose outlier part stands for occlusion, glints and movers:
//     L(ncc) = outlier_probability + (1 - outlier_probability) * exp(-(1 - ncc) / ncc_scale).
// When a pixel's effective sample size drops below `ess_fraction` of its particles, it is resampled: most
// new particles come from its own set, a share from the sets of neighbouring pixels (at 1, 2, 4, ... px,
// preferring neighbours of similar reference intensity and a tighter posterior, carried over at the same
// height), and all are
// jittered with a kernel from the set's own spread (regularised particle filter). Pixels whose patch has
// no texture get no photometric evidence and are refilled from their neighbours on every frame, so that
// roofs, streets and walls fill in from their textured edges as frames accumulate.
//
// Images are undistorted beforehand (MatchView): projection is pinhole, pixel centres at integers
// (OpenCV convention), world = dataset CRS - origin, metres.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/reconstruct/patch_ncc.h"
#include "wami/sensor/camera.h"

namespace wami {

// One frame ready for matching: grey, float, undistorted to a pinhole camera, optionally downscaled.
struct MatchView {
  cv::Mat image;                                  // CV_32F, grey levels of the source image
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // pinhole intrinsics of `image`
  Rigid3d cam_from_world;
  std::int64_t frame_id = 0;
  int width() const { return image.cols; }
  int height() const { return image.rows; }
};

// Undistorts `image` (grey or colour, 8 or 16 bit or float) taken by `camera`, scales it by `scale`
// (<= 1) and smooths it with a Gaussian of `smoothing_sigma_px` (0: none) against aliasing of the patches.
MatchView MakeMatchView(const cv::Mat& image, const Camera& camera, const Rigid3d& cam_from_world,
                        std::int64_t frame_id, double scale, double smoothing_sigma_px);

struct DepthFilterOptions {
  int particles = 16;                 // particles per pixel
  double min_height_m = -15;          // prior: lowest height above the ground plane
  double max_height_m = 150;          // prior: highest height above the ground plane (stacks)
  int patch_radius = 2;               // patch samples each side of the centre: (2r+1)^2 samples
  int patch_stride_px = 2;            // spacing of the patch samples
  double min_texture_dn = 1.5;        // patch standard deviation below which a pixel has no photometric evidence
  double ncc_scale = 0.15;            // likelihood width in (1 - ZNCC)
  double noise_dn = 1.0;              // image noise (1 sigma, grey levels): regularises the ZNCC of faint patches
  double support_intensity_dn = 8.0;  // adaptive support: a tap this far from the centre's grey level weighs 1/e (0: off)
  double min_match_ncc = -1;          // a frame whose best ZNCC for a pixel is below this tells it nothing (-1: off)
  double outlier_probability = 0.05;  // weight of the occlusion/outlier part of the likelihood mixture
  double ess_fraction = 0.5;          // resample when the effective sample size falls below this share
  double neighbour_fraction = 0.25;   // share of a resampled set drawn from neighbouring pixels
  int neighbour_max_offset_px = 32;   // farthest neighbour a particle is drawn from
  double neighbour_intensity_dn = 8;  // intensity difference at which a neighbour is 1/e as likely
  double min_jitter_m = 0.05;         // smallest resampling jitter (depth, metres)
  double pixel_sigma_px = 0.5;        // 1-sigma camera error across the ray (calibration), pixels
  double dense_gap_px = 1.5;          // particles landing farther apart than this in a frame -> dense proposal
  double dense_step_px = 0.5;         // spacing of the dense proposal's depths in the frame, px
  int dense_max_depths = 48;          // most depths a dense proposal evaluates
  template <class V>
  void VisitFields(V& v) {
    v("particles", particles, "particles per pixel");
    v("min_height_m", min_height_m, "prior: lowest height above the ground plane, m");
    v("max_height_m", max_height_m, "prior: highest height above the ground plane, m");
    v("patch_radius", patch_radius, "patch samples each side of the centre");
    v("patch_stride_px", patch_stride_px, "spacing of the patch samples, px");
    v("min_texture_dn", min_texture_dn, "patch std below which a pixel has no photometric evidence, grey levels");
    v("ncc_scale", ncc_scale, "likelihood width in 1 - ZNCC");
    v("noise_dn", noise_dn, "image noise, 1 sigma grey levels: regularises the ZNCC of faint patches");
    v("support_intensity_dn", support_intensity_dn, "adaptive support: grey-level difference weighing a tap 1/e, 0 = off");
    v("min_match_ncc", min_match_ncc, "a frame whose best ZNCC for a pixel is below this is skipped for it (occlusion); -1 = off");
    v("outlier_probability", outlier_probability, "occlusion/outlier weight of the likelihood mixture");
    v("ess_fraction", ess_fraction, "resample below this effective sample size share");
    v("neighbour_fraction", neighbour_fraction, "share of a resampled set drawn from neighbouring pixels");
    v("neighbour_max_offset_px", neighbour_max_offset_px, "farthest neighbour a particle is drawn from, px");
    v("neighbour_intensity_dn", neighbour_intensity_dn, "intensity difference making a neighbour 1/e as likely");
    v("min_jitter_m", min_jitter_m, "smallest resampling jitter, m of depth");
    v("pixel_sigma_px", pixel_sigma_px, "1-sigma camera error across the ray, px");
    v("dense_gap_px", dense_gap_px, "mean particle gap in a frame above which the update uses a dense proposal, px");
    v("dense_step_px", dense_step_px, "spacing of the dense proposal's depths in the frame, px");
    v("dense_max_depths", dense_max_depths, "most depths a dense proposal evaluates");
  }
  void Check() const;  // throws InvalidOption naming the field and its bounds
};

// The filter's estimate for every reference pixel (row-major, width x height). Invalid pixels: NaN.
struct DepthMap {
  int width = 0, height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Rigid3d cam_from_world;
  std::int64_t frame_id = 0;
  std::vector<float> depth;       // mode of the posterior (camera z, m)
  std::vector<float> depth_mean;  // posterior mean
  std::vector<float> depth_std;   // posterior standard deviation
  std::vector<float> depth_lo;    // 5 % quantile
  std::vector<float> depth_hi;    // 95 % quantile
  std::vector<float> le90;        // 90 % linear (vertical) error of the mode, m
  std::vector<float> ce90;        // 90 % circular (horizontal) error of the mode, m
  std::vector<std::uint8_t> evidence;  // frames that carried photometric evidence for the pixel (saturates at 255)

  // World covariance (3 x 3) of the mode of pixel (u, v): along the ray from the particles, across it
  // from `pixel_sigma_px`.
  Eigen::Matrix3d WorldCovariance(int u, int v, double pixel_sigma_px) const;
};

struct FrameUpdateStats {
  std::int64_t frame_id = 0;
  double informed_fraction = 0;   // share of pixels the frame carried evidence for
  double resampled_fraction = 0;  // share of pixels resampled
  double dense_fraction = 0;      // share of pixels drawn afresh from a dense posterior (proposal)
  double seconds = 0;
};

class DepthFilter {
 public:
  // `ground_z`: the terrain prior's plane (world z). `seed` makes the run reproducible: results do not
  // depend on the thread count.
  DepthFilter(const DepthFilterOptions& options, MatchView reference, double ground_z, std::uint64_t seed);

  // One more frame of the collection: every pixel's particles are reweighted and resampled where needed.
  FrameUpdateStats Update(const MatchView& frame);
  DepthMap Estimate() const;

  // Memory held by the filter's per-pixel state (bytes).
  std::size_t StateBytes() const;

 private:
  void Resample(const std::vector<std::uint8_t>& needs, std::uint64_t step_seed);

  DepthFilterOptions o_;
  MatchView ref_;
  double ground_z_;
  std::uint64_t seed_;
  int frames_ = 0;
  int n_ = 0;        // particles per pixel
  int taps_ = 0;     // patch samples
  int margin_ = 0;   // pixels at the border without a full patch
  Eigen::Vector3d centre_;                 // reference camera centre (world)
  Eigen::Vector3d up_cam_;                 // world up in the reference camera frame
  std::vector<float> patch_;               // per pixel: taps_ weighted zero-mean unit-norm reference samples
  std::vector<float> support_;             // per pixel: taps_ adaptive support weights (sum taps_)
  std::vector<std::uint8_t> textured_;     // per pixel: reference patch has texture
  std::vector<float> rise_;                // per pixel: world height gained per metre of depth (< 0)
  std::vector<float> z_lo_, z_hi_;         // per pixel: prior depth bounds
  std::vector<float> depth_, logw_;        // per pixel x particle
  std::vector<float> depth_next_, logw_next_;
  std::vector<float> weight_;              // per pixel x particle: exp(logw), kept in step with logw_
  std::vector<float> weight_sum_;          // per pixel: sum of weight_
  std::vector<float> spread_;              // per pixel: weighted depth std (refreshed each update)
  std::vector<std::uint8_t> evidence_;
  std::vector<float> dense_span_;          // per pixel: parallax span (px) of its last dense proposal
  std::vector<float> draw_height_;         // per pixel: 2 particles drawn by weight at the last update, x rise (m)
  WarpedFrame warped_;                     // the frame being taken in, on the reference's grid
};

}  // namespace wami

// Sub-pixel refinement of tie-point observations by patch alignment on the full-resolution frames.
//
// SIFT finds its keypoints on the perspective-corrected ground views (coarser than the frame where a
// view is capped, and with a blob detector's view-dependent biases), so the observations of one tie point
// are not quite the same ground point in every frame, and the bundle adjustment fits those differences
// into the cameras (the focal length most). Here each tie point keeps one reference observation, and in
// every other frame that sees it the reference frame's patch around it is found again: the patch is
// mapped into that frame through the plane of the point (horizontal, at its height) with the current
// cameras (an affine map over the patch), the best integer offset about the predicted position is taken
// by normalised cross-correlation, and Gauss-Newton (translation, gain, offset) brings it to a fraction
// of a pixel. The idea is COLMAP's feature-metric refinement (Lindenberger et al., ICCV 2021), here on
// intensities, which a persistent stare's frames share.
//
// Pixels: the OpenCV convention (camera.h); images CV_8U grey.
#pragma once

#include <Eigen/Core>
#include <array>
#include <opencv2/core.hpp>
#include <vector>

#include "wami/calibrate/bundle.h"

namespace wami {

struct PatchRefineOptions {
  int half_size = 7;             // patch half side, reference pixels (15 x 15)
  int search_px = 3;             // integer offsets tried about the predicted position, each way
  double max_shift_px = 4;       // an aligned position this far from the keypoint is another feature: not taken
  double min_ncc = 0.8;          // normalised cross-correlation after alignment below this: not taken
  double min_eigen_ratio = 0.1;  // the reference patch's gradient structure (small over large eigenvalue) below
                                 // this: an edge or a flat patch, which pins a position in one direction at most
  double outlier_px = 4;         // observations the adjustment leaves this far off are left as they are
  int max_iterations = 20;       // Gauss-Newton steps per alignment
  void Check() const;            // throws InvalidOption naming the field
};

// One alignment: the pixel of `target` whose neighbourhood matches the patch of `reference` about
// `reference_pixel`, where the target is close to `predicted` + `target_from_reference` * (x -
// reference_pixel) for reference pixels x nearby.
struct PatchAlignment {
  bool ok = false;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
  double ncc = 0;
};
PatchAlignment AlignPatch(const cv::Mat& reference, const Eigen::Vector2d& reference_pixel, const cv::Mat& target,
                          const Eigen::Vector2d& predicted, const Eigen::Matrix2d& target_from_reference,
                          const PatchRefineOptions& options);

// Whether the patch of `image` about `pixel` has texture in two directions (min_eigen_ratio) and
// contrast, and lies inside the image.
bool PatchIsTextured(const cv::Mat& image, const Eigen::Vector2d& pixel, const PatchRefineOptions& options);

// What an observation is after the refinement, for its weight in the adjustment:
// - kPlainObservation: a keypoint as SIFT found it (no textured reference, or its alignment failed);
// - kReferenceObservation: its tie point's reference (the others are aligned on it, so the point is by
//   definition what that pixel sees);
// - kAlignedObservation + b: aligned, its normalised cross-correlation in band b of kAlignedBands equal
//   bands of [min_ncc, 1] (a better match is a more precise one).
constexpr int kPlainObservation = 0, kReferenceObservation = 1, kAlignedObservation = 2, kAlignedBands = 4;
constexpr int kObservationClasses = kAlignedObservation + kAlignedBands;
int AlignedObservationClass(double ncc, const PatchRefineOptions& options);

struct PatchRefineSummary {
  int points = 0;                // tie points with a textured reference observation
  int observations = 0;          // their other observations tried
  int refined = 0;               // of those, aligned and taken
  double median_shift_px = 0;    // keypoint -> aligned position, over those taken
  double seconds = 0;
  std::vector<int> reference;    // per tie point: its reference observation (index into observations), -1 none
  std::vector<int> observation_class;  // per observation (k...Observation)
};

// Refines the observations of `problem` (its frames' images in `images`, one per frame) in place; the
// cameras and points are left as they are, for the adjustment that follows. The reference of a tie
// point is its observation from the farthest camera (so the others see its patch at least as finely),
// among those with a textured patch.
PatchRefineSummary RefineObservations(const PatchRefineOptions& options, const std::vector<cv::Mat>& images,
                                      BundleProblem* problem);

// Variance components: the weight of each class of observations (`classes`, per observation) from the
// reprojection residuals of an adjustment (pixels): the plain keypoints' RMS over the class's own, so a
// plain keypoint keeps weight 1 and a class that fits twice as closely counts twice as much. Residuals
// beyond `outlier_px` are left out; a class with fewer than 20 residuals left keeps weight 1. With
// `normalise`, all are then divided by their RMS over the observations counted: the images as a whole
// keep their weight against the navigation priors, and only their precision relative to each other is
// estimated (the residuals cannot tell image noise from model error, which the priors then absorb).
std::array<double, kObservationClasses> ClassWeights(const std::vector<double>& residuals_px, const std::vector<int>& classes,
                                                     double outlier_px, bool normalise);

// The map, about `reference_pixel`, from the reference camera's pixels to the target camera's through
// the horizontal plane z = plane_z (world frame): the predicted target pixel and the 2 x 2 Jacobian.
// False where a ray misses the plane or the point is behind the target camera.
bool PlaneInducedMap(const Camera& camera, const Rigid3d& reference_from_world, const Rigid3d& target_from_world,
                     double plane_z, const Eigen::Vector2d& reference_pixel, Eigen::Vector2d* predicted,
                     Eigen::Matrix2d* target_from_reference);

}  // namespace wami

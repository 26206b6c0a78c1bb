#include "wami/calibrate/patch_refine.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/random.h"

namespace wami {
namespace {

// Smooth random texture: white noise blurred to features a few pixels across, stretched to 20-235.
cv::Mat Texture(int size, double blur_px, std::uint64_t seed) {
  Rng rng(seed);
  cv::Mat noise(size, size, CV_32F);
  for (int r = 0; r < size; ++r)
    for (int c = 0; c < size; ++c) noise.at<float>(r, c) = float(rng.Normal());
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), blur_px);
  cv::normalize(noise, noise, 20, 235, cv::NORM_MINMAX);
  cv::Mat out;
  noise.convertTo(out, CV_8U);
  return out;
}

// `image` resampled so that target(A (x - x0) + y0) = gain * image(x) + offset.
cv::Mat WarpAffine(const cv::Mat& image, const Eigen::Matrix2d& a, const Eigen::Vector2d& x0, const Eigen::Vector2d& y0,
                   double gain, double offset) {
  const Eigen::Matrix2d inv = a.inverse();
  cv::Mat map_x(image.size(), CV_32F), map_y(image.size(), CV_32F);
  for (int r = 0; r < image.rows; ++r)
    for (int c = 0; c < image.cols; ++c) {
      const Eigen::Vector2d x = x0 + inv * (Eigen::Vector2d(c, r) - y0);
      map_x.at<float>(r, c) = float(x.x()), map_y.at<float>(r, c) = float(x.y());
    }
  cv::Mat warped, out;
  cv::remap(image, warped, map_x, map_y, cv::INTER_CUBIC, cv::BORDER_REFLECT);
  warped.convertTo(out, CV_8U, gain, offset);
  return out;
}

TEST(AlignPatch, FindsAKnownAffinePositionToAFewHundredthsOfAPixel) {
  const cv::Mat reference = Texture(200, 1.5, 1);
  PatchRefineOptions options;
  // Turned 35 deg, foreshortened to 0.8 in one direction, brighter and lower in contrast (another view).
  const Eigen::Matrix2d a = Eigen::Rotation2Dd(0.61).toRotationMatrix() * Eigen::Vector2d(1.1, 0.8).asDiagonal();
  double worst = 0;
  for (const auto& [x0, y0] : {std::pair{Eigen::Vector2d(100.3, 97.6), Eigen::Vector2d(103.37, 95.81)},
                               std::pair{Eigen::Vector2d(80.0, 120.5), Eigen::Vector2d(77.72, 118.04)},
                               std::pair{Eigen::Vector2d(120.8, 82.1), Eigen::Vector2d(121.15, 84.93)}}) {
    const cv::Mat target = WarpAffine(reference, a, x0, y0, 0.7, 30);
    // Started 1.6 px from the answer, with the Jacobian 3 % off.
    const PatchAlignment got = AlignPatch(reference, x0, target, y0 + Eigen::Vector2d(1.2, -1.1), 1.03 * a, options);
    ASSERT_TRUE(got.ok);
    EXPECT_GT(got.ncc, 0.97);
    worst = std::max(worst, (got.pixel - y0).norm());
  }
  EXPECT_LT(worst, 0.05);
}

TEST(AlignPatch, RejectsADifferentScene) {
  const cv::Mat reference = Texture(200, 1.5, 1), other = Texture(200, 1.5, 2);
  const PatchAlignment got =
      AlignPatch(reference, Eigen::Vector2d(100, 100), other, Eigen::Vector2d(100, 100), Eigen::Matrix2d::Identity(), PatchRefineOptions{});
  EXPECT_FALSE(got.ok);
}

TEST(PatchIsTextured, NeedsTextureInTwoDirections) {
  PatchRefineOptions options;
  const cv::Mat flat(64, 64, CV_8U, cv::Scalar(120));
  cv::Mat edge(64, 64, CV_8U, cv::Scalar(60));
  edge.colRange(32, 64).setTo(200);
  cv::GaussianBlur(edge, edge, cv::Size(0, 0), 1.0);
  const cv::Mat texture = Texture(64, 1.5, 3);
  const Eigen::Vector2d centre(31.5, 30.2);
  EXPECT_FALSE(PatchIsTextured(flat, centre, options));
  EXPECT_FALSE(PatchIsTextured(edge, centre, options));
  EXPECT_TRUE(PatchIsTextured(texture, centre, options));
  EXPECT_FALSE(PatchIsTextured(texture, Eigen::Vector2d(3, 30), options));  // the patch leaves the image
  EXPECT_THROW(PatchRefineOptions{.half_size = 1}.Check(), InvalidOption);
  EXPECT_THROW(PatchRefineOptions{.min_ncc = 1.5}.Check(), InvalidOption);
}

// Four oblique cameras 90 deg apart round a textured ground plane (z = 0, 0.5 m texels), 640 x 480 at
// ~0.6 m; tie points with keypoints 0.8 px (per axis) off the true projections. After the refinement every
// observation but each point's reference must be the true correspondence of that reference pixel.
TEST(RefineObservations, AlignsEveryObservationOnItsReferencePixel) {
  const double texel = 0.5;
  const cv::Mat ground = Texture(1024, 1.5, 7);  // x, y in [-256, 256) m; row 0 at the north
  BundleProblem bp;
  bp.intrinsics = Camera::Pinhole(640, 480, 1000, 319.5, 239.5);
  std::vector<cv::Mat> images;
  for (int k = 0; k < 4; ++k) {
    const double azimuth = 0.3 + k * M_PI / 2;
    const Eigen::Vector3d centre(300 * std::cos(azimuth), 300 * std::sin(azimuth), 500 + 20 * k);
    const Eigen::Vector3d z = (Eigen::Vector3d(5, -3, 0) - centre).normalized();
    const Eigen::Vector3d y = -(Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitZ().dot(z) * z).normalized();
    Eigen::Matrix3d world_from_camera;
    world_from_camera << y.cross(z), y, z;
    BundleFrame f;
    f.world_from_body_ins = world_from_camera;
    f.centre = f.gps_centre = centre;
    bp.frames.push_back(f);
    cv::Mat map_x(480, 640, CV_32F), map_y(480, 640, CV_32F);
    for (int r = 0; r < 480; ++r)
      for (int c = 0; c < 640; ++c) {
        const Eigen::Vector3d d = world_from_camera * bp.intrinsics.Unproject(Eigen::Vector2d(c, r));
        const Eigen::Vector3d x = centre - centre.z() / d.z() * d;
        map_x.at<float>(r, c) = float((x.x() + 256) / texel - 0.5), map_y.at<float>(r, c) = float((256 - x.y()) / texel - 0.5);
      }
    cv::Mat image;
    cv::remap(ground, image, map_x, map_y, cv::INTER_CUBIC, cv::BORDER_REFLECT);
    images.push_back(image);
  }
  Rng rng(11);
  std::vector<Rigid3d> poses;
  for (int k = 0; k < 4; ++k) poses.push_back(bp.CamFromWorld(k));
  while (bp.points.size() < 60) {
    const Eigen::Vector3d x(rng.Uniform(-60, 60), rng.Uniform(-60, 60), 0);
    std::vector<BundleObservation> obs;
    for (int k = 0; k < 4; ++k) {
      const auto px = bp.intrinsics.Project(poses[k] * x);
      if (px && px->x() > 20 && px->y() > 20 && px->x() < 620 && px->y() < 460)
        obs.push_back({k, int(bp.points.size()), *px + Eigen::Vector2d(rng.Normal(0.8), rng.Normal(0.8))});
    }
    if (obs.size() < 3) continue;
    bp.points.push_back(x);
    bp.observations.insert(bp.observations.end(), obs.begin(), obs.end());
  }
  // Where a reference pixel's ground point falls in another frame.
  auto truth_of = [&](const BundleObservation& ref, int frame) {
    const Eigen::Matrix3d wc = poses[ref.frame].RotationMatrix().transpose();
    const Eigen::Vector3d c = -(wc * poses[ref.frame].translation);
    const Eigen::Vector3d d = wc * bp.intrinsics.Unproject(ref.pixel);
    return *bp.intrinsics.Project(poses[frame] * (c - c.z() / d.z() * d));
  };
  const BundleProblem before = bp;
  const PatchRefineSummary s = RefineObservations(PatchRefineOptions{}, images, &bp);
  EXPECT_EQ(s.points, 60);
  EXPECT_GE(s.refined, int(0.95 * s.observations));
  EXPECT_GT(s.median_shift_px, 0.5);
  double before2 = 0, after2 = 0;
  int n = 0;
  for (std::size_t p = 0; p < bp.points.size(); ++p) {
    const int ref = s.reference[p];
    ASSERT_GE(ref, 0);
    EXPECT_EQ(bp.observations[ref].pixel, before.observations[ref].pixel);  // the reference stays, and is the farthest camera's
    EXPECT_EQ(s.observation_class[ref], kReferenceObservation);
    for (std::size_t o = 0; o < bp.observations.size(); ++o) {
      if (bp.observations[o].point != int(p) || int(o) == ref) continue;
      const Eigen::Vector2d t = truth_of(bp.observations[ref], bp.observations[o].frame);
      before2 += (before.observations[o].pixel - t).squaredNorm();
      if (bp.observations[o].pixel == before.observations[o].pixel) {
        // Not taken: only where the keypoint is farther from the reference's point than max_shift_px.
        EXPECT_GT((before.observations[o].pixel - t).norm(), 0.9 * PatchRefineOptions{}.max_shift_px);
        EXPECT_EQ(s.observation_class[o], kPlainObservation);
        continue;
      }
      EXPECT_GE(s.observation_class[o], kAlignedObservation);
      after2 += (bp.observations[o].pixel - t).squaredNorm();
      ++n;
      EXPECT_GE((bp.frames[bp.observations[ref].frame].centre - bp.points[p]).norm(),
                (bp.frames[bp.observations[o].frame].centre - bp.points[p]).norm());
    }
  }
  EXPECT_EQ(n, s.refined);
  const double rms_before = std::sqrt(before2 / s.observations), rms_after = std::sqrt(after2 / n);
  EXPECT_GT(rms_before, 1.0);
  EXPECT_LT(rms_after, 0.08) << "before " << rms_before;
}

// Classes that fit more closely weigh more, relative to the plain keypoints; outliers and small classes
// do not count.
TEST(ClassWeights, PlainRmsOverEachClassRms) {
  Rng rng(4);
  const double sigma[kObservationClasses] = {1.0, 0.25, 0.8, 0.6, 0.4, 0.3};
  std::vector<double> residuals;
  std::vector<int> classes;
  for (int c = 0; c < kObservationClasses; ++c)
    for (int i = 0; i < (c == kAlignedObservation ? 15 : 4000); ++i) {
      residuals.push_back(std::hypot(rng.Normal(sigma[c]), rng.Normal(sigma[c])));
      classes.push_back(c);
    }
  for (int i = 0; i < 200; ++i) residuals.push_back(50), classes.push_back(kPlainObservation);  // outliers
  const auto w = ClassWeights(residuals, classes, 4.0, false);
  EXPECT_DOUBLE_EQ(w[kPlainObservation], 1.0);
  EXPECT_DOUBLE_EQ(w[kAlignedObservation], 1.0);  // 15 residuals: too few to say
  for (int c : {kReferenceObservation, kAlignedObservation + 1, kAlignedObservation + 2, kAlignedObservation + 3})
    EXPECT_NEAR(w[c], 1.0 / sigma[c], 0.05 / sigma[c]) << c;
  // Normalised: the same ratios, at an RMS weight of 1 over the observations counted.
  const auto n = ClassWeights(residuals, classes, 4.0, true);
  double w2 = 0, count = 0;
  for (std::size_t o = 0; o < residuals.size(); ++o)
    if (residuals[o] <= 4.0) w2 += n[classes[o]] * n[classes[o]], ++count;
  EXPECT_NEAR(w2 / count, 1.0, 1e-9);
  for (int c = 0; c < kObservationClasses; ++c) EXPECT_NEAR(n[c] / n[kPlainObservation], w[c], 1e-12) << c;
  EXPECT_EQ(AlignedObservationClass(0.80, PatchRefineOptions{}), kAlignedObservation);
  EXPECT_EQ(AlignedObservationClass(0.86, PatchRefineOptions{}), kAlignedObservation + 1);
  EXPECT_EQ(AlignedObservationClass(0.999, PatchRefineOptions{}), kAlignedObservation + 3);
}

}  // namespace
}  // namespace wami

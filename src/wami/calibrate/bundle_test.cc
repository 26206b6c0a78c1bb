#include "wami/calibrate/bundle.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <sstream>

#include "wami/calibrate/calibrate.h"
#include "wami/calibrate/import_clif.h"
#include "wami/calibrate/navigation.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/random.h"
#include "wami/core/testing.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"
#include "wami/simulate/simulate.h"

namespace wami {
namespace {

TEST(TriangulateRays, MeetsAtThePoint) {
  const Eigen::Vector3d x(3, -2, 10);
  std::vector<Eigen::Vector3d> c = {{0, 0, 0}, {5, 0, 0}, {0, 7, 1}}, d;
  for (const auto& ci : c) d.push_back(x - ci);
  const auto p = TriangulateRays(c, d);
  ASSERT_TRUE(p.has_value());
  EXPECT_NEAR((*p - x).norm(), 0, 1e-9);
  EXPECT_FALSE(TriangulateRays({{0, 0, 0}, {1, 0, 0}}, {{1, 0, 0}, {1, 0, 0}}).has_value());
}

// A frame looking down from 2.5 km at points spread over 600 m: the resection finds its pose from a
// start 8 m and 0.1 deg off, through 15 % outliers, with the priors barely holding it.
TEST(ResectFrame, RecoversThePoseThroughOutliers) {
  BundleProblem model;
  model.intrinsics = Camera::Pinhole(1000, 800, 5000, 499.5, 399.5);
  model.intrinsics.params[camera_param::kK1] = -0.2;
  // Camera z down: body = camera rotated 180 deg about x.
  model.body_from_camera_nominal = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
  model.boresight = Eigen::Vector3d(0.002, -0.001, 0.0005);
  BundleFrame truth;
  truth.world_from_body_ins = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  truth.attitude_correction = Eigen::Vector3d(0.001, -0.0015, 0.0008);
  truth.centre = Eigen::Vector3d(40, -25, 2500);
  model.frames = {truth};
  const Rigid3d true_pose = model.CamFromWorld(0);
  Rng rng(11);
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> pixels;
  while (points.size() < 400) {
    const Eigen::Vector3d x(rng.Uniform(-300, 300), rng.Uniform(-250, 250), rng.Uniform(0, 30));
    const auto px = model.intrinsics.Project(true_pose * x);
    if (!px || !model.intrinsics.InImage(*px)) continue;
    const bool outlier = points.size() % 7 == 0;
    points.push_back(x);
    pixels.push_back(*px + (outlier ? Eigen::Vector2d(rng.Uniform(-40, 40), rng.Uniform(-40, 40))
                                    : Eigen::Vector2d(rng.Normal(0.3), rng.Normal(0.3))));
  }
  BundleFrame start = truth;
  start.attitude_correction += Eigen::Vector3d(0.0015, 0.001, -0.001);
  start.centre += Eigen::Vector3d(6, -5, 3);
  start.gps_centre = start.centre;
  start.gps_sigma_m = 50;
  start.attitude_sigma_rad = 0.05;
  BundleOptions bo;
  const ResectionSummary r = ResectFrame(bo, model, start.attitude_correction, points, pixels, &start);
  EXPECT_GT(r.initial_rms_px, 10);
  EXPECT_LT(r.final_rms_px, 0.6);  // 0.3 px per axis: 0.42 px RMS, and the few outliers that fell near
  EXPECT_GE(r.kept, 330);
  EXPECT_LE(r.kept, 345);  // the 58 outliers dropped
  model.frames = {start};
  const Rigid3d got = model.CamFromWorld(0);
  // What matters: the points project where the true camera has them.
  double worst = 0;
  for (std::size_t i = 0; i < points.size(); i += 5)
    worst = std::max(worst, (*model.intrinsics.Project(got * points[i]) - *model.intrinsics.Project(true_pose * points[i])).norm());
  EXPECT_LT(worst, 0.3);
  EXPECT_LT((start.centre - truth.centre).norm(), 3.0);  // depth along a narrow view is the weak direction
}

// Seven frames 40 m apart along a line 2500 m up, looking down through a 1000 x 800 px, 5000 px camera, and the
// points that groups of four of them see (0.3 px noise, the points' starts 3 m off).
struct SevenFrames {
  BundleProblem bp;
  std::vector<BundleFrame> truth;
  std::vector<Rigid3d> true_pose;
  std::vector<Eigen::Vector3d> true_points;
};
SevenFrames MakeSevenFrames() {
  SevenFrames s;
  BundleProblem& bp = s.bp;
  std::vector<BundleFrame>& truth = s.truth;
  std::vector<Rigid3d>& true_pose = s.true_pose;
  std::vector<Eigen::Vector3d>& true_points = s.true_points;
  bp.intrinsics = Camera::Pinhole(1000, 800, 5000, 499.5, 399.5);
  bp.body_from_camera_nominal = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
  truth.resize(7);
  for (int k = 0; k < 7; ++k) {
    truth[k].world_from_body_ins = Eigen::AngleAxisd(0.01 * k, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    truth[k].attitude_correction = Eigen::Vector3d(0.001, -0.0005 * k, 0.0003);
    truth[k].centre = Eigen::Vector3d(40.0 * k - 120, 5, 2500);
  }
  bp.frames = truth;
  for (int k = 0; k < 7; ++k) true_pose.push_back(bp.CamFromWorld(k));
  Rng rng(5);
  for (int first = 0; first + 4 <= 7; ++first)
    for (int n = 0; n < 120; ++n) {
      const Eigen::Vector3d x(rng.Uniform(-250, 250), rng.Uniform(-200, 200), rng.Uniform(0, 30));
      std::vector<BundleObservation> obs;
      for (int k = first; k < first + 4; ++k) {
        const auto px = bp.intrinsics.Project(true_pose[k] * x);
        if (px && bp.intrinsics.InImage(*px))
          obs.push_back({k, int(true_points.size()), *px + Eigen::Vector2d(rng.Normal(0.3), rng.Normal(0.3))});
      }
      if (obs.size() < 2) continue;
      true_points.push_back(x);
      bp.points.push_back(x + Eigen::Vector3d(rng.Normal(3), rng.Normal(3), rng.Normal(3)));
      bp.observations.insert(bp.observations.end(), obs.begin(), obs.end());
    }
  return s;
}

// A focal length prior holds the focal length where the images alone leave it free (seven nadir frames
// along a line: focal length and the points' depth trade), and a loose prior leaves it to the images.
TEST(AdjustBundle, AFocalPriorHoldsTheFocalLength) {
  auto adjust = [](double prior_px, double sigma_px) {
    SevenFrames seven = MakeSevenFrames();
    for (BundleFrame& f : seven.bp.frames) f.gps_sigma_m = 0.05, f.attitude_sigma_rad = 1e-4;
    BundleOptions bo;
    bo.refine_principal_point = bo.refine_distortion = bo.refine_boresight = false;
    bo.uncertainty = false;
    bo.focal_prior_px = prior_px;
    bo.focal_prior_sigma_px = sigma_px;
    AdjustBundle(bo, &seven.bp);
    return seven.bp.intrinsics.fx();
  };
  const double free = adjust(0, 0);
  EXPECT_GT(std::abs(free - 5000), 100);  // the images alone do not hold it
  EXPECT_NEAR(adjust(5050, 1e9), free, 0.01 * free);
  EXPECT_NEAR(adjust(5050, 0.5), 5050, 2);
  EXPECT_NEAR(adjust(4990, 0.5), 4990, 2);
  testing::ExpectCheckRejects<BundleOptions>("focal_prior", [](BundleOptions& o) { o.focal_prior_sigma_px = -1; });
  testing::ExpectCheckRejects<BundleOptions>("focal_prior", [](BundleOptions& o) { o.focal_prior_sigma_px = 2; });
}

// A stretch of frames between solved ones (the tracking between keyframes): seven frames (MakeSevenFrames),
// the two at either end held at their true poses, the three in the middle
// starting 8 m and 0.1 deg off under loose priors; each point is tracked over four consecutive frames
// only. The local adjustment must leave the held frames and the intrinsics alone and bring the middle
// frames back to where the images put them.
TEST(AdjustBundle, FixedFramesAnchorTheFreeOnes) {
  SevenFrames seven = MakeSevenFrames();
  BundleProblem& bp = seven.bp;
  const std::vector<BundleFrame>& truth = seven.truth;
  const std::vector<Rigid3d>& true_pose = seven.true_pose;
  const std::vector<Eigen::Vector3d>& true_points = seven.true_points;
  for (int k = 0; k < 7; ++k) {
    BundleFrame& f = bp.frames[k];
    f.fixed = k < 2 || k > 4;
    if (f.fixed) continue;
    f.attitude_correction += Eigen::Vector3d(0.0015, 0.001, -0.001);
    f.centre += Eigen::Vector3d(6, -5, 3);
    f.gps_centre = f.centre;
    f.attitude_prior = f.attitude_correction;
    f.gps_sigma_m = 50;
    f.attitude_sigma_rad = 0.05;
  }
  BundleOptions bo;
  bo.refine_focal = bo.refine_principal_point = bo.refine_distortion = bo.refine_boresight = false;
  const Camera intrinsics = bp.intrinsics;
  const BundleSummary s = AdjustBundle(bo, &bp);
  EXPECT_GT(s.initial_rms_px, 5);
  EXPECT_LT(s.final_rms_px, 0.6);
  EXPECT_EQ(bp.intrinsics.params, intrinsics.params);
  EXPECT_EQ(bp.boresight, Eigen::Vector3d::Zero());
  for (int k = 0; k < 7; ++k) {
    if (bp.frames[k].fixed) {
      EXPECT_EQ(bp.frames[k].centre, truth[k].centre) << k;
      EXPECT_EQ(bp.frames[k].attitude_correction, truth[k].attitude_correction) << k;
      continue;
    }
    const Rigid3d got = bp.CamFromWorld(k);
    double worst = 0;
    for (std::size_t i = 0; i < true_points.size(); i += 3) {
      const auto a = bp.intrinsics.Project(got * true_points[i]), b = bp.intrinsics.Project(true_pose[k] * true_points[i]);
      if (a && b && bp.intrinsics.InImage(*b)) worst = std::max(worst, (*a - *b).norm());
    }
    EXPECT_LT(worst, 0.5) << "frame " << k;
  }
}

// Observation weights: half of the observations (every other point's) are 2 px noisier. Weighted by 1 /
// their noise, the adjustment (three frames free between four held, as above) and a resection must
// register the frames closer to the truth than unweighted.
TEST(AdjustBundle, WeightsFollowTheObservationsNoise) {
  SevenFrames seven = MakeSevenFrames();
  Rng rng(9);
  for (BundleObservation& o : seven.bp.observations)
    if (o.point % 2) o.pixel += Eigen::Vector2d(rng.Normal(2.0), rng.Normal(2.0));
  for (int k = 2; k <= 4; ++k) {
    BundleFrame& f = seven.bp.frames[k];
    f.centre += Eigen::Vector3d(6, -5, 3);
    f.gps_centre = f.centre;
    f.gps_sigma_m = 50;
    f.attitude_sigma_rad = 0.05;
  }
  for (int k : {0, 1, 5, 6}) seven.bp.frames[k].fixed = true;
  BundleOptions bo;
  bo.refine_focal = bo.refine_principal_point = bo.refine_distortion = bo.refine_boresight = false;
  bo.uncertainty = false;
  // RMS image distance between the true points through a frame's estimated and true cameras.
  auto registration_px = [&](const Rigid3d& got, int k) {
    double sum2 = 0;
    int n = 0;
    for (const Eigen::Vector3d& x : seven.true_points) {
      const auto a = seven.bp.intrinsics.Project(got * x), b = seven.bp.intrinsics.Project(seven.true_pose[k] * x);
      if (a && b && seven.bp.intrinsics.InImage(*b)) sum2 += (*a - *b).squaredNorm(), ++n;
    }
    return std::sqrt(sum2 / n);
  };
  auto adjusted = [&](bool weighted) {
    BundleProblem bp = seven.bp;
    if (weighted)
      for (BundleObservation& o : bp.observations) o.weight = o.point % 2 ? 0.3 / 2.0 : 1.0;
    AdjustBundle(bo, &bp);
    double sum2 = 0;
    for (int k = 2; k <= 4; ++k) sum2 += std::pow(registration_px(bp.CamFromWorld(k), k), 2);
    return std::sqrt(sum2 / 3);
  };
  const double plain = adjusted(false), weighted = adjusted(true);
  std::printf("  free frames registered to %.3f px unweighted, %.3f px weighted\n", plain, weighted);
  EXPECT_LT(weighted, 0.8 * plain);
  // The resection of frame 3 against the true points.
  auto resected = [&](bool weighted) {
    std::vector<Eigen::Vector3d> points;
    std::vector<Eigen::Vector2d> pixels;
    std::vector<double> w;
    for (const BundleObservation& o : seven.bp.observations)
      if (o.frame == 3) points.push_back(seven.true_points[o.point]), pixels.push_back(o.pixel), w.push_back(o.point % 2 ? 0.15 : 1.0);
    BundleFrame f = seven.bp.frames[3];
    ResectFrame(bo, seven.bp, f.attitude_correction, points, pixels, &f, weighted ? &w : nullptr);
    BundleProblem one = seven.bp;
    one.frames[3] = f;
    return registration_px(one.CamFromWorld(3), 3);
  };
  const double plain_frame = resected(false), weighted_frame = resected(true);
  std::printf("  resected frame registered to %.3f px unweighted, %.3f px weighted\n", plain_frame, weighted_frame);
  EXPECT_LT(weighted_frame, 0.8 * plain_frame);
}

// The distortion priors pull towards the nominal k1, k2 (a lab calibration), not towards 0: on this
// narrow field (k2 = 1 moves the corner by 0.17 px) the images barely see k2, so the prior decides it.
TEST(AdjustBundle, DistortionPriorsPullTowardsTheNominal) {
  for (const double nominal_k2 : {0.0, 2.0}) {
    SevenFrames s = MakeSevenFrames();
    for (BundleFrame& f : s.bp.frames) f.fixed = true;
    s.bp.intrinsics.params[camera_param::kK2] = nominal_k2;
    s.bp.distortion_prior_mean = {0.0, nominal_k2};
    BundleOptions bo;
    bo.refine_focal = bo.refine_boresight = false;
    bo.k2_sigma = 0.5;
    bo.uncertainty = false;
    const BundleSummary summary = AdjustBundle(bo, &s.bp);
    EXPECT_EQ(summary.k2_sigma, 0.5);
    EXPECT_NEAR(s.bp.intrinsics.params[camera_param::kK2], nominal_k2, 0.5) << nominal_k2;
    EXPECT_NEAR(s.bp.intrinsics.params[camera_param::kK1], 0.0, 0.05) << nominal_k2;
    EXPECT_LT(summary.final_rms_px, 0.5);
  }
}

// Six points seen by frames 0-2 of `bp` as they stand, frame 1's observations with pixel noise of
// `noise_px` (the drift-model tests: frame 1 is the weakly seen frame between two fixed ones).
void AddWeakFramePoints(BundleProblem* bp, std::uint64_t seed, double noise_px) {
  Rng rng(seed);
  for (int n = 0; n < 6; ++n) {
    const Eigen::Vector3d x(rng.Uniform(-150, 150), rng.Uniform(-120, 120), rng.Uniform(0, 30));
    const int p = int(bp->points.size());
    bp->points.push_back(x);
    for (int k = 0; k < 3; ++k) {
      const auto px = bp->intrinsics.Project(bp->CamFromWorld(k) * x);
      if (px)
        bp->observations.push_back(
            {k, p, *px + (k == 1 ? Eigen::Vector2d(rng.Normal(noise_px), rng.Normal(noise_px)) : Eigen::Vector2d::Zero())});
    }
  }
}

// The INS drift model: a frame that sees only a few noisy points leans on its neighbours' attitude
// corrections through the links (the INS is accurate from frame to frame), and without them follows its
// noisy points and its wrong INS record.
TEST(AdjustBundle, AttitudeLinksHoldAWeaklySeenFrameToItsNeighbours) {
  auto solve = [](bool linked) {
    BundleProblem bp;
    bp.intrinsics = Camera::Pinhole(1000, 800, 5000, 499.5, 399.5);
    bp.body_from_camera_nominal = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
    const Eigen::Vector3d delta(0.001, -0.0007, 0.0004);  // the same INS error on every frame
    for (int k = 0; k < 3; ++k) {
      BundleFrame f;
      f.world_from_body_ins = Eigen::AngleAxisd(0.01 * k, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      f.attitude_correction = delta;
      f.centre = f.gps_centre = Eigen::Vector3d(40.0 * k - 40, 5, 2500);
      f.gps_sigma_m = 0.01;
      f.fixed = k != 1;
      bp.frames.push_back(f);
    }
    AddWeakFramePoints(&bp, 11, 6);  // frame 1's only points, each seen by it alone among the free frames
    BundleFrame& f = bp.frames[1];
    f.attitude_correction = f.attitude_prior = delta + Eigen::Vector3d(0.002, -0.002, 0.001);  // a wrong INS record
    f.attitude_sigma_rad = 0.01;
    if (linked) bp.attitude_links = {{0, 1, 2e-5}, {1, 2, 2e-5}};
    BundleOptions bo;
    bo.refine_focal = bo.refine_principal_point = bo.refine_distortion = bo.refine_boresight = false;
    AdjustBundle(bo, &bp);
    return (bp.frames[1].attitude_correction - delta).norm();
  };
  const double free = solve(false), linked = solve(true);
  EXPECT_GT(free, 2e-4);
  EXPECT_LT(linked, 5e-5);
}

// The GPS drift model: a frame with a wrong GPS record (a jump of its noise) and a few noisy points is
// held where its neighbours' centres and the GPS's own displacement between the records put it; without
// the links it stays near its wrong record.
TEST(AdjustBundle, CentreLinksHoldAWeaklySeenFrameToItsNeighbours) {
  auto solve = [](bool linked) {
    BundleProblem bp;
    bp.intrinsics = Camera::Pinhole(1000, 800, 5000, 499.5, 399.5);
    bp.body_from_camera_nominal = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
    std::vector<Eigen::Vector3d> truth;
    for (int k = 0; k < 3; ++k) {
      BundleFrame f;
      f.world_from_body_ins = Eigen::AngleAxisd(0.01 * k, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      f.centre = f.gps_centre = Eigen::Vector3d(40.0 * k - 40, 5, 2500);
      truth.push_back(f.centre);
      f.fixed = k != 1;
      bp.frames.push_back(f);
    }
    AddWeakFramePoints(&bp, 12, 3);
    BundleFrame& f = bp.frames[1];
    f.gps_centre = truth[1] + Eigen::Vector3d(4, -3, 5);  // the wrong record
    f.centre = f.gps_centre;
    f.gps_sigma_m = 10;
    if (linked) bp.centre_links = {{0, 1, truth[1] - truth[0], 0.05}, {1, 2, truth[2] - truth[1], 0.05}};
    BundleOptions bo;
    bo.refine_focal = bo.refine_principal_point = bo.refine_distortion = bo.refine_boresight = false;
    AdjustBundle(bo, &bp);
    return (bp.frames[1].centre - truth[1]).norm();
  };
  const double free = solve(false), linked = solve(true);
  EXPECT_GT(free, 1.0);
  EXPECT_LT(linked, 0.1);
}

// The reported 1-sigma of the focal length and the boresight must describe the actual scatter of the
// estimates: over repeated noisy observations of one small orbit, the RMS error against the truth and
// the mean reported sigma agree within a factor of two (a covariance left unscaled by the observed noise,
// or taken from the wrong block, fails this).
TEST(AdjustBundle, UncertaintyDescribesTheScatterOfTheEstimates) {
  const Camera truth_camera = Camera::Pinhole(1000, 800, 5000, 499.5, 399.5);
  const Eigen::Vector3d true_boresight(0.002, -0.001, 0.0015);
  double err2_f = 0, sum_sigma_f = 0, err2_b = 0, sum_sigma_b = 0;
  const int runs = 32;
  for (int run = 0; run < runs; ++run) {
    Rng rng(100 + run);
    BundleProblem bp;
    bp.intrinsics = truth_camera;
    for (int k = 0; k < 8; ++k) {
      const double a = 2 * M_PI * k / 8;
      const Eigen::Vector3d c(1500 * std::cos(a), 1500 * std::sin(a), 2100);
      const Eigen::Vector3d z = -c.normalized();
      const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
      Eigen::Matrix3d world_from_cam;
      world_from_cam << x, z.cross(x), z;
      BundleFrame f;
      // The INS records the airframe with a small error; the camera sits behind the true boresight.
      const Eigen::Vector3d ins_error(rng.Normal(0.0005), rng.Normal(0.0005), rng.Normal(0.0005));
      f.world_from_body_ins = world_from_cam * Eigen::AngleAxisd(true_boresight.norm(), true_boresight.normalized()).toRotationMatrix().transpose() *
                              Eigen::AngleAxisd(ins_error.norm(), ins_error.normalized()).toRotationMatrix().transpose();
      f.attitude_correction = ins_error;
      f.centre = c;
      bp.frames.push_back(f);
    }
    bp.boresight = true_boresight;
    std::vector<Rigid3d> poses;
    for (int k = 0; k < 8; ++k) poses.push_back(bp.CamFromWorld(k));
    for (int n = 0; n < 400; ++n) {
      const Eigen::Vector3d x(rng.Uniform(-220, 220), rng.Uniform(-220, 220), rng.Uniform(0, 40));
      const int p = int(bp.points.size());
      int seen = 0;
      for (int k = 0; k < 8; ++k) {
        const auto px = bp.intrinsics.Project(poses[k] * x);
        if (!px || !bp.intrinsics.InImage(*px)) continue;
        bp.observations.push_back({k, p, *px + Eigen::Vector2d(rng.Normal(0.5), rng.Normal(0.5))});
        ++seen;
      }
      bp.points.push_back(x + Eigen::Vector3d(rng.Normal(2), rng.Normal(2), rng.Normal(2)));
      if (seen == 0) bp.points.pop_back();
    }
    // Start from the metadata: GPS within 1 m, INS as recorded (its error unknown), a nominal mount and focal.
    for (BundleFrame& f : bp.frames) {
      f.gps_centre = f.centre + Eigen::Vector3d(rng.Normal(1), rng.Normal(1), rng.Normal(1));
      f.centre = f.gps_centre;
      f.gps_sigma_m = 1;
      f.attitude_correction.setZero();
      f.attitude_sigma_rad = 0.0005;
    }
    bp.boresight.setZero();
    bp.intrinsics.params[camera_param::kFx] = bp.intrinsics.params[camera_param::kFy] = 5000 * 1.005;
    BundleOptions bo;
    bo.refine_distortion = false;
    const BundleSummary s = AdjustBundle(bo, &bp);
    ASSERT_TRUE(s.uncertainty.computed) << run;
    ASSERT_TRUE(std::isfinite(s.uncertainty.focal_px) && std::isfinite(s.uncertainty.boresight_rad.x())) << run;
    err2_f += std::pow(bp.intrinsics.fx() - 5000, 2), sum_sigma_f += s.uncertainty.focal_px;
    const Eigen::Vector3d eb = bp.boresight - true_boresight;
    err2_b += eb.squaredNorm() / 3, sum_sigma_b += s.uncertainty.boresight_rad.norm() / std::sqrt(3.0);
  }
  const double rms_f = std::sqrt(err2_f / runs), sigma_f = sum_sigma_f / runs;
  const double rms_b = std::sqrt(err2_b / runs), sigma_b = sum_sigma_b / runs;
  EXPECT_GT(sigma_f, 0.5 * rms_f) << "focal: RMS error " << rms_f << " px, mean sigma " << sigma_f;
  EXPECT_LT(sigma_f, 2.0 * rms_f) << "focal: RMS error " << rms_f << " px, mean sigma " << sigma_f;
  EXPECT_GT(sigma_b, 0.5 * rms_b) << "boresight: RMS error " << rms_b << " rad, mean sigma " << sigma_b;
  EXPECT_LT(sigma_b, 2.0 * rms_b) << "boresight: RMS error " << rms_b << " rad, mean sigma " << sigma_b;
  std::printf("focal RMS error %.2f px, mean sigma %.2f px; boresight RMS error %.2e rad, mean sigma %.2e rad\n", rms_f, sigma_f, rms_b,
              sigma_b);
}

TEST(EffectiveK2Sigma, TightensWhereK2MovesTheCornerByManyPixels) {
  BundleOptions o;
  // CLIF-like: 28 deg across, the corner at r = 0.3015, where k2 = 1 moves it by 8000 r^5 = 19.9 px.
  const Camera wide = Camera::Pinhole(4016, 2672, 8000, 2007.5, 1335.5);
  const double r = std::hypot(2008.0, 1336.0) / 8000;
  EXPECT_NEAR(EffectiveK2Sigma(o, wide), 1.0 / (8000 * std::pow(r, 5)), 1e-9);
  EXPECT_NEAR(EffectiveK2Sigma(o, wide), 0.050, 0.001);
  o.k2_corner_sigma_px = 4;
  EXPECT_NEAR(EffectiveK2Sigma(o, wide), 0.201, 0.002);
  // The demo's 9 deg field: k2 = 1 moves the corner by 0.06 px, and k2_sigma is the tighter bound.
  EXPECT_EQ(EffectiveK2Sigma(BundleOptions(), Camera::Pinhole(1024, 768, 6500, 511.5, 383.5)), 1.0);
  // An off-centre principal point: the farthest corner counts.
  const Camera off = Camera::Pinhole(4016, 2672, 8000, 1000, 1335.5);
  EXPECT_NEAR(EffectiveK2Sigma(BundleOptions(), off), 1.0 / (8000 * std::pow(std::hypot(3015.5, 1336.0) / 8000, 5)), 1e-9);
  o.k2_corner_sigma_px = 0;
  EXPECT_THROW(o.Check(), InvalidOption);
}

TEST(DriftLinkSigma, WhiteNoiseOnBothEndsAndAWalkBetween) {
  EXPECT_NEAR(DriftLinkSigma(0.01, 0.0, 100), 0.01 * std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(DriftLinkSigma(0.0, 0.005, 16), 0.02, 1e-12);
  EXPECT_NEAR(DriftLinkSigma(0.0, 0.005, -16), 0.02, 1e-12);
}

// Registration error of estimated cameras: truth ground points (where the true camera's rays through a
// grid of pixels meet the plane z = 200) projected by the estimated and the true cameras, after the best
// similarity between estimated and true camera centres and aim points (the absolute datum is the GPS's to
// fix, and later the georegistration's), in pixels: median and worst, over every frame or those listed.
std::pair<double, double> RegistrationPx(const nlohmann::json& truth, const std::vector<Rigid3d>& poses, const Camera& cam,
                                         const std::vector<int>& only = {}, const std::vector<int>& without = {}) {
  const int frames = int(poses.size());
  std::vector<Rigid3d> truth_poses;
  Eigen::Matrix3Xd est_c(3, 2 * frames), true_c(3, 2 * frames);
  auto skipped = [&](int k) { return std::find(without.begin(), without.end(), k) != without.end(); };
  auto centre = [](const Rigid3d& t) { return Eigen::Vector3d(-(t.RotationMatrix().transpose() * t.translation)); };
  auto axis = [](const Rigid3d& t) { return Eigen::Vector3d(t.RotationMatrix().row(2).transpose()); };
  for (int k = 0; k < frames; ++k) {
    truth_poses.push_back(PoseFromJson(truth["frames"][k]["cam_from_world"]));
    est_c.col(k) = centre(poses[k]);
    true_c.col(k) = centre(truth_poses[k]);
    // With the aim points (the optical axis at the true range to the plane) beside the centres, so that a
    // short arc of an orbit fixes the alignment's rotation too.
    const double range = (200.0 - true_c(2, k)) / axis(truth_poses[k]).z();
    est_c.col(frames + k) = est_c.col(k) + range * axis(poses[k]);
    true_c.col(frames + k) = true_c.col(k) + range * axis(truth_poses[k]);
    if (skipped(k)) est_c.col(k) = true_c.col(k), est_c.col(frames + k) = true_c.col(frames + k);  // no pull on the fit
  }
  Camera true_cam = cam;
  for (int i = 0; i < 9; ++i) true_cam.params[i] = truth["camera"]["params"][i];
  const Sim3d true_from_est = Sim3d::Align(est_c, true_c, true);
  std::vector<double> errors;
  for (int k = 0; k < frames; ++k) {
    if ((!only.empty() && std::find(only.begin(), only.end(), k) == only.end()) || skipped(k)) continue;
    for (double u = 40; u < cam.width; u += 80)
      for (double v = 40; v < cam.height; v += 80) {
        const Eigen::Matrix3d twc = truth_poses[k].RotationMatrix().transpose();
        const Eigen::Vector3d tc = true_c.col(k), d = twc * true_cam.Unproject({u, v});
        const Eigen::Vector3d x_true = tc + d * ((200.0 - tc.z()) / d.z());
        const Eigen::Vector3d x_est = true_from_est.Inverse() * x_true;
        const auto px = cam.Project(poses[k] * x_est);
        errors.push_back(px ? (*px - Eigen::Vector2d(u, v)).norm() : 1e9);
      }
  }
  std::sort(errors.begin(), errors.end());
  return {errors[errors.size() / 2], errors.back()};
}

// The test preset at 640 x 480 (focal 4000 px, ~0.65 m GSD), `frames` frames spread over one orbit.
SimulateOptions SimulateOrbit(const std::filesystem::path& dir, int frames) {
  SimulateOptions o = SimulateOptions::Preset("test");
  o.sensor.width = 640;
  o.sensor.height = 480;
  o.sensor.focal_px = 4000;
  o.orbit.frames = frames;
  o.orbit.frame_rate_hz = frames / (2 * M_PI * o.orbit.radius_m / o.orbit.speed_mps);
  Simulate(o, dir, 2, false);
  return o;
}

// A full orbit of 12 simulated frames: calibration must remove the metadata's errors (0.5 % focal,
// k1, 0.29 deg boresight, INS noise and drift) down to what the imagery supports.
TEST(Calibrate, RecoversIntrinsicsBoresightAndPosesOnASimulatedOrbit) {
  testing::TempDir dir;
  SimulateOrbit(dir.path(), 12);
  const Dataset ds = ReadDataset(dir.path());
  const auto truth = nlohmann::json::parse(ReadFileText(dir / "truth/truth.json"));
  CalibrateOptions co;
  co.keyframe_interval_s = 0;
  co.ground_z = 200;
  co.features.max_features = 3000;
  co.bundle.threads = 2;
  const CalibrateResult r = Calibrate(co, ds);
  EXPECT_EQ(int(r.keyframes.size()), 12);
  EXPECT_GT(r.tracks, 500);
  EXPECT_GT(r.loop_pairs, 0);
  EXPECT_LT(r.bundle.final_rms_px, 0.8);
  // The loop closes: tie points seen at the orbit's start and again at its end fit like the rest.
  std::printf("  loop closure: %d tracks, %d observations at %.2f px RMS; track length median %.0f, max %d\n", r.loop_tracks,
              r.loop_observations, r.loop_rms_px, r.track_length_median, r.track_length_max);
  EXPECT_GT(r.loop_tracks, 10);
  EXPECT_LT(r.loop_rms_px, 1.0);
  EXPECT_GE(r.track_length_max, 3);
  EXPECT_EQ(std::accumulate(r.track_length_histogram.begin(), r.track_length_histogram.end(), 0), r.tracks);

  const double true_focal = truth["camera"]["params"][0];
  const double true_k1 = truth["camera"]["params"][4];
  std::printf("  focal %.2f (true %.2f, metadata %.2f), k1 %.3f (true %.3f), pp %.1f %.1f (true %.1f %.1f)\n",
              r.intrinsics.fx(), true_focal, ds.cameras[0].intrinsics.fx(), r.intrinsics.params[4], true_k1,
              r.intrinsics.cx(), r.intrinsics.cy(), double(truth["camera"]["params"][2]), double(truth["camera"]["params"][3]));
  // Metadata: 0.5 % off. Measured 0.26 % with k1 free, 0.07 % with k1 fixed; 0.30 % with the INS drift
  // model. Through a 9-degree field of view the focal length trades with the scene's scale (only
  // perspective, a second-order effect, tells them apart): on the demo it comes out between -0.15 % and
  // -0.74 % over scenes and options (docs/calibrate.md). Checked: well inside the metadata's error.
  EXPECT_NEAR(r.intrinsics.fx() / true_focal, 1.0, 0.0035);
  // The report says how well the adjustment determined it (a bias from view-dependent features is beyond it).
  ASSERT_TRUE(r.bundle.uncertainty.computed);
  std::printf("  focal 1-sigma %.2f px (%.3f %%), error %.1f sigma\n", r.bundle.uncertainty.focal_px,
              100 * r.bundle.uncertainty.focal_px / r.intrinsics.fx(), (r.intrinsics.fx() - true_focal) / r.bundle.uncertainty.focal_px);
  EXPECT_GT(r.bundle.uncertainty.focal_px, 0);
  EXPECT_LT(r.bundle.uncertainty.focal_px, 0.01 * r.intrinsics.fx());
  // k1 moves a corner by ~1.6 px here: not observable on this scene (the estimate is wrong in sign);
  // reported, not checked. Issue #4 stays open on it.

  const Eigen::Matrix3d true_body_from_camera = Matrix3FromJson(truth["body_from_camera"]);
  const double boresight_error =
      RadToDeg(Eigen::AngleAxisd(r.body_from_camera.transpose() * true_body_from_camera).angle());
  const double nominal_error = RadToDeg(
      Eigen::AngleAxisd(ds.cameras[0].mount.BodyFromCamera().transpose() * true_body_from_camera).angle());
  std::printf("  boresight error %.3f deg (nominal mount: %.3f deg)\n", boresight_error, nominal_error);
  EXPECT_GT(nominal_error, 0.25);
  // The part of the boresight that the fixed principal point cannot take: about the optical axis and
  // the residual after the 4 x 3 px principal point offset (0.07 deg) is absorbed by attitude.
  EXPECT_LT(boresight_error, nominal_error);

  // The metadata cameras, aligned the same way, for scale.
  const ProjectedCrs crs(ds.crs);
  std::vector<Rigid3d> meta_poses;
  for (const FrameRecord& f : ds.frames)
    meta_poses.push_back(CamFromWorldFromNavigation(*f.gps_ins, ds.cameras[0].mount.BodyFromCamera(), crs, ds.origin));
  const auto [cal_median, cal_max] = RegistrationPx(truth, r.cam_from_world, r.intrinsics);
  const auto [meta_median, meta_max] = RegistrationPx(truth, meta_poses, ds.cameras[0].intrinsics);
  std::printf("  registration error (px): calibrated median %.2f max %.2f; metadata median %.1f max %.1f\n", cal_median,
              cal_max, meta_median, meta_max);
  // Measured: median 0.73, max 1.22 px (aligned by the centres alone: 1.75, 2.52 px: the per-frame GPS
  // noise, 0.5 m, ~0.8 px, is in the centres and their attitudes compensate it). With the terrain model
  // 0.63 / 1.25 px; with the GPS drift model 0.89 / 2.20 px. This alignment by centres and aim points
  // carries each centre's error, which its attitude compensates in the images: on seven demo cities
  // the same kind of figure (evaluate's centres-aligned registration) went from 1.95 to 1.77 px mean
  // with the drift model, and the registration that best explains the images stayed at 0.095 px
  // (docs/calibrate.md). With the tie points aligned on the frames' pixels and weighted by class
  // (2026-12-20): 0.53 / 1.06 px.
  EXPECT_LT(cal_median, 1.2);
  EXPECT_LT(cal_max, 2.6);
  EXPECT_GT(meta_median, 10 * cal_median);

  // The written cameras read back (JSON, KRTD, COLMAP) as what was estimated.
  WriteCalibration(dir / "cal", ds, r);
  const auto cams = nlohmann::json::parse(ReadFileText(dir / "cal/cameras.json"));
  ASSERT_EQ(cams["frames"].size(), ds.frames.size());
  const Rigid3d back = PoseFromJson(cams["frames"][5]["cam_from_world"]);
  EXPECT_LT(RotationAngle(back.rotation, r.cam_from_world[5].rotation), 1e-9);
  const KrtdCamera krtd = ReadKrtd(dir / "cal/krtd/frame_000005.krtd");
  EXPECT_LT((krtd.cam_from_world.translation - r.cam_from_world[5].translation).norm(), 1e-3);
  EXPECT_NEAR(krtd.intrinsics.fx(), r.intrinsics.fx(), 1e-6);
  EXPECT_NE(ReadFileText(dir / "cal/colmap/images.txt").find("frames/frame_000011.png"), std::string::npos);
  // The tie points: in the dataset's CRS, each seen by two keyframes or more within the outlier limit,
  // and the COLMAP model holds them too.
  ASSERT_GT(r.tie_points.size(), 500u);
  EXPECT_LE(int(r.tie_points.size()), r.tracks);
  const PointCloud points = ReadLas(dir / "cal/points.las");
  ASSERT_EQ(points.size(), r.tie_points.size());
  EXPECT_FALSE(points.crs_wkt.empty());
  const ScalarField* length = points.FindScalar("track_length");
  const ScalarField* rms = points.FindScalar("reprojection_rms_px");
  ASSERT_TRUE(length && rms);
  for (std::size_t p = 0; p < points.size(); p += 97) {
    EXPECT_LT((points.xyz[p] - (r.tie_points[p].xyz + ds.origin)).norm(), 2e-3);
    EXPECT_GE(length->values[p], 2);
    EXPECT_LE(rms->values[p], co.bundle.outlier_px);
    EXPECT_GE(r.tie_points[p].intensity, 0);
  }
  EXPECT_EQ(ReadPlyPointCloud(dir / "cal/points.ply").size(), points.size());
  int colmap_points = 0;
  std::istringstream colmap(ReadFileText(dir / "cal/colmap/points3D.txt"));
  for (std::string line; std::getline(colmap, line);) colmap_points += !line.empty() && line[0] != '#';
  EXPECT_EQ(colmap_points, int(points.size()));
}

// The focal length a LIDAR registration's scale implies: f / s, held; bad or low-confidence input is
// an error naming the file.
TEST(FocalPriorFromRegistration, TakesTheFocalLengthOverTheScale) {
  const auto FocalPriorFromRegistration = [](const std::filesystem::path& folder, BundleOptions* bundle) {
    return wami::FocalPriorFromRegistration(ReadRegistrationScale(folder), bundle);
  };
  testing::TempDir dir;
  auto write = [&](const std::string& transform, const std::string& cameras) {
    testing::WriteBytes(dir / "transform.json", transform);
    testing::WriteBytes(dir / "cameras_registered.json", cameras);
  };
  const std::string cameras = R"({"intrinsics": {"params": [6467.5, 6467.5, 511.5, 383.5, -0.35, 0, 0, 0, 0]}})";
  write(R"({"scale": 0.99445, "low_confidence": false, "uncertainty_1sigma": {"scale_error": 0.00048}})", cameras);
  const RegistrationScale read = ReadRegistrationScale(dir.path());
  EXPECT_EQ(read.scale, 0.99445);
  EXPECT_EQ(read.scale_sigma, 0.00048);
  EXPECT_FALSE(read.low_confidence);
  EXPECT_EQ(read.focal_px, 6467.5);
  BundleOptions b;
  EXPECT_NEAR(FocalPriorFromRegistration(dir.path(), &b), 6467.5 / 0.99445, 1e-6);
  EXPECT_NEAR(b.focal_prior_px, 6467.5 / 0.99445, 1e-6);
  EXPECT_GT(b.focal_prior_sigma_px, 0);
  EXPECT_LT(b.focal_prior_sigma_px, 0.1);
  EXPECT_NO_THROW(b.Check());
  EXPECT_EQ(read.source, "3d");
  // With a confident 3D-to-2D result that agrees with the 3D one, its scale (the cameras' frame's).
  auto report = [&](const std::string& ortho) {
    testing::WriteBytes(dir / "georegister_report.json", R"({"georegister_3d": {}, "georegister_2d": )" + ortho + "}");
  };
  report(R"({"scale": 0.99499, "low_confidence": false, "difference_from_3d_m": 0.53, "agrees_with_3d": true})");
  const RegistrationScale by_ortho = ReadRegistrationScale(dir.path());
  EXPECT_EQ(by_ortho.scale, 0.99499);
  EXPECT_EQ(by_ortho.scale_3d, 0.99445);
  EXPECT_EQ(by_ortho.source, "3d-to-2d");
  EXPECT_EQ(by_ortho.scale_sigma, kOrthoScaleSigma);
  // The ortho's scale even where the 3D registration is low confidence, if the two agree.
  write(R"({"scale": 0.99445, "low_confidence": true})", cameras);
  EXPECT_FALSE(ReadRegistrationScale(dir.path()).low_confidence);
  EXPECT_NEAR(FocalPriorFromRegistration(dir.path(), &b), 6467.5 / 0.99499, 1e-6);
  write(R"({"scale": 0.99445, "low_confidence": false, "uncertainty_1sigma": {"scale_error": 0.00048}})", cameras);
  EXPECT_NEAR(FocalPriorFromRegistration(dir.path(), &b), 6467.5 / 0.99499, 1e-6);
  report(R"({"scale": 0.99499, "low_confidence": true, "difference_from_3d_m": 0.53, "agrees_with_3d": false})");
  EXPECT_EQ(ReadRegistrationScale(dir.path()).source, "3d");
  EXPECT_EQ(ReadRegistrationScale(dir.path()).scale_sigma, 0.00048);
  report(R"({"scale": 0.99499, "low_confidence": false, "difference_from_3d_m": 4.2, "agrees_with_3d": false})");  // they disagree
  EXPECT_EQ(ReadRegistrationScale(dir.path()).scale, 0.99445);
  testing::WriteBytes(dir / "georegister_report.json", R"({"georegister_3d": {}, "georegister_2d": {"low_confidence": false, "difference_from_3d_m": 0.5, "agrees_with_3d": true}})");
  try {
    ReadRegistrationScale(dir.path());
    ADD_FAILURE() << "a 3D-to-2D result without its scale: accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("georegister_report.json"), std::string::npos) << e.what();
  }
  std::filesystem::remove(dir / "georegister_report.json");
  write(R"({"scale": 0.99445, "low_confidence": true})", cameras);
  auto throws_mentioning = [&](const char* what) {
    try {
      FocalPriorFromRegistration(dir.path(), &b);
      ADD_FAILURE() << what << ": accepted";
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  throws_mentioning("low confidence");
  write(R"({"rotation": 1})", cameras);
  throws_mentioning("transform.json");
  write(R"({"scale": 0.99445})", "{}");
  throws_mentioning("cameras_registered.json");
  std::filesystem::remove(dir / "transform.json");
  EXPECT_THROW(FocalPriorFromRegistration(dir.path(), &b), FileError);
}

TEST(CalibrateOptions, EachBoundIsChecked) {
  EXPECT_NO_THROW(CalibrateOptions().Check());
  const auto rejects = [](const char* field, void (*set)(CalibrateOptions&)) { testing::ExpectCheckRejects<CalibrateOptions>(field, set); };
  rejects("keyframe_interval_s", [](CalibrateOptions& o) { o.keyframe_interval_s = -1; });
  rejects("keyframe_view_scale", [](CalibrateOptions& o) { o.keyframe_view_scale = 0.1; });
  rejects("between_view_side", [](CalibrateOptions& o) { o.between_view_side = 32; });
  rejects("resection_radius_m", [](CalibrateOptions& o) { o.resection_radius_m = 0; });
  rejects("resection_rounds", [](CalibrateOptions& o) { o.resection_rounds = 0; });
  rejects("min_resection_points", [](CalibrateOptions& o) { o.min_resection_points = 5; });
  rejects("track_anchors", [](CalibrateOptions& o) { o.track_anchors = 0; });
  rejects("track_max_shift_sigma", [](CalibrateOptions& o) { o.track_max_shift_sigma = 0; });
  rejects("track_radius_m", [](CalibrateOptions& o) { o.track_radius_m = -5; });
  rejects("track_span", [](CalibrateOptions& o) { o.track_span = 0; });
  rejects("terrain_cell_m", [](CalibrateOptions& o) { o.terrain_cell_m = 0.5; });
  rejects("bootstrap_iterations", [](CalibrateOptions& o) { o.bootstrap_iterations = 0; });
  rejects("bootstrap_radius_m", [](CalibrateOptions& o) { o.bootstrap_radius_m = 0; });
  rejects("min_track_length", [](CalibrateOptions& o) { o.min_track_length = 1; });
  rejects("ins_noise_deg", [](CalibrateOptions& o) { o.ins_noise_deg = -1; });
  rejects("ins_drift_deg_per_sqrt_s", [](CalibrateOptions& o) { o.ins_drift_deg_per_sqrt_s = 20; });
  rejects("ins_noise_deg", [](CalibrateOptions& o) { o.ins_noise_deg = 0; });
  rejects("gps_noise_m", [](CalibrateOptions& o) { o.gps_noise_m = -1; });
  rejects("gps_drift_m_per_sqrt_s", [](CalibrateOptions& o) { o.gps_drift_m_per_sqrt_s = 200; });
  rejects("gps_noise_m", [](CalibrateOptions& o) { o.gps_noise_m = 0; });
  rejects("refine_rounds", [](CalibrateOptions& o) { o.refine_rounds = -1; });
  rejects("weight_iterations", [](CalibrateOptions& o) { o.weight_iterations = 9; });
  rejects("half_size", [](CalibrateOptions& o) { o.patch_refine.half_size = 0; });
  rejects("min_ncc", [](CalibrateOptions& o) { o.patch_refine.min_ncc = 1; });
}

// A full orbit of 36 frames with a keyframe every 3rd: the resection is starved (a window of 1 mm finds
// no tie point), so every frame between keyframes must get its camera from the tracking through
// consecutive frames (the last, after the last keyframe, anchored on one side only), and be registered
// as well as the keyframes. Two frames do not read (7, between keyframes; 33, due as a keyframe): they
// are skipped and listed, frame 34 becomes the keyframe, and the tracking matches past them.
// `between_view_side` coarsens only the frames between keyframes: the keyframes (and so the intrinsics)
// come out identical, the frames between them are still resected, from fewer correspondences.
TEST(Calibrate, BetweenViewSideCoarsensOnlyTheFramesBetweenKeyframes) {
  testing::TempDir dir;
  const SimulateOptions o = SimulateOrbit(dir.path(), 12);
  const Dataset ds = ReadDataset(dir.path());
  CalibrateOptions co;
  co.keyframe_interval_s = 1.99 / o.orbit.frame_rate_hz;
  co.ground_z = 200;
  co.features.max_features = 3000;
  co.bundle.threads = 2;
  const CalibrateResult fine = Calibrate(co, ds);
  co.between_view_side = 200;
  const CalibrateResult coarse = Calibrate(co, ds);
  ASSERT_EQ(fine.keyframes, coarse.keyframes);
  ASSERT_GT(fine.between_frames, 0);
  // The same keyframe problem (the solver's threads may round the last digits differently).
  EXPECT_NEAR(fine.intrinsics.fx(), coarse.intrinsics.fx(), 1e-6 * fine.intrinsics.fx());
  for (int k : fine.keyframes)
    EXPECT_LT((fine.cam_from_world[k].translation - coarse.cam_from_world[k].translation).norm(), 1e-3) << k;
  std::printf("  frames between keyframes: %d of %d resected from %lld correspondences; with 200 px views %d from %lld\n",
              fine.resected, fine.between_frames, (long long)fine.resection_correspondences, coarse.resected,
              (long long)coarse.resection_correspondences);
  EXPECT_EQ(coarse.resected, fine.resected);
  EXPECT_LT(coarse.resection_correspondences, fine.resection_correspondences);
}

TEST(Calibrate, TracksTheFramesTheResectionLeaves) {
  testing::TempDir dir;
  const SimulateOptions o = SimulateOrbit(dir.path(), 36);
  Dataset ds = ReadDataset(dir.path());
  for (FrameRecord& f : ds.frames) f.id += 1000;  // ids are not indices: outputs must name frames by id
  const auto truth = nlohmann::json::parse(ReadFileText(dir / "truth/truth.json"));
  for (int k : {7, 33}) WriteFileAtomic(ds.Resolve(ds.frames[k].image), "not an image");
  CalibrateOptions co;
  co.keyframe_interval_s = 2.99 / o.orbit.frame_rate_hz;
  co.ground_z = 200;
  co.features.max_features = 3000;
  co.bundle.threads = 2;
  co.resection_radius_m = 1e-3;
  co.resection_wide_retry = false;
  const CalibrateResult r = Calibrate(co, ds);
  ASSERT_EQ(r.keyframes.size(), 12u);
  EXPECT_EQ(r.keyframes.back(), 34);
  EXPECT_EQ(r.resected, 0);
  EXPECT_EQ(r.tracked, 22);
  std::vector<int> keyframes, tracked;
  for (int k = 0; k < 36; ++k) {
    if (k == 7 || k == 33) {
      EXPECT_EQ(r.source[k], CameraSource::kNone) << k;
      EXPECT_NE(r.unreadable[k].find(ds.frames[k].image), std::string::npos) << r.unreadable[k];
      continue;
    }
    const bool key = (k % 3 == 0 && k < 33) || k == 34;
    EXPECT_EQ(r.source[k], key ? CameraSource::kKeyframe : CameraSource::kTracked) << k;
    (key ? keyframes : tracked).push_back(k);
  }
  EXPECT_LT(r.tracking_median_rms_px, 0.6);
  const auto [key_median, key_max] = RegistrationPx(truth, r.cam_from_world, r.intrinsics, keyframes, {7, 33});
  const auto [track_median, track_max] = RegistrationPx(truth, r.cam_from_world, r.intrinsics, tracked, {7, 33});
  const auto [end_median, end_max] = RegistrationPx(truth, r.cam_from_world, r.intrinsics, {35}, {7, 33});
  std::printf("  registration error (px): keyframes median %.2f max %.2f; tracked median %.2f max %.2f (after the last keyframe: "
              "median %.2f max %.2f)\n", key_median, key_max, track_median, track_max, end_median, end_max);
  // Measured: keyframes median 1.51 / max 2.34 px, tracked 1.52 / 2.35, the one after the last keyframe
  // 1.43 / 2.19 (3.08 / 3.84 while the unreadable frame 33 stopped its walk to more anchors). With every
  // frame readable: keyframes 1.96 / 2.47, tracked 1.97 / 2.49, interpolated instead (--no-tracking)
  // 2.09 / 4.79.
  EXPECT_LT(track_median, 1.2 * key_median + 0.2);
  EXPECT_LT(track_max, 1.3 * key_max);
  EXPECT_LT(end_max, 1.3 * key_max);
  WriteCalibration(dir / "cal", ds, r);
  const auto cams = nlohmann::json::parse(ReadFileText(dir / "cal/cameras.json"));
  ASSERT_EQ(cams["frames"].size(), 34u);  // the two unreadable frames have no camera
  EXPECT_EQ(cams["frames"][3]["source"], "keyframe");
  EXPECT_EQ(cams["frames"][4]["source"], "tracked");
  EXPECT_EQ(cams["frames"][7]["frame"], 1008);
  const auto report = nlohmann::json::parse(ReadFileText(dir / "cal/calibrate_report.json"));
  EXPECT_EQ(report["between_keyframes"]["tracked"], 22);
  EXPECT_EQ(report["between_keyframes"]["interpolated"], 0);
  EXPECT_GT(report["stage_seconds"]["tracking"].get<double>(), 0);
  EXPECT_GT(report["loop_closure"]["tracks"].get<int>(), 0);
  ASSERT_EQ(report["skipped_frames"].size(), 2u);
  EXPECT_EQ(report["skipped_frames"][0]["frame"], 1007);
  EXPECT_EQ(report["frames"][7]["frame"], 1008);
  EXPECT_NE(report["skipped_frames"][1]["reason"].get<std::string>().find("frame_000033"), std::string::npos);
}

// The real CLIF 2007 sample: imported (feet), then calibrated from its frames and POS alone. Its camera 0
// is not mounted as the nominal nadir camera with the image top towards the nose: the image is turned a
// quarter turn (its x axis runs along the fuselage; the frames are portrait, 668 x 1004) and the optical
// axis leans several degrees towards the right wing (a roll). The calibration must find that from the
// imagery and explain the matches to a fraction of a pixel. (MAP-Tk's bundle-adjusted camera for the
// first frame, against the same INS record, differs from the nominal mount by 92.6 degrees about an axis
// 6 degrees from the optical axis: a peer's answer, printed for comparison, not an expected value.)
TEST(CalibrateReal, Clif2007FindsTheMountAndFitsTheFrames) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/pos");
  testing::TempDir dir;
  ImportOptions io;
  io.images = (testing::SharedData() / "clif2007/jpg").string();
  io.pos = (testing::SharedData() / "clif2007/pos").string();
  ImportPosCollection(io, dir.path());
  const Dataset ds = ReadDataset(dir.path());
  CalibrateOptions co;
  co.keyframe_interval_s = 20;
  co.bundle.threads = 2;
  co.resection_wide_retry = false;  // 127 instead of 70 resected, but 2 more minutes (docs/calibrate.md)
  const CalibrateResult r = Calibrate(co, ds);
  const Eigen::Matrix3d& m = r.body_from_camera;
  const Eigen::Vector3d axis = m.col(2), image_x = m.col(0);
  const double tilt_deg = RadToDeg(std::acos(std::clamp(axis.z(), -1.0, 1.0)));
  const Eigen::AngleAxisd change(ds.cameras[0].mount.BodyFromCamera().transpose() * m);
  std::printf("  CLIF 2007: %zu keyframes, %d tracks, %.1f -> %.2f px RMS, focal %.0f px; optical axis %.1f deg off nadir "
              "towards (%.2f, %.2f) in the body frame, image x along (%.2f, %.2f, %.2f); %.1f deg from the nominal mount\n",
              r.keyframes.size(), r.tracks, r.bundle.initial_rms_px, r.bundle.final_rms_px, r.intrinsics.fx(), tilt_deg,
              axis.x(), axis.y(), image_x.x(), image_x.y(), image_x.z(), RadToDeg(change.angle()));
  EXPECT_GT(r.tracks, 1000);
  EXPECT_LT(r.bundle.final_rms_px, 0.6);
  EXPECT_GT(tilt_deg, 4.0);
  EXPECT_LT(tilt_deg, 12.0);
  EXPECT_GT(std::abs(axis.y()), 2 * std::abs(axis.x()));    // the lean is a roll
  EXPECT_GT(std::abs(image_x.x()), std::cos(DegToRad(15))); // image x along the fuselage
  EXPECT_GT(r.intrinsics.fx(), 3400);
  EXPECT_LT(r.intrinsics.fx(), 3900);
  // Frames between the keyframes: those that match their keyframes' tie points are resected, and fit them.
  std::printf("  between keyframes: %d of %d resected, median %.0f points at %.2f px RMS\n", r.resected, r.between_frames,
              r.resection_median_points, r.resection_median_rms_px);
  EXPECT_GT(r.resected, r.between_frames / 5);
  EXPECT_LT(r.resection_median_rms_px, 0.5);
  // The rest are tracked through consecutive frames from the resected ones: issue #4 asks for >= 95 % of
  // the 250 frames with a camera of their own.
  const int own = int(std::count_if(r.source.begin(), r.source.end(), [](CameraSource s) {
    return s == CameraSource::kKeyframe || s == CameraSource::kResected || s == CameraSource::kTracked;
  }));
  std::printf("  tracked: %d in %d stretches, median %.0f points at %.2f px RMS; %d of %zu frames with a camera of their own\n",
              r.tracked, r.stretches, r.tracking_median_points, r.tracking_median_rms_px, own, r.source.size());
  EXPECT_GE(own, int(0.95 * double(r.source.size())));
  EXPECT_LT(r.tracking_median_rms_px, 0.5);
}

}  // namespace
}  // namespace wami

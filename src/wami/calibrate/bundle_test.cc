#include "wami/calibrate/bundle.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "wami/calibrate/calibrate.h"
#include "wami/calibrate/import_clif.h"
#include "wami/calibrate/navigation.h"
#include "wami/core/file_util.h"
#include "wami/core/random.h"
#include "wami/core/testing.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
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

// A full orbit of 12 simulated frames: calibration must remove the metadata's errors (0.5 % focal,
// k1, 0.29 deg boresight, INS noise and drift) down to what the imagery supports.
TEST(Calibrate, RecoversIntrinsicsBoresightAndPosesOnASimulatedOrbit) {
  testing::TempDir dir;
  SimulateOptions o = SimulateOptions::Preset("test");
  o.sensor.width = 640;
  o.sensor.height = 480;
  o.sensor.focal_px = 4000;
  o.orbit.frames = 12;
  o.orbit.frame_rate_hz = 12 / (2 * M_PI * o.orbit.radius_m / o.orbit.speed_mps);
  Simulate(o, dir.path(), 2, false);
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

  const double true_focal = truth["camera"]["params"][0];
  const double true_k1 = truth["camera"]["params"][4];
  std::printf("  focal %.2f (true %.2f, metadata %.2f), k1 %.3f (true %.3f), pp %.1f %.1f (true %.1f %.1f)\n",
              r.intrinsics.fx(), true_focal, ds.cameras[0].intrinsics.fx(), r.intrinsics.params[4], true_k1,
              r.intrinsics.cx(), r.intrinsics.cy(), double(truth["camera"]["params"][2]), double(truth["camera"]["params"][3]));
  // Metadata: 0.5 % off. Measured 0.26 % with k1 free, 0.07 % with k1 fixed: on this small, flat scene
  // seen through a 9-degree field of view k1 (1.6 px at the corners) trades with the focal length.
  EXPECT_NEAR(r.intrinsics.fx() / true_focal, 1.0, 0.003);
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

  // Registration error: truth ground points projected by the estimated and the true cameras, after the
  // best similarity between estimated and true camera centres (the absolute datum is the GPS's to fix,
  // and later the georegistration's), in pixels. The metadata cameras, aligned the same way, for scale.
  const ProjectedCrs crs(ds.crs);
  std::vector<Rigid3d> truth_poses, meta_poses;
  Eigen::Matrix3Xd est_c(3, ds.frames.size()), meta_c(3, ds.frames.size()), true_c(3, ds.frames.size());
  for (int k = 0; k < int(ds.frames.size()); ++k) {
    truth_poses.push_back(PoseFromJson(truth["frames"][k]["cam_from_world"]));
    meta_poses.push_back(CamFromWorldFromNavigation(*ds.frames[k].gps_ins, ds.cameras[0].mount.BodyFromCamera(), crs, ds.origin));
    auto centre = [](const Rigid3d& t) { return Eigen::Vector3d(-(t.RotationMatrix().transpose() * t.translation)); };
    est_c.col(k) = centre(r.cam_from_world[k]);
    meta_c.col(k) = centre(meta_poses[k]);
    true_c.col(k) = centre(truth_poses[k]);
  }
  Camera true_cam = ds.cameras[0].intrinsics;
  for (int i = 0; i < 9; ++i) true_cam.params[i] = truth["camera"]["params"][i];
  auto registration_px = [&](const std::vector<Rigid3d>& poses, const Camera& cam, const Eigen::Matrix3Xd& centres) {
    const Sim3d true_from_est = Sim3d::Align(centres, true_c, true);
    std::vector<double> errors;
    for (int k = 0; k < int(poses.size()); ++k) {
      for (double u = 40; u < cam.width; u += 80)
        for (double v = 40; v < cam.height; v += 80) {
          // A truth point: where the true camera's ray through (u, v) meets the ground plane z = 200.
          const Eigen::Matrix3d twc = truth_poses[k].RotationMatrix().transpose();
          const Eigen::Vector3d tc = true_c.col(k), d = twc * true_cam.Unproject({u, v});
          const Eigen::Vector3d x_true = tc + d * ((200.0 - tc.z()) / d.z());
          const Eigen::Vector3d x_est = true_from_est.Inverse() * x_true;
          const auto px = cam.Project(poses[k] * x_est);
          errors.push_back(px ? (*px - Eigen::Vector2d(u, v)).norm() : 1e9);
        }
    }
    std::sort(errors.begin(), errors.end());
    return std::pair<double, double>(errors[errors.size() / 2], errors.back());
  };
  const auto [cal_median, cal_max] = registration_px(r.cam_from_world, r.intrinsics, est_c);
  const auto [meta_median, meta_max] = registration_px(meta_poses, ds.cameras[0].intrinsics, meta_c);
  std::printf("  registration error (px): calibrated median %.2f max %.2f; metadata median %.1f max %.1f\n", cal_median,
              cal_max, meta_median, meta_max);
  // Measured: median 1.42, max 2.31 px; the per-frame GPS noise (0.5 m, ~0.8 px) is not all removed.
  EXPECT_LT(cal_median, 2.0);
  EXPECT_LT(cal_max, 4.0);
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
}

}  // namespace
}  // namespace wami

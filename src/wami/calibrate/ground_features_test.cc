#include "wami/calibrate/ground_features.h"

#include <gtest/gtest.h>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "wami/calibrate/navigation.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/testing.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/simulate/simulate.h"

namespace wami {
namespace {

namespace fs = std::filesystem;

struct View {
  cv::Mat image;
  Rigid3d meta_pose, true_pose;
};

// Eight frames of a full orbit (45 degrees apart), 640 x 480 at ~0.65 m.
class GroundFeaturesSim : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    SimulateOptions o = SimulateOptions::Preset("test");
    o.sensor.width = 640;
    o.sensor.height = 480;
    o.sensor.focal_px = 4000;
    o.orbit.frames = 8;
    o.orbit.frame_rate_hz = 8 / (2 * M_PI * o.orbit.radius_m / o.orbit.speed_mps);
    Simulate(o, dir_->path(), 2, false);
    const Dataset ds = ReadDataset(dir_->path());
    const auto truth = nlohmann::json::parse(ReadFileText(dir_->path() / "truth/truth.json"));
    meta_camera_ = new Camera(ds.cameras[0].intrinsics);
    true_camera_ = new Camera(*meta_camera_);
    for (int i = 0; i < 9; ++i) true_camera_->params[i] = truth["camera"]["params"][i];
    const ProjectedCrs crs(ds.crs);
    views_ = new std::vector<View>;
    for (std::size_t k = 0; k < ds.frames.size(); ++k) {
      View v;
      v.image = ReadImage(ds.Resolve(ds.frames[k].image));
      v.meta_pose = CamFromWorldFromNavigation(*ds.frames[k].gps_ins, ds.cameras[0].mount.BodyFromCamera(), crs, ds.origin);
      v.true_pose = PoseFromJson(truth["frames"][k]["cam_from_world"]);
      views_->push_back(v);
    }
  }
  static void TearDownTestSuite() {
    delete views_;
    delete meta_camera_;
    delete true_camera_;
    delete dir_;
  }

  // Largest reprojection error (true cameras) of the point triangulated from two pixels (midpoint).
  static double TruthError(const Eigen::Vector2d& pa, int a, const Eigen::Vector2d& pb, int b) {
    const View& va = (*views_)[a];
    const View& vb = (*views_)[b];
    auto ray = [&](const View& v, const Eigen::Vector2d& px, Eigen::Vector3d* c, Eigen::Vector3d* d) {
      const Eigen::Matrix3d wc = v.true_pose.RotationMatrix().transpose();
      *c = -(wc * v.true_pose.translation);
      *d = (wc * true_camera_->Unproject(px)).normalized();
    };
    Eigen::Vector3d ca, da, cb, db;
    ray(va, pa, &ca, &da);
    ray(vb, pb, &cb, &db);
    const Eigen::Vector3d w = ca - cb;
    const double b_ = da.dot(db), d_ = da.dot(w), e_ = db.dot(w);
    const double denom = 1 - b_ * b_;
    if (denom < 1e-12) return 1e9;
    const double s = (b_ * e_ - d_) / denom, t = (e_ - b_ * d_) / denom;
    const Eigen::Vector3d x = 0.5 * ((ca + s * da) + (cb + t * db));
    const auto qa = true_camera_->Project(va.true_pose * x), qb = true_camera_->Project(vb.true_pose * x);
    if (!qa || !qb) return 1e9;
    return std::max((*qa - pa).norm(), (*qb - pb).norm());
  }

  static testing::TempDir* dir_;
  static std::vector<View>* views_;
  static Camera* meta_camera_;
  static Camera* true_camera_;
};
testing::TempDir* GroundFeaturesSim::dir_ = nullptr;
std::vector<View>* GroundFeaturesSim::views_ = nullptr;
Camera* GroundFeaturesSim::meta_camera_ = nullptr;
Camera* GroundFeaturesSim::true_camera_ = nullptr;

TEST_F(GroundFeaturesSim, WarpedViewsShareTheGroundFrame) {
  GroundFeatureOptions o;
  o.ground_z = 200;
  const GroundView v = WarpToGround((*views_)[0].image, *meta_camera_, (*views_)[0].meta_pose, o);
  EXPECT_GT(v.image.cols, 400);
  EXPECT_GT(cv::countNonZero(v.valid), v.valid.total() / 3);
  EXPECT_NEAR(v.gsd, 0.65 * o.gsd_scale, 0.1 * o.gsd_scale);  // the frame's GSD at its aim point, finer by gsd_scale
  // A ground point lands on the same original pixel through the view and through the camera.
  const Eigen::Vector2d xy = v.WorldXY(v.image.cols / 2, v.image.rows / 2);
  const auto px = meta_camera_->Project((*views_)[0].meta_pose * Eigen::Vector3d(xy.x(), xy.y(), 200));
  ASSERT_TRUE(px.has_value());
  EXPECT_NEAR(v.image.at<std::uint8_t>(v.image.rows / 2, v.image.cols / 2),
              (*views_)[0].image.at<std::uint8_t>(int(std::lround(px->y())), int(std::lround(px->x()))), 40);
}

// The paper's reason for perspective correction: frames far apart on the orbit see the city from
// opposite sides; descriptors of the ground views still match, raw ones hardly do.
TEST_F(GroundFeaturesSim, MatchesAcrossTheOrbitAreCorrectUnderTheTruth) {
  GroundFeatureOptions fo;
  fo.ground_z = 200;
  fo.max_features = 3000;
  std::vector<GroundFeatures> features;
  for (const View& v : *views_) features.push_back(DetectGroundFeatures(v.image, *meta_camera_, v.meta_pose, fo));
  for (const auto& f : features) EXPECT_GT(f.size(), 500u);
  MatchOptions mo;
  // The same detector, thresholds and equalisation as the ground views.
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(fo.max_features, 3, fo.contrast_threshold);
  const cv::Ptr<cv::CLAHE> clahe = cv::createCLAHE(3.0, cv::Size(8, 8));
  for (int other : {1, 2, 4}) {
    const PairMatches m = MatchGroundFeatures(features[0], features[other], mo);
    int correct = 0;
    for (const auto& [i, j] : m.matches) correct += TruthError(features[0].pixel[i], 0, features[other].pixel[j], other) < 2.0;
    // Baseline: SIFT on the raw frames, ratio test over all features.
    std::vector<cv::KeyPoint> ka, kb;
    cv::Mat da, db;
    cv::Mat ea, eb;
    clahe->apply((*views_)[0].image, ea);
    clahe->apply((*views_)[other].image, eb);
    sift->detectAndCompute(ea, cv::noArray(), ka, da);
    sift->detectAndCompute(eb, cv::noArray(), kb, db);
    std::vector<std::vector<cv::DMatch>> knn;
    cv::BFMatcher(cv::NORM_L2).knnMatch(da, db, knn, 2);
    int raw = 0, raw_correct = 0;
    for (const auto& k : knn) {
      if (k.size() < 2 || k[0].distance >= 0.8f * k[1].distance) continue;
      ++raw;
      const cv::Point2f pa = ka[k[0].queryIdx].pt, pb = kb[k[0].trainIdx].pt;
      raw_correct += TruthError({pa.x, pa.y}, 0, {pb.x, pb.y}, other) < 2.0;
    }
    std::printf("  frames 0-%d (%d deg apart): ground-view matches %zu verified, %d correct; raw SIFT %d, %d correct\n",
                other, 45 * other, m.matches.size(), correct, raw, raw_correct);
    EXPECT_GE(int(m.matches.size()), 100) << other;
    EXPECT_GE(correct, int(0.98 * m.matches.size())) << other;
    // At 90 degrees the foreshortening of the oblique views differs most (range and azimuth swap):
    // the raw descriptors fail there. At 180 degrees the views are turned images of each other, which SIFT
    // copes with (~58 % of its ratio-test matches correct), but unverified.
    if (other == 2) {
      EXPECT_GE(correct, 2 * raw_correct);
    }
    EXPECT_LT(raw_correct, 0.8 * raw) << other;
  }
}

TEST(GroundFeatures, OptionsAreChecked) {
  GroundFeatureOptions o;
  o.max_features = 1;
  EXPECT_THROW(o.Check(), InvalidOption);
  o = GroundFeatureOptions();
  o.gsd_scale = 0.1;
  EXPECT_THROW(o.Check(), InvalidOption);
  o.gsd_scale = 0.7;
  EXPECT_NO_THROW(o.Check());
  MatchOptions m;
  m.ratio = 1.5;
  EXPECT_THROW(m.Check(), InvalidOption);
}

}  // namespace
}  // namespace wami

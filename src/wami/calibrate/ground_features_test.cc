#include "wami/calibrate/ground_features.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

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

// Eight frames of a full orbit (45 degrees apart), 640 x 480 at ~0.65 m, of the test preset's city on
// rolling terrain of `relief_m` peak to peak (< 0: the preset's); the cameras (nominal and true
// intrinsics) come back too.
std::vector<View> SimulateOrbitViews(const fs::path& dir, double relief_m, Camera* meta_camera, Camera* true_camera) {
  SimulateOptions o = SimulateOptions::Preset("test");
  o.sensor.width = 640;
  o.sensor.height = 480;
  o.sensor.focal_px = 4000;
  o.orbit.frames = 8;
  o.orbit.frame_rate_hz = 8 / (2 * M_PI * o.orbit.radius_m / o.orbit.speed_mps);
  if (relief_m >= 0) o.scene.terrain_relief_m = relief_m;
  Simulate(o, dir, 2, false);
  const Dataset ds = ReadDataset(dir);
  const auto truth = nlohmann::json::parse(ReadFileText(dir / "truth/truth.json"));
  *meta_camera = ds.cameras[0].intrinsics;
  *true_camera = *meta_camera;
  for (int i = 0; i < 9; ++i) true_camera->params[i] = truth["camera"]["params"][i];
  const ProjectedCrs crs(ds.crs);
  std::vector<View> views;
  for (std::size_t k = 0; k < ds.frames.size(); ++k) {
    View v;
    v.image = ReadImage(ds.Resolve(ds.frames[k].image));
    v.meta_pose = CamFromWorldFromNavigation(*ds.frames[k].gps_ins, ds.cameras[0].mount.BodyFromCamera(), crs, ds.origin);
    v.true_pose = PoseFromJson(truth["frames"][k]["cam_from_world"]);
    views.push_back(v);
  }
  return views;
}

// The point triangulated from pixel pa of view a and pb of view b with the true cameras (midpoint), and
// its largest reprojection error (1e9 where the rays are parallel or it falls behind a camera).
std::pair<Eigen::Vector3d, double> TriangulateWithTruth(const std::vector<View>& views, const Camera& true_camera,
                                                        const Eigen::Vector2d& pa, int a, const Eigen::Vector2d& pb, int b) {
  const View& va = views[a];
  const View& vb = views[b];
  auto ray = [&](const View& v, const Eigen::Vector2d& px, Eigen::Vector3d* c, Eigen::Vector3d* d) {
    const Eigen::Matrix3d wc = v.true_pose.RotationMatrix().transpose();
    *c = -(wc * v.true_pose.translation);
    *d = (wc * true_camera.Unproject(px)).normalized();
  };
  Eigen::Vector3d ca, da, cb, db;
  ray(va, pa, &ca, &da);
  ray(vb, pb, &cb, &db);
  const Eigen::Vector3d w = ca - cb;
  const double b_ = da.dot(db), d_ = da.dot(w), e_ = db.dot(w);
  const double denom = 1 - b_ * b_;
  if (denom < 1e-12) return {Eigen::Vector3d::Zero(), 1e9};
  const double s = (b_ * e_ - d_) / denom, t = (e_ - b_ * d_) / denom;
  const Eigen::Vector3d x = 0.5 * ((ca + s * da) + (cb + t * db));
  const auto qa = true_camera.Project(va.true_pose * x), qb = true_camera.Project(vb.true_pose * x);
  if (!qa || !qb) return {x, 1e9};
  return {x, std::max((*qa - pa).norm(), (*qb - pb).norm())};
}

class GroundFeaturesSim : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    meta_camera_ = new Camera;
    true_camera_ = new Camera;
    views_ = new std::vector<View>(SimulateOrbitViews(dir_->path(), -1, meta_camera_, true_camera_));
  }
  static void TearDownTestSuite() {
    delete views_;
    delete meta_camera_;
    delete true_camera_;
    delete dir_;
  }

  static double TruthError(const Eigen::Vector2d& pa, int a, const Eigen::Vector2d& pb, int b) {
    return TriangulateWithTruth(*views_, *true_camera_, pa, a, pb, b).second;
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

// Why the bootstrap warps onto a terrain model: on hilly ground the plane's ground views of frames from
// across the orbit disagree by the parallax of the terrain's height, which the verification's similarity
// cannot take out. Warped onto a terrain model of tie points (here the plane pass's correct matches,
// triangulated with the true cameras, as the adjusted tie points of the bootstrap would be), they agree.
TEST(GroundFeaturesOnHills, TerrainModelBringsTheViewsTogether) {
  testing::TempDir dir;
  Camera meta, truth;
  const std::vector<View> views = SimulateOrbitViews(dir.path(), 60, &meta, &truth);
  GroundFeatureOptions fo;
  fo.ground_z = 200;  // the mean ground
  fo.max_features = 3000;
  const MatchOptions mo;
  struct Outcome {
    int correct = 0;
    double residual_rms_m = 0;  // of the correct matches about their pair's ground similarity
    std::vector<Eigen::Vector3d> points;
  };
  auto run = [&](const TerrainModel* terrain) {
    std::vector<GroundFeatures> f;
    for (const View& v : views) f.push_back(DetectGroundFeatures(v.image, meta, v.meta_pose, fo, terrain));
    Outcome out;
    double sum2 = 0;
    for (int a = 0; a < 8; ++a)
      for (int b : {a + 1, a + 2}) {
        if (b >= 8) continue;
        const PairMatches m = MatchGroundFeatures(f[a], f[b], mo);
        for (const auto& [i, j] : m.matches) {
          const auto [x, error] = TriangulateWithTruth(views, truth, f[a].pixel[i], a, f[b].pixel[j], b);
          if (error > 2.0) continue;
          ++out.correct;
          out.points.push_back(x);
          sum2 += (m.b_from_a * f[a].ground[i].homogeneous() - f[b].ground[j]).squaredNorm();
        }
      }
    out.residual_rms_m = out.correct > 0 ? std::sqrt(sum2 / out.correct) : 0;
    return out;
  };
  const Outcome on_plane = run(nullptr);
  const TerrainModel terrain = TerrainFromPoints(on_plane.points, 20);
  ASSERT_FALSE(terrain.empty());
  const Outcome on_terrain = run(&terrain);
  std::printf("  terrain %.0f to %.0f m: correct matches %d on the plane, %d on the terrain model; ground residual RMS %.2f / %.2f m\n",
              terrain.Min(), terrain.Max(), on_plane.correct, on_terrain.correct, on_plane.residual_rms_m, on_terrain.residual_rms_m);
  // The views cover a part of the hills (their wavelength is 450 m): about 12 m of them.
  EXPECT_GT(terrain.Max() - terrain.Min(), 6);
  // 2009 -> 2853 correct matches here, and those taken in agree better, not worse.
  EXPECT_GT(on_terrain.correct, 1.2 * on_plane.correct);
  EXPECT_LT(on_terrain.residual_rms_m, on_plane.residual_rms_m);
}

TEST(TerrainModel, FollowsThePointsAndFillsTheGaps) {
  // Points on a tilted plane, five per 20 m cell, one of them 50 m off in every cell; no points in a
  // 60 m wide strip.
  auto plane = [](double x, double y) { return 100 + 0.02 * x - 0.01 * y; };
  std::vector<Eigen::Vector3d> points;
  for (double x = 2; x < 400; x += 20)
    for (double y = 2; y < 300; y += 20) {
      if (x > 100 && x < 160) continue;
      for (int k = 0; k < 5; ++k) {
        const double px = x + 3.5 * k, py = y + 2.5 * k;
        points.emplace_back(px, py, plane(px, py) + (k == 2 ? 50 : 0));
      }
    }
  const TerrainModel t = TerrainFromPoints(points, 20);
  ASSERT_FALSE(t.empty());
  EXPECT_EQ(t.cols, 20);
  EXPECT_EQ(t.rows, 15);
  EXPECT_EQ(t.measured, 17 * 15);
  // The cells' medians (not the 50 m outliers), between the centres bilinear.
  double worst = 0;
  for (double x = 30; x < 95; x += 7)
    for (double y = 30; y < 280; y += 11) worst = std::max(worst, std::abs(t.HeightAt(x, y) - plane(x, y)));
  EXPECT_LT(worst, 0.5);  // a cell's median point sits up to 7 m from its centre
  // The strip is filled from its sides: within the height change across it.
  EXPECT_NEAR(t.HeightAt(130, 150), plane(130, 150), 1.5);
  // Beyond the points the edge cells' heights go on: no jump to a plane elsewhere.
  EXPECT_NEAR(t.HeightAt(-500, 150), t.HeightAt(10, 150), 1e-9);
  EXPECT_GT(t.Max(), t.Min());
  // Cells further than fill_rings (8) from any measured one take the measured cells' median.
  std::vector<Eigen::Vector3d> patches;  // 25 cells at 10 m, 1 km away 4 cells at 30 m
  for (double x = 1; x < 100; x += 4)
    for (double y = 1; y < 100; y += 4) {
      patches.emplace_back(x, y, 10);
      if (x < 40 && y < 40) patches.emplace_back(x + 1000, y, 30);
    }
  const TerrainModel far = TerrainFromPoints(patches, 20);
  EXPECT_EQ(far.measured, 29);
  EXPECT_NEAR(far.HeightAt(500, 50), 10, 1e-6);
  EXPECT_NEAR(far.HeightAt(1010, 10), 30, 1e-6);
  EXPECT_NEAR(far.HeightAt(10, 10), 10, 1e-6);
  // Too few cells: no model.
  EXPECT_TRUE(TerrainFromPoints({{0, 0, 1}, {1, 1, 1}, {2, 2, 1}}, 20).empty());
  EXPECT_TRUE(TerrainFromPoints({}, 20).empty());
}

TEST(TerrainModel, FromADemInTheLocalFrame) {
  // 10 x 8 cells of 2 m, the top-left corner at (500100, 4200200), heights 300 + col - row; two nodata
  // cells and a NaN.
  Raster dem = Raster::Make(10, 8, CV_32F);
  for (int r = 0; r < 8; ++r)
    for (int c = 0; c < 10; ++c) dem.bands[0].at<float>(r, c) = float(300 + c - r);
  dem.bands[0].at<float>(3, 4) = -9999.f;
  dem.bands[0].at<float>(5, 6) = -9999.f;
  dem.bands[0].at<float>(6, 1) = std::numeric_limits<float>::quiet_NaN();
  dem.nodata = {-9999.0};
  dem.geo_transform = GeoTransform::NorthUp(500100, 4200200, 2);
  const Eigen::Vector3d origin(500000, 4200000, 250);
  const TerrainModel t = TerrainFromRaster(dem, origin, "dem.tif");
  EXPECT_EQ(t.measured, 77);
  // Cell (2, 1)'s centre: CRS (500105, 4200197), local (105, 197), height 301 - 250.
  EXPECT_NEAR(t.HeightAt(105, 197), 51, 1e-4);
  // A nodata cell takes its neighbours' mean: on this plane, its own height.
  EXPECT_NEAR(t.HeightAt(100 + 9, 200 - 7), 300 + 4 - 3 - 250, 1e-4);
  // On 5 m cells: the median of the 2 m cells whose centres fall in each (a plane stays a plane, to
  // within the fine cells' spread about the coarse centre).
  const TerrainModel coarse = CoarsenTerrain(t, 5);
  EXPECT_EQ(coarse.cell, 5);
  EXPECT_EQ(coarse.cols, 4);  // x from 100 to 120 local: cells from 100
  EXPECT_EQ(coarse.rows, 4);  // y from 184 to 200: cells from 200 down to 180
  EXPECT_NEAR(coarse.HeightAt(107.5, 192.5), t.HeightAt(107.5, 192.5), 1.0);
  Raster tilted = dem;
  tilted.geo_transform->gt[2] = 0.1;
  EXPECT_THROW(TerrainFromRaster(tilted, origin, "dem.tif"), InvalidOption);
  Raster bare = dem;
  bare.geo_transform.reset();
  try {
    TerrainFromRaster(bare, origin, "dem.tif");
    ADD_FAILURE() << "accepted";
  } catch (const InvalidOption& e) {
    EXPECT_NE(std::string(e.what()).find("dem.tif"), std::string::npos) << e.what();
  }
}

TEST(GroundFeatures, SiftKeypointsSitOnTheirFeaturesToATenthOfAPixel) {
  // Bright Gaussian blobs at random sub-pixel centres (pixel centres at integers, OpenCV's convention):
  // the strongest keypoint on each must be unbiased (raw OpenCV 4.6 SIFT: +0.25 px in x and y).
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(0, 1);
  GroundFeatureOptions options;
  double sx = 0, sy = 0;
  int n = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const double cx = 50 + 60 * u(rng), cy = 50 + 60 * u(rng), sigma = 1.5 + 3 * u(rng);
    cv::Mat image(160, 160, CV_8U);
    for (int r = 0; r < image.rows; ++r)
      for (int c = 0; c < image.cols; ++c)
        image.at<std::uint8_t>(r, c) = cv::saturate_cast<std::uint8_t>(50 + 150 * std::exp(-((c - cx) * (c - cx) + (r - cy) * (r - cy)) / (2 * sigma * sigma)));
    cv::Mat descriptors;
    const std::vector<cv::KeyPoint> keypoints = DetectSift(image, cv::Mat(), options, &descriptors);
    ASSERT_EQ(descriptors.rows, int(keypoints.size()));
    const cv::KeyPoint* best = nullptr;
    for (const cv::KeyPoint& k : keypoints)
      if (std::hypot(k.pt.x - cx, k.pt.y - cy) < 2 && (!best || k.response > best->response)) best = &k;
    if (!best) continue;
    sx += best->pt.x - cx, sy += best->pt.y - cy, ++n;
  }
  ASSERT_GE(n, 30);
  EXPECT_NEAR(sx / n, 0.0, 0.05);
  EXPECT_NEAR(sy / n, 0.0, 0.05);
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

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <nlohmann/json.hpp>

#include "wami/core/error.h"
#include "wami/core/testing.h"
#include "wami/detect/baseline2d.h"
#include "wami/detect/change.h"
#include "wami/detect/detect.h"
#include "wami/texture/texel_stats.h"
#include "wami/texture/test_scene.h"
#include "wami/texture/texture_model.h"

namespace wami {
namespace {

using testing::Collection;

// An orbit arc 2 deg a frame around a 60 m tower; a vehicle drives east 6 m a frame. The model learns
// from frames 0-11; frame 12 is searched.
struct Stare {
  Collection col{60.0f, 13, 2.0, 400.0f};  // ground beyond every frame's edges
  static Eigen::Vector2f Vehicle(int k) { return {-60.0f + 6.0f * k, 45.0f}; }
  cv::Mat Frame(int k) const {
    const Eigen::Vector2f v = Vehicle(k);
    return col.Frame(k, 100 + std::uint32_t(k), &v);
  }
};

double PixelDistance(const Detection& d, const Collection& col, int k, const Eigen::Vector2f& ground) {
  const auto px = col.camera.Project(col.poses[k] * Eigen::Vector3d(ground.x(), ground.y(), 0.0));
  return px ? std::hypot(d.u - px->x(), d.v - px->y()) : 1e9;
}

bool NearTower(const Detection& d) { return std::max(std::abs(d.world.x()), std::abs(d.world.y())) < 5 + 25; }

TEST(Detect, TheModelFindsTheVehicleWhereTheTowerFoolsThe2dBaseline) {
  const Stare s;
  tbb::task_arena arena(2);
  TextureModel model(s.col.scene.v, s.col.scene.f, 0.9, 64);
  for (int k = 0; k < 12; ++k) model.AddFrame(k, s.Frame(k), s.col.grid, s.col.poses[k], s.col.rays, {}, arena);
  const TexelStats stats = model.Stats(8, arena);
  const RayScene model_rays(model.vertices(), model.faces());
  const cv::Mat frame = s.Frame(12);
  const RenderedView view = RenderPerspective(model_rays, {&model.atlas(), &stats}, s.col.grid, s.col.poses[12], {true, false, true}, arena);
  cv::Mat grey;
  frame.convertTo(grey, CV_32F);
  const ModelChange change = ChangeAgainstModel(grey, view, {});
  ASSERT_TRUE(change.normalised);
  EXPECT_NEAR(change.gain, s.col.gains[12] / s.col.gains[0], 0.03);
  BlobStats stats3d;
  BlobOptions per_frame;  // the per-frame detector alone, before tracking confirms movers, at a low threshold
  per_frame.threshold = 10;
  const std::vector<Detection> dets3d = ExtractBlobs(change.z, view.range, s.col.grid, s.col.poses[12], 0.0, per_frame, 12, &stats3d);
  int hits = 0, near_tower = 0;
  for (const Detection& d : dets3d) {
    if (PixelDistance(d, s.col, 12, Stare::Vehicle(12)) < 4) {
      ++hits;
      EXPECT_EQ(d.cls, "vehicle");
      EXPECT_NEAR(d.world.x(), Stare::Vehicle(12).x(), 2.0);
      EXPECT_NEAR(d.world.y(), Stare::Vehicle(12).y(), 2.0);
      EXPECT_NEAR(d.world.z(), 0.0, 0.5);
      EXPECT_GT(d.area_m2, 4.0);
      EXPECT_LT(d.area_m2, 16.0);
      EXPECT_TRUE(d.bright);
    } else if (NearTower(d)) {
      ++near_tower;
    }
  }
  EXPECT_EQ(hits, 1);
  std::printf("3d: %zu detections, %d near the tower\n", dets3d.size(), near_tower);

  // The 2D baseline on the same frames: the homographies align the ground, and the tower's parallax
  // between frames shows as change around it.
  Baseline2dOptions bo;
  bo.history_frames = 6;
  Baseline2d baseline(bo);
  Baseline2dFrame b;
  for (int k = 6; k <= 12; ++k) b = baseline.Push(s.Frame(k));
  ASSERT_FALSE(b.z.empty());
  EXPECT_GT(b.inliers, 50);
  BlobStats st2;
  const std::vector<Detection> dets2d = ExtractBlobs(b.z, cv::Mat(), s.col.grid, s.col.poses[12], 0.0, per_frame, 12, &st2);
  int hits2d = 0, near_tower2d = 0;
  for (const Detection& d : dets2d) {
    if (PixelDistance(d, s.col, 12, Stare::Vehicle(12)) < 4) ++hits2d;
    else if (NearTower(d)) ++near_tower2d;
  }
  std::printf("2d: %zu detections (%d on the vehicle), %d near the tower\n", dets2d.size(), hits2d, near_tower2d);
  EXPECT_EQ(hits2d, 1);
  // Measured 2026-12-14: 3D 8 false alarms (2 near the tower), 2D 58 (5 near the tower).
  const int fa3d = int(dets3d.size()) - hits, fa2d = int(dets2d.size()) - hits2d;
  EXPECT_LE(fa3d, 10);
  EXPECT_LT(3 * fa3d, fa2d) << "the 2D baseline's registration cannot hold the tower and its shadow still";
  EXPECT_GT(near_tower2d, near_tower);
}

// A rendered view of rows x cols with the layers detection reads allocated (values to be filled in).
RenderedView ViewToFill(int rows, int cols) {
  RenderedView view;
  view.expected.create(rows, cols, CV_32F), view.spread.create(rows, cols, CV_32F), view.q05.create(rows, cols, CV_32F);
  view.q95.create(rows, cols, CV_32F), view.range.create(rows, cols, CV_32F), view.mask.create(rows, cols, CV_8U);
  return view;
}

// A roof (bright, 100 m away) beside the ground (dark, 130 m) in the top rows; below, a painted edge on
// flat ground (the same grey levels, one range). Column 10 sees part of each side.
TEST(ChangeAgainstModel, AnOcclusionEdgePixelMayMixItsSurfacesAndATextureEdgeMayNot) {
  const int n = 20;
  RenderedView view = ViewToFill(n, n);
  cv::Mat frame(n, n, CV_32F);
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) {
      const bool left = c < 10, occlusion = r < 10;
      const float e = left ? 200.0f : 50.0f;
      view.expected.at<float>(r, c) = e, view.spread.at<float>(r, c) = 2;
      view.q05.at<float>(r, c) = e - 3.3f, view.q95.at<float>(r, c) = e + 3.3f;
      view.range.at<float>(r, c) = occlusion && left ? 100.0f : 130.0f;
      view.mask.at<std::uint8_t>(r, c) = kTexelObserved;
      frame.at<float>(r, c) = c == 10 ? 125.0f : e;
    }
  frame.at<float>(5, 11) = 250;  // a bright mover's pixel beside the edge: brighter than either side
  const ModelChange change = ChangeAgainstModel(frame, view, {});
  ModelChangeOptions off;
  off.depth_edge_m = 0;
  const ModelChange without = ChangeAgainstModel(frame, view, off);
  for (int r = 1; r < n - 1; ++r) {
    SCOPED_TRACE(r);
    EXPECT_GT(std::abs(without.z.at<float>(r, 10)), 20);
    if (r < 9) {
      EXPECT_EQ(change.z.at<float>(r, 10), 0.0f);  // mixed at the occlusion edge: no change
    }
    if (r > 10) {
      EXPECT_GT(std::abs(change.z.at<float>(r, 10)), 20);  // a texture edge is no occlusion
    }
    EXPECT_NEAR(change.z.at<float>(r, 3), 0.0f, 1e-3);
  }
  EXPECT_GT(change.z.at<float>(5, 11), 20);  // beyond both surfaces' grey levels: still a change
  ModelChangeOptions bad;
  bad.depth_edge_m = -1;
  EXPECT_THROW(bad.Check(), InvalidOption);
}

// The definition of ChangeAgainstModel's z, pixel by pixel (no padding, no vectorisation), for the
// test below: the deviation from the closest gain-corrected prediction within +-n px; at an occlusion
// edge (the known ranges within +-n px spread over depth_edge_m) none between the lowest and highest
// prediction; over the texel's tail on that side, at least its spread and the floor, times the gain.
cv::Mat ZByDefinition(const cv::Mat& frame, const RenderedView& view, const ModelChangeOptions& o, double gain, double offset) {
  const int rows = frame.rows, cols = frame.cols, n = o.neighbourhood_px;
  auto predicted = [&](int r, int c) -> std::optional<float> {
    if (r < 0 || c < 0 || r >= rows || c >= cols) return std::nullopt;
    const std::uint8_t m = view.mask.at<std::uint8_t>(r, c);
    if (m != kTexelObserved && m != kTexelFilled && m != kTexelGuessed) return std::nullopt;
    return float(gain) * view.expected.at<float>(r, c) + float(offset);
  };
  cv::Mat z(rows, cols, CV_32F);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const float obs = frame.at<float>(r, c);
      const std::optional<float> centre = predicted(r, c);
      if (!centre) {
        z.at<float>(r, c) = std::numeric_limits<float>::quiet_NaN();
        continue;
      }
      float best = obs - *centre, lo = *centre, hi = *centre;
      float far = -1, near = std::numeric_limits<float>::infinity();
      for (int dr = -n; dr <= n; ++dr)
        for (int dc = -n; dc <= n; ++dc) {
          const int rr = r + dr, cc = c + dc;
          if (rr >= 0 && cc >= 0 && rr < rows && cc < cols && std::isfinite(view.range.at<float>(rr, cc)))
            far = std::max(far, view.range.at<float>(rr, cc)), near = std::min(near, view.range.at<float>(rr, cc));
          const std::optional<float> p = predicted(rr, cc);
          if (!p) continue;
          lo = std::min(lo, *p), hi = std::max(hi, *p);
          if (std::abs(obs - *p) < std::abs(best)) best = obs - *p;
        }
      if (o.depth_edge_m > 0 && n > 0 && far - near > float(o.depth_edge_m) && lo <= obs && obs <= hi) best = 0;
      const float e = view.expected.at<float>(r, c);
      const float tail = best > 0 ? (view.q95.at<float>(r, c) - e) / 1.645f : (e - view.q05.at<float>(r, c)) / 1.645f;
      float sigma = std::max({float(o.spread_floor_grey), view.spread.at<float>(r, c), tail});
      const std::uint8_t m = view.mask.at<std::uint8_t>(r, c);
      sigma *= float(gain) * float(m == kTexelFilled ? o.filled_spread_factor : m == kTexelGuessed ? o.guessed_spread_factor : 1.0);
      z.at<float>(r, c) = best / sigma;
    }
  return z;
}

TEST(ChangeAgainstModel, MatchesItsDefinitionOnRandomViews) {
  // Random predictions, spreads, tails, masks (holes, filled and guessed texels), ranges with steps and NaNs, for
  // neighbourhoods of 1-3 px: the padded, separable, vectorised version gives the definition's z.
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(0, 1);
  for (int n = 0; n <= 3; ++n) {
    SCOPED_TRACE(n);
    const int rows = 61, cols = 67;
    RenderedView view = ViewToFill(rows, cols);
    cv::Mat frame(rows, cols, CV_32F);
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        const float e = 40 + 150 * u(rng);
        const float x = u(rng);
        const std::uint8_t m = x < 0.08f ? kTexelNoSurface : x < 0.16f ? kTexelFilled : x < 0.2f ? kTexelUnknown
                             : x < 0.28f ? kTexelGuessed : kTexelObserved;
        view.mask.at<std::uint8_t>(r, c) = m;
        view.expected.at<float>(r, c) = m == kTexelNoSurface ? std::numeric_limits<float>::quiet_NaN() : e;
        view.spread.at<float>(r, c) = 0.5f + 4 * u(rng);
        view.q05.at<float>(r, c) = e - 8 * u(rng), view.q95.at<float>(r, c) = e + 12 * u(rng);
        // Blocks of two depths (occlusion edges between them), and some pixels off the model.
        view.range.at<float>(r, c) = m == kTexelNoSurface || u(rng) < 0.03f ? std::numeric_limits<float>::quiet_NaN()
                                                                           : ((r / 7 + c / 9) % 2 ? 300.0f : 296.0f) + u(rng);
        frame.at<float>(r, c) = 1.1f * e + 3 + 10 * (u(rng) - 0.5f) + (u(rng) < 0.05f ? 60.0f : 0.0f);
      }
    ModelChangeOptions o;
    o.neighbourhood_px = n;
    o.fit_samples = 1000;
    o.guessed_spread_factor = 1.7;
    const ModelChange change = ChangeAgainstModel(frame, view, o);
    ASSERT_TRUE(change.normalised);
    const cv::Mat want = ZByDefinition(frame, view, o, change.gain, change.offset);
    int compared = 0, zeroed = 0;
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        const float got = change.z.at<float>(r, c), w = want.at<float>(r, c);
        ASSERT_EQ(std::isnan(got), std::isnan(w)) << r << "," << c;
        if (std::isnan(w)) continue;
        ASSERT_NEAR(got, w, 1e-4f * std::max(1.0f, std::abs(w))) << r << "," << c;
        ++compared, zeroed += w == 0;
      }
    EXPECT_GT(compared, rows * cols * 3 / 4);
    if (n > 0) {
      EXPECT_GT(zeroed, 10);  // the occlusion-edge rule was exercised
    }
  }
}

TEST(Detect, BlobsAreSizedAndClassedFromTheGroundSampleDistance) {
  // A nadir camera 1000 m up, f = 1000 px: 1 m per pixel.
  const Camera cam = Camera::Pinhole(200, 200, 1000, 99.5, 99.5);
  const RayGrid rays(cam);
  Eigen::Matrix3d r;
  r << 1, 0, 0, 0, -1, 0, 0, 0, -1;  // looking down, image x east, image y south
  const Rigid3d pose(r, -r * Eigen::Vector3d(0, 0, 1000));
  cv::Mat z(200, 200, CV_32F, cv::Scalar(0));
  z(cv::Rect(50, 50, 5, 2)).setTo(8);    // 10 m^2, 5 m long: a vehicle
  z(cv::Rect(150, 150, 1, 1)).setTo(12);  // 1 m^2: a dismount
  z(cv::Rect(10, 150, 60, 2)).setTo(9);   // 120 m^2: too large
  z(cv::Rect(120, 20, 1, 1)).setTo(3.5);  // one weak pixel: below the score threshold
  cv::Mat range(200, 200, CV_32F);  // the distance to the ground along each pixel's ray
  for (int r = 0; r < 200; ++r)
    for (int c = 0; c < 200; ++c) range.at<float>(r, c) = float(1000 * std::hypot(1.0, (c - 99.5) / 1000, (r - 99.5) / 1000));
  BlobStats stats;
  BlobOptions o;
  o.threshold = 10;
  const std::vector<Detection> d = ExtractBlobs(z, range, rays, pose, 0.0, o, 7, &stats);
  ASSERT_EQ(d.size(), 2u);
  const Detection& vehicle = d[0].cls == "vehicle" ? d[0] : d[1];
  const Detection& dismount = d[0].cls == "vehicle" ? d[1] : d[0];
  EXPECT_EQ(vehicle.cls, "vehicle");
  EXPECT_EQ(dismount.cls, "dismount");
  EXPECT_NEAR(vehicle.area_m2, 10.0, 0.1);
  EXPECT_NEAR(vehicle.length_m, 5.0, 0.3);
  EXPECT_NEAR(vehicle.width_m, 2.0, 0.3);
  EXPECT_NEAR(vehicle.u, 52.0, 1e-6);
  EXPECT_NEAR(vehicle.v, 50.5, 1e-6);
  EXPECT_NEAR(vehicle.score, std::sqrt(10.0) * 8, 1e-4);
  EXPECT_NEAR(vehicle.world.x(), 52.0 - 99.5, 0.01);
  EXPECT_NEAR(vehicle.world.y(), -(50.5 - 99.5), 0.01);
  EXPECT_NEAR(vehicle.world.z(), 0.0, 0.01);
  EXPECT_EQ(dismount.frame, 7);
  EXPECT_EQ(stats.rejected_large, 1);
  // Without a range, the ground plane places them.
  const std::vector<Detection> plane = ExtractBlobs(z, cv::Mat(), rays, pose, 10.0, o, 7);
  ASSERT_EQ(plane.size(), 2u);
  EXPECT_NEAR(plane[0].world.z(), 10.0, 1e-6);
  // Open ground: neither is at an occluding edge. A roof 20 m up whose edge is 2 px from the vehicle's
  // blob (rows 50-51; the roof from row 53 down) puts it at one; the dismount, far from it, is not.
  EXPECT_FALSE(d[0].at_occluder || d[1].at_occluder);
  cv::Mat roofed = range.clone();
  roofed(cv::Rect(40, 53, 30, 20)) -= 20;
  const std::vector<Detection> by_roof = ExtractBlobs(z, roofed, rays, pose, 0.0, o, 7);
  ASSERT_EQ(by_roof.size(), 2u);
  for (const Detection& x : by_roof) EXPECT_EQ(x.at_occluder, x.cls == "vehicle") << x.cls;
  // A step below blobs.occluder_step_m is relief, not an occluder.
  roofed(cv::Rect(40, 53, 30, 20)) += 16;
  for (const Detection& x : ExtractBlobs(z, roofed, rays, pose, 0.0, o, 7)) EXPECT_FALSE(x.at_occluder);
}

// A nadir camera altitude_m above the plane z = 0, f = 2500 px, 200 x 200 px: image x east, image y south.
struct NadirView {
  explicit NadirView(double altitude_m) : pose(Down(), -Down() * Eigen::Vector3d(0, 0, altitude_m)) {}
  static Eigen::Matrix3d Down() {
    Eigen::Matrix3d r;
    r << 1, 0, 0, 0, -1, 0, 0, 0, -1;
    return r;
  }
  Camera cam = Camera::Pinhole(200, 200, 2500, 99.5, 99.5);
  RayGrid rays{cam};
  Rigid3d pose;
};

TEST(GuidedDetection, FindsAFaintCarWhereItsTrackExpectsIt) {
  const NadirView view(1000);  // 0.4 m per pixel
  const RayGrid& rays = view.rays;
  const Rigid3d& pose = view.pose;
  // A dark car 4.4 x 1.6 m (11 x 4 px) heading east, every pixel at z = -2: under the blobs' growth
  // threshold (3), so no blob; its centre pixel (65, 101.5) is at (-13.8, -0.8) on the ground.
  cv::Mat z(200, 200, CV_32F, cv::Scalar(0));
  z(cv::Rect(60, 100, 11, 4)).setTo(-2);
  BlobOptions blobs;
  blobs.threshold = 10;
  EXPECT_TRUE(ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, blobs, 3).empty());
  const Eigen::Vector3d car(-13.8, -0.8, 0);
  const Eigen::Vector2d east(1, 0);
  auto search = [&](const cv::Mat& zz, const Eigen::Vector3d& predicted, double min_snr) {
    return GuidedDetection(zz, cv::Mat(), rays, pose, 0.0, predicted, east, 4.5, 1.8, 1.0, min_snr, 3.0, 3);
  };
  // Predicted 0.5 m behind and 0.3 m aside: the search finds it, its SNR |sum z| / sqrt(n) = 2 x 44 / sqrt(n)
  // over a footprint of about 11 x 5 px.
  const std::optional<Detection> d = search(z, car + Eigen::Vector3d(-0.5, 0.3, 0), 6);
  ASSERT_TRUE(d.has_value());
  EXPECT_NEAR(d->u, 65, 1.0);
  EXPECT_NEAR(d->v, 101.5, 1.0);
  EXPECT_NEAR((d->world - car).head<2>().norm(), 0, 0.5);
  EXPECT_NEAR(d->world.z(), 0, 1e-6);
  EXPECT_GT(d->score, 10);
  EXPECT_LT(d->score, 2 * 44 / std::sqrt(40.0) + 1e-6);
  EXPECT_FALSE(d->bright);
  EXPECT_EQ(d->frame, 3);
  EXPECT_NEAR(d->length_m, 4.5, 1e-9);
  // Not found: a higher SNR asked; a prediction 6 m aside (the car beyond the 1 m search); one off the
  // image; most of the car without a prediction; a strong change there (the blobs' to find); no change.
  EXPECT_FALSE(search(z, car, 20).has_value());
  EXPECT_FALSE(search(z, car + Eigen::Vector3d(0, 6, 0), 6).has_value());
  EXPECT_FALSE(search(z, Eigen::Vector3d(100, 0, 0), 6).has_value());
  cv::Mat hidden = z.clone();
  hidden(cv::Rect(58, 98, 9, 8)).setTo(std::numeric_limits<float>::quiet_NaN());
  EXPECT_FALSE(search(hidden, car, 6).has_value());
  cv::Mat strong(200, 200, CV_32F, cv::Scalar(0));
  strong(cv::Rect(60, 100, 11, 4)).setTo(-8);
  EXPECT_FALSE(search(strong, car, 6).has_value());
  // Unless every pixel counts (as for a walker).
  const std::optional<Detection> all = GuidedDetection(strong, cv::Mat(), rays, pose, 0.0, car, east, 4.5, 1.8, 1.0, 6,
                                                       std::numeric_limits<double>::infinity(), 3);
  ASSERT_TRUE(all.has_value());
  EXPECT_NEAR(all->u, 65, 1.0);
  EXPECT_FALSE(search(cv::Mat(200, 200, CV_32F, cv::Scalar(0)), car, 6).has_value());
}

TEST(ExtractBlobs, SplitsTwoMergedCarsWhereATrackExpectsOne) {
  // 0.36 m per pixel. Two dark cars 12 x 5 px (4.3 x 1.8 m) in a queue along image x, their blobs joined by
  // a faint 3 px bridge (a shadow): one blob 27 px (9.7 m) long.
  const NadirView view(900);
  const RayGrid& rays = view.rays;
  const Rigid3d& pose = view.pose;
  cv::Mat z(200, 200, CV_32F, cv::Scalar(0));
  z(cv::Rect(60, 100, 12, 5)).setTo(-8);
  z(cv::Rect(75, 100, 12, 5)).setTo(-8);
  z(cv::Rect(72, 101, 3, 3)).setTo(-4);
  const auto ground = [&](double u, double v) { return Eigen::Vector2d((u - 99.5) * 0.36, -(v - 99.5) * 0.36); };
  const Eigen::Vector2d front = ground(80.5, 102), back = ground(65.5, 102);
  BlobOptions o;
  const std::vector<Eigen::Vector2d> none, at_front = {front + Eigen::Vector2d(0.5, 0.3)}, at_middle = {ground(73, 102)};
  // No track there, or one that expects the merged blob's middle: one blob.
  ASSERT_EQ(ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, o, 3, nullptr, &none).size(), 1u);
  EXPECT_EQ(ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, o, 3, nullptr, &at_middle).size(), 1u);
  const Detection whole = ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, o, 3)[0];
  EXPECT_GT(whole.length_m, o.split_length_m);
  // A track expecting the front car: the two cars, each at its own centre.
  BlobStats stats;
  std::vector<Detection> cars = ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, o, 3, &stats, &at_front);
  ASSERT_EQ(cars.size(), 2u);
  EXPECT_EQ(stats.split, 1);
  std::sort(cars.begin(), cars.end(), [](const Detection& a, const Detection& b) { return a.u < b.u; });
  EXPECT_LT((cars[0].world.head<2>() - back).norm(), 0.5);
  EXPECT_LT((cars[1].world.head<2>() - front).norm(), 0.5);
  EXPECT_EQ(cars[1].cls, "vehicle");
  EXPECT_LT(cars[1].length_m, 6);
  EXPECT_LT(cars[1].score, whole.score);
  // Off, or a blob shorter than split_length_m: not split.
  BlobOptions off = o;
  off.split_length_m = 0;
  EXPECT_EQ(ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, off, 3, nullptr, &at_front).size(), 1u);
  BlobOptions longer = o;
  longer.split_length_m = 12;
  EXPECT_EQ(ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, longer, 3, nullptr, &at_front).size(), 1u);
}

TEST(FaintDetections, FindAFaintCarThatNoBlobHoldsAndNothingOnAnEvenlyOffsetRoad) {
  const NadirView view(900);  // 0.36 m per pixel, so the 2 m box reaches 3 px either side (7 px)
  const RayGrid& rays = view.rays;
  const Rigid3d& pose = view.pose;
  // A dark car 4.3 x 1.8 m (12 x 5 px), every pixel at z = -2 (no blob), on a road whose every pixel is
  // at z = -1.2 against the model (a region's shared offset, not a change: without the wide box's mean taken
  // off, the whole road would sum to an SNR of 8.4).
  cv::Mat z(200, 200, CV_32F, cv::Scalar(0));
  z(cv::Rect(0, 80, 200, 40)).setTo(-1.2);
  z(cv::Rect(60, 100, 12, 5)).setTo(-2.9);  // the car: 1.7 below the road
  BlobOptions o;
  o.threshold = 10;
  EXPECT_TRUE(ExtractBlobs(z, cv::Mat(), rays, pose, 0.0, o, 3).empty());
  const std::vector<Detection> found = FaintDetections(z, cv::Mat(), rays, pose, 0.0, o, {}, 3);
  ASSERT_EQ(found.size(), 1u);  // the road's edges and body, evenly offset, give nothing
  const Detection& d = found[0];
  EXPECT_NEAR(d.u, 65.5, 1.01);
  EXPECT_NEAR(d.v, 102, 1.01);
  EXPECT_TRUE(d.faint && d.weak);
  EXPECT_FALSE(d.bright);
  EXPECT_EQ(d.cls, "vehicle");
  EXPECT_EQ(d.frame, 3);
  EXPECT_EQ(d.pixels, 49);
  // Its SNR: the box holds 7 x 5 of the car's pixels, 1.7 below the road, over sqrt(49): 8.5, and more as the
  // wide box about it, reaching beyond the road, is brighter than the road (10.8).
  EXPECT_GT(d.score, 9.5);
  EXPECT_LT(d.score, 12);
  EXPECT_NEAR(d.world.z(), 0, 1e-6);
  EXPECT_NEAR(d.area_m2, 4, 1e-9);
  // Not found: a higher SNR asked; the filter off; a blob (or a guided detection) within suppress_radius_m;
  // most of the box unpredicted.
  BlobOptions strict = o;
  strict.faint_snr = 12;
  EXPECT_TRUE(FaintDetections(z, cv::Mat(), rays, pose, 0.0, strict, {}, 3).empty());
  BlobOptions off = o;
  off.faint_snr = 0;
  EXPECT_TRUE(FaintDetections(z, cv::Mat(), rays, pose, 0.0, off, {}, 3).empty());
  Detection blob = d;
  blob.world += Eigen::Vector3d(1.5, 0, 0);  // the car's own blob, or its shadow's
  EXPECT_TRUE(FaintDetections(z, cv::Mat(), rays, pose, 0.0, o, {blob}, 3).empty());
  // A blob weaker than a car's track could take (a dismount's, under a lower dismount threshold) holds no car.
  blob.score = 6;
  EXPECT_EQ(FaintDetections(z, cv::Mat(), rays, pose, 0.0, o, {blob}, 3, 10.0).size(), 1u);
  EXPECT_TRUE(FaintDetections(z, cv::Mat(), rays, pose, 0.0, o, {blob}, 3, 6.0).empty());
  blob.world += Eigen::Vector3d(5, 0, 0);  // 6.5 m away: another target
  EXPECT_EQ(FaintDetections(z, cv::Mat(), rays, pose, 0.0, o, {blob}, 3).size(), 1u);
  cv::Mat hidden = z.clone();
  hidden(cv::Rect(50, 90, 30, 25)).setTo(std::numeric_limits<float>::quiet_NaN());
  EXPECT_TRUE(FaintDetections(hidden, cv::Mat(), rays, pose, 0.0, o, {}, 3).empty());
  // A strong change counts only up to the growth threshold: the blob it makes holds it.
  cv::Mat strong(200, 200, CV_32F, cv::Scalar(0));
  strong(cv::Rect(60, 100, 12, 5)).setTo(-30);
  const std::vector<Detection> blobs = ExtractBlobs(strong, cv::Mat(), rays, pose, 0.0, o, 3);
  ASSERT_EQ(blobs.size(), 1u);
  const std::vector<Detection> capped = FaintDetections(strong, cv::Mat(), rays, pose, 0.0, o, {}, 3);
  ASSERT_EQ(capped.size(), 1u);
  EXPECT_LT(capped[0].score, 3 * 35 / 7.0 + 1e-3);
  EXPECT_TRUE(FaintDetections(strong, cv::Mat(), rays, pose, 0.0, o, blobs, 3).empty());
}

TEST(StructureShaftPixels, AreThoseThatSeeTheShaftBeforeTheModel) {
  // 45 deg down from 1131 m onto flat ground: a stack 5 m across and 100 m tall at the origin, which the
  // model (the ground's range) lacks, covers about 5 / 1131 x 2000 = 9 px by 100 cos 45 / 1131 x 2000 = 125.
  const Camera cam = Camera::Pinhole(400, 400, 2000, 199.5, 199.5);
  const RayGrid rays(cam);
  const Eigen::Vector3d eye(-800, 0, 800);
  const Rigid3d pose = testing::LookingAt(eye, Eigen::Vector3d::Zero());
  const Eigen::Matrix3d world_from_cam = pose.RotationMatrix().transpose();
  cv::Mat range(400, 400, CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  for (int r = 0; r < 400; ++r)
    for (int c = 0; c < 400; ++c) {
      const Eigen::Vector3d d = world_from_cam * rays.PixelCentreDirection(c, r).cast<double>();
      if (d.z() < 0) range.at<float>(r, c) = float(-eye.z() / d.z() * d.norm());
    }
  const auto pixel = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector2d px = *cam.Project(pose * p);
    return cv::Point(int(std::floor(px.x())), int(std::floor(px.y())));
  };
  const StructureShaft shaft{Eigen::Vector2d::Zero(), -30, 100, 2.5};
  const cv::Mat shown = StructureShaftPixels({shaft}, rays, pose, range);
  ASSERT_EQ(shown.type(), CV_8U);
  const int n = cv::countNonZero(shown);
  EXPECT_GT(n, 900);
  EXPECT_LT(n, 1500);
  const auto on = [&](const cv::Mat& m, const Eigen::Vector3d& p) { return m.at<std::uint8_t>(pixel(p)) != 0; };
  EXPECT_TRUE(on(shown, {0, 0, 50}));
  EXPECT_TRUE(on(shown, {0, 0, 5}));
  EXPECT_TRUE(on(shown, {-2.4, 0, 99}));  // its top, seen from above
  EXPECT_FALSE(on(shown, {0, 0, 110}));   // above it: the ground behind
  EXPECT_FALSE(on(shown, {0, 8, 50}));    // beside it
  EXPECT_FALSE(on(shown, {-10, 0, 0}));   // the ground in front of its foot
  // A surface of the model in front of the shaft hides it.
  const cv::Point mid = pixel({0, 0, 50});
  range.at<float>(mid) = 900;
  const cv::Mat hidden = StructureShaftPixels({shaft}, rays, pose, range);
  EXPECT_EQ(cv::countNonZero(hidden), n - 1);
  EXPECT_EQ(hidden.at<std::uint8_t>(mid), 0);
  // No shaft, or one of no width: nothing.
  EXPECT_EQ(cv::countNonZero(StructureShaftPixels({}, rays, pose, range)), 0);
  EXPECT_EQ(cv::countNonZero(StructureShaftPixels({{Eigen::Vector2d::Zero(), -30, 100, 0}}, rays, pose, range)), 0);
}

TEST(StructureShaftPixels, HoldTheChangeOfATowerTheModelLacksAndNotTheVehicle) {
  // The stare's 60 m tower (10 x 10 m) is missing from the model: its ground is learned from an orbit of
  // 24 frames, each of which shows the tower over other ground, and is rendered where the tower stands in
  // the stare's frame 12.
  const Stare s;
  tbb::task_arena arena(2);
  const testing::Scene flat(0.0f, 400.0f, 4.0f);
  const RayScene flat_rays(flat.v, flat.f);
  const testing::Collection orbit(60.0f, 24, 15.0, 400.0f);
  TextureModel model(flat.v, flat.f, 0.9, 64);
  for (int k = 0; k < 24; ++k) model.AddFrame(k, orbit.Frame(k, 300 + std::uint32_t(k)), orbit.grid, orbit.poses[k], flat_rays, {}, arena);
  const TexelStats stats = model.Stats(8, arena);
  const RayScene model_rays(model.vertices(), model.faces());
  const RenderedView view = RenderPerspective(model_rays, {&model.atlas(), &stats}, s.col.grid, s.col.poses[12], {true, false, true}, arena);
  cv::Mat grey;
  s.Frame(12).convertTo(grey, CV_32F);
  ModelChange change = ChangeAgainstModel(grey, view, {});
  // Strong changes on the ground the tower can lie over in this view (its top 51 m behind it), and
  // whether the vehicle is still found.
  const Eigen::Matrix3d world_from_cam = s.col.poses[12].RotationMatrix().transpose();
  const Eigen::Vector3d eye = s.col.poses[12].Inverse().translation;
  const auto strong = [&](const cv::Mat& z, const cv::Mat& shaft) {
    int n = 0;
    for (int r = 0; r < z.rows; ++r)
      for (int c = 0; c < z.cols; ++c) {
        const Eigen::Vector3d dir = (world_from_cam * s.col.grid.PixelCentreDirection(c, r).cast<double>()).normalized();
        const Eigen::Vector3d p = eye + double(view.range.at<float>(r, c)) * dir;
        n += std::abs(z.at<float>(r, c)) > 6 && p.head<2>().norm() < 70 && (p.head<2>() - Stare::Vehicle(12).cast<double>()).norm() > 8 &&
             (shaft.empty() || shaft.at<std::uint8_t>(r, c) == 0);
      }
    return n;
  };
  const int before = strong(change.z, cv::Mat());
  const StructureShaft tower{Eigen::Vector2d::Zero(), -30, 65, 8.0};  // 7.1 m to its corners
  const cv::Mat shaft = StructureShaftPixels({tower}, s.col.grid, s.col.poses[12], view.range);
  EXPECT_GT(cv::countNonZero(shaft), 1000);
  const int outside = strong(change.z, shaft);
  std::printf("pixels of |z| > 6 where the tower can stand in the view: %d, outside its shaft %d\n", before, outside);
  EXPECT_GT(before, 200) << "the tower shows as change where the model renders ground";  // 320 (2026-12-24)
  EXPECT_LE(outside, before / 50);  // 0
  // The vehicle (on open ground in front) is outside it.
  const Eigen::Vector2d px = *s.col.camera.Project(s.col.poses[12] * Eigen::Vector3d(Stare::Vehicle(12).x(), Stare::Vehicle(12).y(), 0));
  EXPECT_EQ(shaft.at<std::uint8_t>(int(px.y()), int(px.x())), 0);
}

TEST(OverlayPicture, CrosshairsTheDetectionsAndOutlinesTheStructuresTheModelLacks) {
  const cv::Mat frame(100, 120, CV_8U, cv::Scalar(90));
  Detection d;
  d.u = 30, d.v = 40, d.cls = "vehicle";
  cv::Mat structure_px = cv::Mat::zeros(frame.size(), CV_8U);
  structure_px(cv::Rect(70, 20, 20, 50)).setTo(255);
  const cv::Mat plain = OverlayPicture(frame, {d});
  const cv::Mat out = OverlayPicture(frame, {d}, structure_px);
  ASSERT_EQ(out.type(), CV_8UC3);
  const auto is = [](const cv::Vec3b& p, int b, int g, int r) { return p[0] == b && p[1] == g && p[2] == r; };
  EXPECT_TRUE(is(out.at<cv::Vec3b>(40, 30 + 8), 0, 0, 255));    // the crosshair's arm, red
  EXPECT_TRUE(is(out.at<cv::Vec3b>(40, 30), 90, 90, 90));       // its centre left clear
  EXPECT_TRUE(is(out.at<cv::Vec3b>(20, 80), 0, 255, 255));      // the structure's outline, yellow
  EXPECT_TRUE(is(out.at<cv::Vec3b>(45, 80), 90, 90, 90));       // its inside untouched
  EXPECT_TRUE(is(plain.at<cv::Vec3b>(20, 80), 90, 90, 90));     // none given: no outline
}

TEST(StationaryFilter, DropsWhatStoodAtTheSamePlaceAWhileAgo) {
  auto at = [](double x, double y) {
    Detection d;
    d.world = Eigen::Vector3d(x, y, 5);
    return d;
  };
  StationaryFilter filter(2.0, 1.0);
  std::vector<Detection> f0 = {at(0, 0), at(50, 50)};
  EXPECT_EQ(filter.Apply(0.0, &f0), 0);  // nothing to compare with yet
  EXPECT_EQ(f0.size(), 2u);
  std::vector<Detection> f1 = {at(0.3, 0), at(10, 0)};
  EXPECT_EQ(filter.Apply(1.0, &f1), 0);  // only 1 s later: not looked at
  EXPECT_EQ(f1.size(), 2u);
  // 2.5 s after frame 0: the car at (0, 0) has not moved (0.4 m), the one at (50, 50) has gone, a mover
  // 3 m away from where something was is new.
  std::vector<Detection> f2 = {at(0.4, 0), at(53, 50)};
  EXPECT_EQ(filter.Apply(2.5, &f2), 1);
  ASSERT_EQ(f2.size(), 1u);
  EXPECT_EQ(f2[0].world.x(), 53);
  // Compared with the latest frame old enough (frame 1 at 1 s), whose detections it kept whole.
  std::vector<Detection> f3 = {at(10.2, 0.1), at(0.35, 0)};
  EXPECT_EQ(filter.Apply(3.2, &f3), 2);
  EXPECT_TRUE(f3.empty());
}

TEST(Detections, CsvComesBackAsWritten) {
  ::wami::testing::TempDir dir;
  Dataset ds;
  ds.crs = "EPSG:32617";
  ds.origin = Eigen::Vector3d(329000, 4425000, 200);
  DetectResult r;
  Detection a;
  a.frame = 17, a.u = 100.25, a.v = 50.5, a.score = 9.5, a.cls = "vehicle", a.world = {12.5, -3.25, 1.5};
  a.area_m2 = 8.5, a.length_m = 4.25, a.width_m = 2.0, a.bright = false;
  a.track = 7, a.for_track = 7;  // a guided detection of track 7
  Detection b = a;
  b.frame = 18, b.cls = "dismount", b.bright = true, b.track = -1, b.for_track = -1, b.interpolated = true, b.faint = true;
  r.detections = {a, b};
  Track t;
  t.id = 7, t.cls = "vehicle", t.frames = {16, 17}, t.points = {{10.5, -3.25, 1.5}, {12.5, -3.25, 1.5}}, t.times_s = {1, 1.5};
  t.speed_mps = 4, t.heading_deg = 90, t.mean_score = 9.5;
  r.tracks = {t};
  UnmodelledStructure stack;
  stack.at = {-100, 50}, stack.features = 3, stack.min_height_m = 30, stack.max_height_m = 90;
  r.structures = {stack};
  WriteDetections(dir.path(), ds, r);
  const std::vector<Detection> back = ReadDetectionsCsv(dir / "detections.csv", ds.origin);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].frame, 17);
  EXPECT_DOUBLE_EQ(back[0].u, 100.25);
  EXPECT_EQ(back[0].cls, "vehicle");
  EXPECT_FALSE(back[0].bright);
  EXPECT_TRUE(back[1].bright);
  EXPECT_LT((back[0].world - a.world).norm(), 1e-3);
  EXPECT_DOUBLE_EQ(back[0].length_m, 4.25);
  EXPECT_EQ(back[0].track, 7);
  EXPECT_EQ(back[1].track, -1);
  EXPECT_FALSE(back[0].interpolated);
  EXPECT_TRUE(back[1].interpolated);
  EXPECT_EQ(back[0].for_track, 7);  // guided: its track's
  EXPECT_EQ(back[1].for_track, -1);
  EXPECT_FALSE(back[0].faint);
  EXPECT_TRUE(back[1].faint);
  const auto points = nlohmann::json::parse(::wami::testing::ReadBytes(dir / "detections.geojson"));
  ASSERT_EQ(points["features"].size(), 2u);
  EXPECT_EQ(points["features"][0]["properties"]["guided"], true);
  EXPECT_EQ(points["features"][1]["properties"]["guided"], false);
  EXPECT_EQ(points["features"][0]["properties"]["faint"], false);
  EXPECT_EQ(points["features"][1]["properties"]["faint"], true);
  // One LineString per track, in WGS84 near the dataset, with its properties.
  const auto tracks = nlohmann::json::parse(::wami::testing::ReadBytes(dir / "tracks.geojson"));
  ASSERT_EQ(tracks["features"].size(), 1u);
  const auto& line = tracks["features"][0];
  EXPECT_EQ(line["geometry"]["type"], "LineString");
  ASSERT_EQ(line["geometry"]["coordinates"].size(), 2u);
  EXPECT_NEAR(line["geometry"]["coordinates"][0][1].get<double>(), 39.97, 0.05);
  EXPECT_GT(line["geometry"]["coordinates"][1][0].get<double>(), line["geometry"]["coordinates"][0][0].get<double>());  // east
  EXPECT_EQ(line["properties"]["id"], 7);
  EXPECT_EQ(line["properties"]["first_frame"], 16);
  EXPECT_EQ(line["properties"]["last_frame"], 17);
  EXPECT_EQ(line["properties"]["detections"], 2);
  // One Point per unmodelled structure, in WGS84 and the dataset's CRS.
  const auto structures = nlohmann::json::parse(::wami::testing::ReadBytes(dir / "structures.geojson"));
  ASSERT_EQ(structures["features"].size(), 1u);
  const auto& st = structures["features"][0];
  EXPECT_EQ(st["geometry"]["type"], "Point");
  EXPECT_LT(st["geometry"]["coordinates"][0].get<double>(), line["geometry"]["coordinates"][0][0].get<double>());  // west of the track
  EXPECT_DOUBLE_EQ(st["properties"]["x"].get<double>(), 328900);
  EXPECT_DOUBLE_EQ(st["properties"]["y"].get<double>(), 4425050);
  EXPECT_EQ(st["properties"]["features"], 3);
  EXPECT_EQ(st["properties"]["max_height_m"], 90);
  // They read back as written (what --structures reads), and anything else is refused naming the file.
  const std::vector<UnmodelledStructure> known = ReadStructuresGeoJson(dir / "structures.geojson", ds);
  ASSERT_EQ(known.size(), 1u);
  EXPECT_LT((known[0].at - stack.at).norm(), 1e-9);
  EXPECT_EQ(known[0].features, 3);
  EXPECT_DOUBLE_EQ(known[0].min_height_m, 30);
  const auto refused = [&](const std::string& text) {
    ::wami::testing::WriteBytes(dir / "bad.geojson", text);
    try {
      ReadStructuresGeoJson(dir / "bad.geojson", ds);
    } catch (const FileError& e) {
      return std::string(e.what()).find("bad.geojson") != std::string::npos;
    }
    return false;
  };
  EXPECT_TRUE(refused("{"));
  EXPECT_TRUE(refused(R"({"type": "Feature"})"));
  EXPECT_TRUE(refused(R"({"type": "FeatureCollection", "features": [{"properties": {"x": 1, "y": 2}}]})"));
  EXPECT_TRUE(refused(R"({"type": "FeatureCollection", "features": [{"properties": {"x": "1", "y": 2, "features": 3, "min_height_m": 1, "max_height_m": 2}}]})"));
  EXPECT_THROW(ReadStructuresGeoJson(dir / "tracks.geojson", ds), FileError);  // another layer
  EXPECT_THROW(ReadStructuresGeoJson(dir / "missing.geojson", ds), FileError);
  // Written for another CRS: the same file read for a dataset in UTM zone 16 is refused.
  Dataset other = ds;
  other.crs = "EPSG:32616";
  EXPECT_THROW(ReadStructuresGeoJson(dir / "structures.geojson", other), FileError);
  // Without its Point, or its properties, it is refused.
  EXPECT_TRUE(refused(R"({"type": "FeatureCollection", "features": [{"properties": {"x": 328900, "y": 4425050, "features": 3, "min_height_m": 1, "max_height_m": 2}}]})"));
  // Files written before the faint column (18 columns), the guided one (17), the interpolated one (16) and tracking (15)
  // still read.
  const auto without_last = [](const std::string& rows) {
    std::string out;
    for (std::size_t p = 0; p < rows.size();) {
      const std::size_t e = rows.find('\n', p);
      const std::string l = rows.substr(p, e - p);
      out += l.substr(0, l.rfind(',')) + "\n";
      p = e + 1;
    }
    return out;
  };
  const std::string before_faint = without_last(::wami::testing::ReadBytes(dir / "detections.csv"));
  ::wami::testing::WriteBytes(dir / "old18.csv", before_faint);
  const std::vector<Detection> unfaint = ReadDetectionsCsv(dir / "old18.csv", ds.origin);
  ASSERT_EQ(unfaint.size(), 2u);
  EXPECT_EQ(unfaint[0].for_track, 7);
  EXPECT_FALSE(unfaint[1].faint);
  const std::string before_guided = without_last(before_faint);
  ::wami::testing::WriteBytes(dir / "old17.csv", before_guided);
  const std::vector<Detection> unguided = ReadDetectionsCsv(dir / "old17.csv", ds.origin);
  ASSERT_EQ(unguided.size(), 2u);
  EXPECT_TRUE(unguided[1].interpolated);
  EXPECT_EQ(unguided[0].for_track, -1);
  const std::string before_interpolation = without_last(before_guided);
  ::wami::testing::WriteBytes(dir / "old16.csv", before_interpolation);
  const std::vector<Detection> tracked_only = ReadDetectionsCsv(dir / "old16.csv", ds.origin);
  ASSERT_EQ(tracked_only.size(), 2u);
  EXPECT_EQ(tracked_only[0].track, 7);
  EXPECT_FALSE(tracked_only[1].interpolated);
  ::wami::testing::WriteBytes(dir / "old.csv", without_last(before_interpolation));
  const std::vector<Detection> before_tracking = ReadDetectionsCsv(dir / "old.csv", ds.origin);
  ASSERT_EQ(before_tracking.size(), 2u);
  EXPECT_EQ(before_tracking[0].track, -1);
  EXPECT_EQ(before_tracking[0].frame, 17);
  ::wami::testing::WriteBytes(dir / "bad.csv", "frame,u,v\n1,2,3\n");
  EXPECT_THROW(ReadDetectionsCsv(dir / "bad.csv", ds.origin), FileError);
  std::string text = ::wami::testing::ReadBytes(dir / "detections.csv");
  ::wami::testing::WriteBytes(dir / "short.csv", text + "19,1,2\n");
  try {
    ReadDetectionsCsv(dir / "short.csv", ds.origin);
    ADD_FAILURE() << "a short row was accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("row 4"), std::string::npos) << e.what();
  }
}

// A car at 12 m/s seen every 4 s moves 48 m between frames, beyond what the tracker's gates can follow:
// such frames are not tracked, every detection is reported, and the caller is told why.
TEST(ConfirmMovers, FramesTooFarApartAreNotTracked) {
  DetectOptions o;
  std::string warning;
  EXPECT_TRUE(TrackingForFrameTimes(o, {0, 0.5, 1.0, 1.5}, &warning).track.enabled);
  EXPECT_TRUE(warning.empty());
  EXPECT_FALSE(TrackingForFrameTimes(o, {8, 0, 4, 12}, &warning).track.enabled);
  EXPECT_NE(warning.find("4.00 s apart"), std::string::npos) << warning;
  EXPECT_NE(warning.find("track.max_frame_interval_s"), std::string::npos) << warning;
  o.track.max_frame_interval_s = 5;
  EXPECT_TRUE(TrackingForFrameTimes(o, {0, 4, 8, 12}, nullptr).track.enabled);
  // The batch form follows the same rule: one car every 4 s along a line, and a lone blob (blobs that
  // score above blobs.threshold).
  std::vector<Detection> candidates;
  std::map<std::int64_t, double> times;
  for (int k = 0; k < 8; ++k) {
    Detection d;
    d.frame = k, d.cls = "vehicle", d.length_m = 4.5, d.score = 40;
    d.world = Eigen::Vector3d(48.0 * k, 0, 0);
    candidates.push_back(d);
    times[k] = 4.0 * k;
  }
  Detection lone;
  lone.frame = 3, lone.cls = "vehicle", lone.world = Eigen::Vector3d(0, 500, 0), lone.score = 40;
  candidates.push_back(lone);
  EXPECT_EQ(ConfirmMovers(DetectOptions{}, candidates, times).size(), candidates.size());
  // Untracked, a change that stays within the ground a min_speed_mps mover covers between two frames
  // (0.5 m/s x 4 s = 2 m) is stationary: a parked car's blob, 0.5 m off, is reported on its first frame
  // only, unless the test is off; the car and the lone blob are reported as before.
  EXPECT_NE(warning.find("within 2.0 m of one in the previous frame"), std::string::npos) << warning;
  std::vector<Detection> with_parked = candidates;
  for (int k = 0; k < 8; ++k) {
    Detection p;
    p.frame = k, p.cls = "vehicle", p.world = Eigen::Vector3d(100 + (k % 2 ? 0.5 : 0.0), 100, 0), p.score = 40;
    with_parked.push_back(p);
  }
  const auto parked_reports = [](const std::vector<Detection>& r) {
    return std::count_if(r.begin(), r.end(), [](const Detection& d) { return d.world.y() == 100; });
  };
  const std::vector<Detection> untracked = ConfirmMovers(DetectOptions{}, with_parked, times);
  EXPECT_EQ(parked_reports(untracked), 1);
  EXPECT_EQ(untracked.size(), candidates.size() + 1);
  DetectOptions every;
  every.stationary_when_untracked = false;
  EXPECT_EQ(parked_reports(ConfirmMovers(every, with_parked, times)), 8);
  // At 0.5 s the same car (6 m a frame) is tracked and the lone blob is not reported.
  for (auto& [k, t] : times) t = 0.5 * double(k);
  for (int k = 0; k < 8; ++k) candidates[std::size_t(k)].world.x() = 6.0 * k;
  const std::vector<Detection> tracked = ConfirmMovers(DetectOptions{}, candidates, times);
  EXPECT_EQ(tracked.size(), 8u);
  for (const Detection& d : tracked) EXPECT_LT(d.world.y(), 1.0);
}

TEST(ChooseModelForView, TakesTheModelLearnedMostFromTheFramesDirection) {
  // An all-round orbit (60 frames, 6 deg apart), a pass looking from the north (41 frames, -40..40 deg) and
  // one from the east (50..130 deg).
  std::vector<double> orbit, north, east;
  for (int k = 0; k < 60; ++k) orbit.push_back(std::remainder(6.0 * k, 360.0));
  for (int a = -40; a <= 40; a += 2) north.push_back(a), east.push_back(a + 90);
  const std::vector<std::vector<double>> models = {orbit, north, east};
  ModelChoiceOptions o;  // 45 deg, 30 frames
  EXPECT_EQ(ChooseModelForView(models, 0, o), 1u);
  EXPECT_EQ(ChooseModelForView(models, 350, o), 1u);  // azimuths wrap
  EXPECT_EQ(ChooseModelForView(models, 95, o), 2u);
  EXPECT_EQ(ChooseModelForView(models, -95, o), 0u);  // neither pass saw the west: the orbit has the most
  // At 45 deg each pass has 21 frames within 45 deg, too few to be the direction's own: the most wins,
  // the first of a tie.
  EXPECT_EQ(ChooseModelForView(models, 45, o), 1u);
  o.min_view_frames = 20;
  EXPECT_EQ(ChooseModelForView(models, 180, o), 0u);  // the orbit's 15 frames: none qualifies, it has the most
  o.min_view_frames = 10;
  EXPECT_EQ(ChooseModelForView(models, 180, o), 0u);  // now the orbit qualifies alone
  // A model saved before view azimuths were kept (NaN) is chosen only when no model saw the direction.
  const std::vector<std::vector<double>> with_old = {std::vector<double>(80, std::nan("")), north};
  EXPECT_EQ(ChooseModelForView(with_old, 0, ModelChoiceOptions{}), 1u);
  EXPECT_EQ(ChooseModelForView(with_old, 180, ModelChoiceOptions{}), 0u);
}

TEST(ModelsToDrop, AreTheLeastRecentlyChosenBeyondTheLimitAndNoneWhileLearning) {
  const std::vector<bool> held = {true, false, true, true};
  const std::vector<std::int64_t> last = {7, 9, 3, 5};
  EXPECT_EQ(ModelsToDrop(held, last, 1, false), (std::vector<std::size_t>{2, 3, 0}));
  EXPECT_EQ(ModelsToDrop(held, last, 2, false), (std::vector<std::size_t>{2, 3}));
  EXPECT_EQ(ModelsToDrop(held, last, 3, false), (std::vector<std::size_t>{2}));
  EXPECT_TRUE(ModelsToDrop(held, last, 4, false).empty());
  EXPECT_TRUE(ModelsToDrop(held, last, 1, true).empty());
  EXPECT_TRUE(ModelsToDrop(std::vector<bool>(4, false), last, 1, false).empty());
}

TEST(TextureModelFiles, AreTheModelThenItsViewSectorsInOrder) {
  testing::TempDir dir;
  for (const char* name : {"texture_model.bin", "view_sector_10.bin", "view_sector_2.bin", "view_sector_0.bin",
                           "view_sector_x.bin", "view_sector_3.bin.tmp", "view_sector_.bin", "ortho.tif"})
    testing::WriteBytes(dir / name, "x");
  const std::vector<std::filesystem::path> files = TextureModelFiles(dir.path());
  ASSERT_EQ(files.size(), 4u);
  EXPECT_EQ(files[0].filename(), "texture_model.bin");
  EXPECT_EQ(files[1].filename(), "view_sector_0.bin");
  EXPECT_EQ(files[2].filename(), "view_sector_2.bin");
  EXPECT_EQ(files[3].filename(), "view_sector_10.bin");
  EXPECT_EQ(TextureModelFiles(dir / "texture_model.bin"), std::vector<std::filesystem::path>{dir / "texture_model.bin"});
}

TEST(DetectOptions, CheckNamesTheBadField) {
  // The message names the field that is out of bounds.
  const auto names = [](void (*set)(DetectOptions&), const char* field) { testing::ExpectCheckRejects<DetectOptions>(field, set); };
  DetectOptions o;
  EXPECT_NO_THROW(o.Check());
  o.method = "4d";
  EXPECT_THROW(o.Check(), InvalidOption);
  o = DetectOptions();
  o.method = "2d";
  o.learn = true;
  EXPECT_THROW(o.Check(), InvalidOption);
  names([](DetectOptions& x) { x.blobs.grow_threshold = 50; }, "blobs.grow_threshold");
  names([](DetectOptions& x) { x.blobs.dismount_threshold = -1; }, "blobs.dismount_threshold");
  names([](DetectOptions& x) { x.blobs.dismount_threshold = 2; }, "blobs.grow_threshold");  // below the pixels' |z|
  names([](DetectOptions& x) { x.model.guessed_spread_factor = 0.5; }, "model.guessed_spread_factor");
  names([](DetectOptions& x) { x.blobs.occluder_step_m = 0; }, "blobs.occluder_step_m");
  names([](DetectOptions& x) { x.blobs.split_length_m = -1; }, "blobs.split_length_m");
  names([](DetectOptions& x) { x.blobs.faint_snr = 0.5; }, "blobs.faint_snr");
  names([](DetectOptions& x) { x.blobs.faint_side_m = 0; }, "blobs.faint_side_m");
  names([](DetectOptions& x) { x.track.faint_min_speed_mps = -1; }, "faint_min_speed_mps");
  names([](DetectOptions& x) { x.track.confirm_frames = 2; }, "confirm_frames");  // fewer than confirm_hits
  names([](DetectOptions& x) { x.track.guided_snr = -1; }, "guided_snr");
  names([](DetectOptions& x) { x.track.guided_radius_m = 0; }, "guided_radius_m");
  names([](DetectOptions& x) { x.track.guided_max_run = 0; }, "guided_max_run");
  names([](DetectOptions& x) { x.track.weak_confirm_hits = 4; }, "weak_confirm_hits");  // fewer than confirm_hits
  names([](DetectOptions& x) { x.track.weak_confirm_hits = 33; }, "weak_confirm_hits");  // more than a track keeps
  names([](DetectOptions& x) { x.track.weak_min_speed_mps = -1; }, "weak_min_speed_mps");
  names([](DetectOptions& x) { x.track.end_confirm_hits = 6; }, "end_confirm_hits");  // more than confirm_hits
  names([](DetectOptions& x) { x.track.end_confirm_hits = 1; }, "end_confirm_hits");
  names([](DetectOptions& x) { x.track.end_min_speed_mps = -1; }, "end_min_speed_mps");
  names([](DetectOptions& x) { x.learn_exclude_z = -1; }, "learn_exclude_z");
  names([](DetectOptions& x) { x.models.view_halfwidth_deg = 0; }, "models.view_halfwidth_deg");
  names([](DetectOptions& x) { x.models.min_view_frames = 0; }, "models.min_view_frames");
  names([](DetectOptions& x) { x.models.max_loaded = 0; }, "models.max_loaded");
  names([](DetectOptions& x) { x.structure_mask_radius_m = -1; }, "structure_mask_radius_m");
  names([](DetectOptions& x) { x.structure_mask_top_m = -1; }, "structure_mask_top_m");
  names([](DetectOptions& x) { x.vehicle_centre_height_m = -0.1; }, "vehicle_centre_height_m");
  names([](DetectOptions& x) { x.dismount_centre_height_m = 11; }, "dismount_centre_height_m");
}

// The point of a detection's ray that far above where it met the ground: a car's centre is nearer the camera
// than the road its ray reaches behind it.
TEST(CentreOnRay, RisesAlongTheRayTowardsTheCamera) {
  const Eigen::Vector3d eye(1000, 0, 1000), ground(0, 0, 0);  // 45 deg off nadir
  const Eigen::Vector3d c = CentreOnRay(ground, eye, 0.75);
  EXPECT_NEAR(c.z(), 0.75, 1e-12);
  EXPECT_NEAR(c.x(), 0.75, 1e-12);  // 0.75 m towards the camera at 45 deg
  EXPECT_NEAR(c.y(), 0.0, 1e-12);
  EXPECT_NEAR((c - ground).cross(eye - ground).norm(), 0.0, 1e-9);  // on the ray
  // Nadir: straight up. Unchanged: height 0, an unknown eye (a CSV's), an eye not that far above.
  EXPECT_TRUE(CentreOnRay(ground, Eigen::Vector3d(0, 0, 500), 0.9).isApprox(Eigen::Vector3d(0, 0, 0.9)));
  EXPECT_EQ(CentreOnRay(ground, eye, 0.0), ground);
  EXPECT_EQ(CentreOnRay(ground, Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()), 0.75), ground);
  EXPECT_EQ(CentreOnRay(ground, Eigen::Vector3d(10, 0, 0.5), 0.75), ground);
}

}  // namespace
}  // namespace wami

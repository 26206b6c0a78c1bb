#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <unordered_map>

#include "wami/core/error.h"
#include "wami/core/statistics.h"
#include "wami/core/testing.h"
#include "wami/texture/ground_skirt.h"
#include "wami/texture/render.h"
#include "wami/texture/texel_atlas.h"
#include "wami/texture/texture.h"
#include "wami/texture/texture_model.h"
#include "wami/texture/test_scene.h"

namespace wami {
namespace {

using testing::Collection;
using testing::Scene;

// ------------------------------------------------------------------ atlas

TEST(TexelAtlas, EveryTexelCentreMapsBackToItsTexel) {
  for (int r = 1; r <= 12; ++r) {
    const std::vector<Eigen::Vector3f> v = {{0, 0, 0}, {float(r), 0, 0}, {0, float(r), 0}};
    const TexelAtlas atlas(v, {{0, 1, 2}}, 1.0 / std::sqrt(2.0) * 1.0001, 64);
    const int res = atlas.resolution(0);
    ASSERT_EQ(atlas.texel_count(), std::uint32_t(res * res));
    EXPECT_EQ(atlas.end(0), atlas.texel_count());
    int seen = 0;
    TexelAtlas::ForEachTexel(res, [&](int k, float b1, float b2) {
      EXPECT_EQ(atlas.TexelAt(0, b1, b2), std::uint32_t(k)) << "r " << res << " k " << k;
      ++seen;
    });
    EXPECT_EQ(seen, res * res);
  }
}

TEST(TexelAtlas, PointsLandInTheSubTriangleHoldingThem) {
  const std::vector<Eigen::Vector3f> v = {{0, 0, 0}, {7, 0, 0}, {0, 7, 0}};
  const TexelAtlas atlas(v, {{0, 1, 2}}, 1.0, 64);
  const int r = atlas.resolution(0);
  std::vector<Eigen::Vector2f> centre(std::size_t(r * r));
  TexelAtlas::ForEachTexel(r, [&](int k, float b1, float b2) { centre[std::size_t(k)] = {b1, b2}; });
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0, 1);
  for (int n = 0; n < 5000; ++n) {
    float b1 = u(rng), b2 = u(rng);
    if (b1 + b2 > 1) b1 = 1 - b1, b2 = 1 - b2;
    const std::uint32_t k = atlas.TexelAt(0, b1, b2);
    ASSERT_LT(k, atlas.texel_count());
    // Inside a sub-triangle of leg 1/r, a point is within 2/3 of a leg's diagonal of its centroid.
    EXPECT_LE((centre[k] - Eigen::Vector2f(b1, b2)).norm(), 0.75f * std::sqrt(2.0f) / float(r) + 1e-5f);
  }
}

TEST(TexelAtlas, SixteenLanesAtOnceGiveTheSameTexelsAsOneAtATime) {
  std::mt19937 rng(5);
  std::vector<std::uint8_t> resolution(300);
  for (std::uint8_t& r : resolution) r = std::uint8_t(1 + rng() % TexelAtlas::kMaxResolution);
  resolution[0] = 1, resolution[1] = TexelAtlas::kMaxResolution;
  const TexelAtlas atlas = TexelAtlas::FromResolutions(resolution, 0.5);
  std::uniform_real_distribution<float> u(-0.01f, 1.01f);  // a little off the triangle too: clamped
  for (int n = 0; n < 2000; ++n) {
    int active[16];
    unsigned triangle[16];
    float b1[16], b2[16];
    for (int k = 0; k < 16; ++k) {
      active[k] = rng() % 5 ? -1 : 0;
      triangle[k] = active[k] ? unsigned(rng() % resolution.size()) : 0xdeadbeefu;  // inactive lanes hold garbage
      b1[k] = active[k] ? u(rng) : std::numeric_limits<float>::quiet_NaN();
      b2[k] = u(rng);
      if (k % 4 == 0 && active[k]) b2[k] = 1.0f - b1[k];  // on the hypotenuse
    }
    std::uint32_t texel[16];
    atlas.TexelsAt16(active, triangle, b1, b2, texel);
    for (int k = 0; k < 16; ++k)
      ASSERT_EQ(texel[k], active[k] ? atlas.TexelAt(triangle[k], b1[k], b2[k]) : 0u) << "lane " << k;
  }
}

TEST(TexelAtlas, SubdividesTrianglesTooLargeForTheResolutionCap) {
  std::vector<Eigen::Vector3f> v = {{0, 0, 0}, {1000, 0, 0}, {0, 1000, 0}, {1000, 1000, 0}};
  std::vector<std::array<std::uint32_t, 3>> f = {{0, 1, 2}, {1, 3, 2}};
  SubdivideForTexels(&v, &f, 0.5, 64);
  double area = 0;
  for (const auto& t : f) area += 0.5 * (v[t[1]] - v[t[0]]).cross(v[t[2]] - v[t[0]]).norm();
  EXPECT_NEAR(area, 1e6, 1.0);
  const TexelAtlas atlas(v, f, 0.5, 64);
  for (std::size_t t = 0; t < f.size(); ++t) EXPECT_LE(atlas.resolution(std::uint32_t(t)), 64);
  EXPECT_GT(f.size(), 2u);
  // Neighbours share their midpoints: a shared-edge mesh stays watertight (vertices = Euler count).
  EXPECT_EQ(v.size(), std::size_t(std::sqrt(double(f.size()) / 2) + 1) * std::size_t(std::sqrt(double(f.size()) / 2) + 1));
}

TEST(HistogramQuantile, InterpolatesInsideBins) {
  std::uint8_t h[kTextureBins] = {};
  h[10] = 4;  // all in [40, 44)
  EXPECT_FLOAT_EQ(HistogramQuantile(h, 4, 0.5f), 42.0f);
  h[11] = 4;  // half in [44, 48)
  EXPECT_FLOAT_EQ(HistogramQuantile(h, 8, 0.5f), 44.0f);
  EXPECT_FLOAT_EQ(HistogramQuantile(h, 8, 0.75f), 46.0f);
  EXPECT_TRUE(std::isnan(HistogramQuantile(h, 0, 0.5f)));
}

// ------------------------------------------------------------------ a synthetic scene

TEST(TextureModel, RecoversTheAlbedoAndEachFramesGainThroughOcclusion) {
  const Collection col;
  TextureModel model(col.scene.v, col.scene.f, 0.7, 64);
  tbb::task_arena arena(2);
  const Eigen::Vector2f blob(31.5f, -16.5f);  // inside one checker and one speckle cell
  for (int k = 0; k < 8; ++k) {
    const FrameObservation obs = model.AddFrame(k, col.Frame(k, 10 + k, k == 3 ? &blob : nullptr), col.grid, col.poses[k],
                                                col.rays, {}, arena);
    EXPECT_GT(obs.texels_seen, 1000u);
    if (k == 0) continue;
    ASSERT_TRUE(obs.normalised) << k;
    // Relative to frame 0 (the model's scale): o_k = g_k / g_0 * m + (b_k - g_k / g_0 * b_0).
    const double g = col.gains[k] / col.gains[0];
    // Oblique views blur the pattern's edges differently, so contrast (and the fitted gain) differs a little.
    EXPECT_NEAR(obs.gain, g, 0.025) << k;
    EXPECT_NEAR(obs.offset, col.offsets[k] - g * col.offsets[0], 2.0) << k;
  }
  const TexelStats stats = model.Stats(4, arena);
  // Every observed texel's median is the albedo in frame 0's scale, to the noise and bin resolution.
  const TexelAtlas& atlas = model.atlas();
  std::vector<double> err;
  int blob_texels = 0;
  double blob_err = 0;
  for (std::uint32_t t = 0; t < model.faces().size(); ++t) {
    const auto& f = model.faces()[t];
    const Eigen::Vector3f a = model.vertices()[f[0]], ab = model.vertices()[f[1]] - a, ac = model.vertices()[f[2]] - a;
    TexelAtlas::ForEachTexel(atlas.resolution(t), [&](int k, float b1, float b2) {
      const std::uint32_t i = atlas.first(t) + std::uint32_t(k);
      if (stats.texels[i].state != kTexelObserved || stats.texels[i].count < 3) return;
      const Eigen::Vector3f p = a + b1 * ab + b2 * ac;
      // Texels straddling an albedo edge see a mix; judge the smooth interior only.
      const float mean = Scene::Albedo(p);
      if (p.z() > 0.05f || !Scene::Smooth(p, 1.0f)) return;
      err.push_back(std::abs(stats.texels[i].median - (col.gains[0] * mean + col.offsets[0])));
      if (std::abs(p.x() - blob.x()) < 1.5f && std::abs(p.y() - blob.y()) < 0.5f)
        ++blob_texels, blob_err = std::max(blob_err, double(err.back()));
    });
  }
  ASSERT_GT(err.size(), 5000u);
  std::sort(err.begin(), err.end());
  EXPECT_LT(err[err.size() / 2], 1.5);
  EXPECT_LT(err[err.size() * 95 / 100], 4.0);  // the vehicle seen once, and the box's roof, never leak in
  EXPECT_GE(blob_texels, 3);
  EXPECT_LT(blob_err, 4.0);  // under the vehicle seen in one frame of eight: still the ground's grey
}

// Every texel of `model` whose centre projects into frame k of `col` (2 px inside its border):
// fn(texel index, centre in the world, pixel).
template <class Fn>
void ForEachTexelInFrame(const TextureModel& model, const Collection& col, int k, Fn fn) {
  const Eigen::Matrix3d R = col.poses[k].RotationMatrix();
  const TexelAtlas& atlas = model.atlas();
  for (std::uint32_t t = 0; t < model.faces().size(); ++t) {
    const auto& f = model.faces()[t];
    const Eigen::Vector3f a = model.vertices()[f[0]], ab = model.vertices()[f[1]] - a, ac = model.vertices()[f[2]] - a;
    TexelAtlas::ForEachTexel(atlas.resolution(t), [&](int i, float b1, float b2) {
      const Eigen::Vector3f p = a + b1 * ab + b2 * ac;
      const auto px = col.camera.Project(R * p.cast<double>() + col.poses[k].translation);
      if (px && col.camera.InImage(*px, 2)) fn(atlas.first(t) + std::uint32_t(i), p, *px);
    });
  }
}

TEST(TextureModel, AFrameSamplesNoTexelHiddenFromIt) {
  const Collection col;
  TextureModel model(col.scene.v, col.scene.f, 0.7, 64);
  tbb::task_arena arena(2);
  model.AddFrame(0, col.Frame(0, 1), col.grid, col.poses[0], col.rays, {}, arena);
  const TexelStats stats = model.Stats(0, arena);
  const Eigen::Vector3f centre = col.poses[0].Inverse().translation.cast<float>();
  int hidden_sampled = 0, hidden = 0, visible_missed = 0, visible = 0;
  ForEachTexelInFrame(model, col, 0, [&](std::uint32_t texel, const Eigen::Vector3f& p, const Eigen::Vector2d&) {
    const Eigen::Vector3f to = centre - p;
    const bool blocked = col.rays.Occluded(p, to.normalized(), 0.05f, to.norm() - 0.05f);
    const bool sampled = stats.texels[texel].count > 0;
    // At the foot of a wall, ground just behind it lies within the depth test's tolerance of the wall.
    const bool at_foot = std::max(std::abs(p.x()), std::abs(p.y())) < 5 + 1.5f && p.z() < 0.1f;
    if (blocked && !at_foot) ++hidden, hidden_sampled += sampled;
    else ++visible, visible_missed += !sampled;
  });
  ASSERT_GT(hidden, 300);  // the box hides a patch of ground and its far walls
  EXPECT_LT(hidden_sampled, hidden / 100);
  EXPECT_LT(visible_missed, visible / 50);
}

// Detection's learning leaves out what it found changed: texels seen only at excluded pixels get no sample.
TEST(TextureModel, ExcludedPixelsAreNotSampled) {
  const Collection col;
  TextureModel model(col.scene.v, col.scene.f, 0.7, 64);
  tbb::task_arena arena(2);
  const cv::Mat frame = col.Frame(0, 1);
  cv::Mat exclude(frame.size(), CV_8U, cv::Scalar(0));
  exclude(cv::Rect(0, 0, frame.cols / 2, frame.rows)).setTo(255);  // the left half
  model.AddFrame(0, frame, col.grid, col.poses[0], col.rays, {}, arena, exclude);
  const TexelStats stats = model.Stats(0, arena);
  int left_sampled = 0, left = 0, right_sampled = 0, right = 0;
  ForEachTexelInFrame(model, col, 0, [&](std::uint32_t texel, const Eigen::Vector3f&, const Eigen::Vector2d& px) {
    if (std::abs(px.x() - frame.cols / 2.0) < 2) return;
    const bool sampled = stats.texels[texel].count > 0;
    if (px.x() < frame.cols / 2.0) ++left, left_sampled += sampled;
    else ++right, right_sampled += sampled;
  });
  ASSERT_GT(left, 1000);
  ASSERT_GT(right, 1000);
  EXPECT_EQ(left_sampled, 0);
  EXPECT_GT(right_sampled, right / 2);  // some are hidden behind the box
}

TEST(TextureModel, RendersAHeldOutViewAndAnOrtho) {
  const Collection col;
  TextureModel model(col.scene.v, col.scene.f, 0.7, 64);
  tbb::task_arena arena(2);
  for (int k = 0; k < 8; ++k) model.AddFrame(k, col.Frame(k, 20 + k), col.grid, col.poses[k], col.rays, {}, arena);
  const TexelStats stats = model.Stats(4, arena);
  const RayScene model_rays(model.vertices(), model.faces());
  const RenderedView view = RenderPerspective(model_rays, {&model.atlas(), &stats}, col.grid, col.poses[9], {true, true}, arena);
  const cv::Mat truth = col.Frame(9, 99);
  // Expected grey (frame 0's scale) vs the held-out frame through its gain/offset relative to frame 0.
  const double g = col.gains[9] / col.gains[0], b = col.offsets[9] - g * col.offsets[0];
  std::vector<double> err;
  for (int r = 0; r < truth.rows; ++r)
    for (int c = 0; c < truth.cols; ++c)
      if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved)
        err.push_back(std::abs(truth.at<std::uint8_t>(r, c) - (g * view.expected.at<float>(r, c) + b)));
  ASSERT_GT(err.size(), truth.total() * 4 / 10);
  std::sort(err.begin(), err.end());
  EXPECT_LT(err[err.size() / 2], 3.0);  // all pixels, edges of the pattern included
  for (int r = 0; r < truth.rows; r += 7)
    for (int c = 0; c < truth.cols; c += 7)
      if (view.mask.at<std::uint8_t>(r, c) != kTexelNoSurface) {
        const cv::Vec3f n = view.normal.at<cv::Vec3f>(r, c);
        EXPECT_NEAR(n.dot(n), 1.0f, 1e-4f);
      }

  OrthoGrid grid;
  grid.x0 = -50, grid.y0 = 50, grid.gsd = 0.5, grid.width = 200, grid.height = 200, grid.z_top = 100;
  const RenderedView ortho = RenderOrtho(model_rays, {&model.atlas(), &stats}, grid, {true, false}, arena);
  for (int r = 0; r < 200; r += 9)
    for (int c = 0; c < 200; c += 9) {
      const double x = -50 + (c + 0.5) * 0.5, y = 50 - (r + 0.5) * 0.5;
      const bool roof = std::abs(x) < 5 && std::abs(y) < 5;
      EXPECT_NEAR(ortho.height.at<float>(r, c), roof ? 20.0f : 0.0f, 1e-3) << x << " " << y;
      ASSERT_NE(ortho.mask.at<std::uint8_t>(r, c), kTexelNoSurface);
      const Eigen::Vector3f p(float(x), float(y), 0);
      if (ortho.mask.at<std::uint8_t>(r, c) == kTexelObserved && Scene::Smooth(p, 1.0f)) {
        const float truth_grey = float(col.gains[0] * Scene::Albedo(p) + col.offsets[0]);
        EXPECT_NEAR(ortho.expected.at<float>(r, c), truth_grey, 4.0f);
      }
    }

  // A broken pose (a camera 1e300 m away, read from a damaged file) renders no surface, rather than
  // reaching Embree, which aborts on it.
  Rigid3d far = col.poses[9];
  far.translation.x() = 1e300;
  const RenderedView none = RenderPerspective(model_rays, {&model.atlas(), &stats}, col.grid, far, {true, false}, arena);
  EXPECT_EQ(cv::countNonZero(none.mask != kTexelNoSurface), 0);
}

TEST(TextureModel, SavesAndLoadsAndRefusesBrokenFiles) {
  const Collection col;
  TextureModel model(col.scene.v, col.scene.f, 1.0, 64);
  model.crs = "EPSG:32617";
  model.origin = Eigen::Vector3d(329000, 4425000, 200);
  tbb::task_arena arena(2);
  for (int k = 0; k < 3; ++k) model.AddFrame(k, col.Frame(k, k), col.grid, col.poses[k], col.rays, {}, arena);
  testing::TempDir dir;
  model.Save(dir / "m.bin");
  const TextureModel back = TextureModel::Load(dir / "m.bin");
  EXPECT_EQ(back.crs, model.crs);
  EXPECT_EQ(back.origin, model.origin);
  ASSERT_EQ(back.frames().size(), 3u);
  EXPECT_DOUBLE_EQ(back.frames()[2].gain, model.frames()[2].gain);
  EXPECT_TRUE(back.HasFrame(1));
  const TexelStats a = model.Stats(2, arena), b = back.Stats(2, arena);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); i += 13) {
    EXPECT_EQ(a.texels[i].state, b.texels[i].state);
    if (a.texels[i].state != kTexelUnknown) {
      EXPECT_EQ(a.texels[i].median, b.texels[i].median);
    }
  }
  for (int k = 0; k < 3; ++k) EXPECT_DOUBLE_EQ(back.frames()[k].view_azimuth_deg, ViewAzimuthDeg(col.poses[k])) << k;
  // The summary reads the same CRS, origin and frames without the mesh and histograms.
  const TextureModelSummary summary = TextureModel::ReadSummary(dir / "m.bin");
  EXPECT_EQ(summary.crs, model.crs);
  EXPECT_EQ(summary.origin, model.origin);
  ASSERT_EQ(summary.frames.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(summary.frames[k].frame_id, model.frames()[k].frame_id);
    EXPECT_DOUBLE_EQ(summary.frames[k].view_azimuth_deg, model.frames()[k].view_azimuth_deg);
    EXPECT_DOUBLE_EQ(summary.frames[k].gain, model.frames()[k].gain);
  }
  const std::string bytes = testing::ReadBytes(dir / "m.bin");
  const std::size_t range_at = 8 + 4 + 8 + 4 + model.crs.size() + 24 + 24;
  auto set_version = [](std::string& file, std::uint32_t version) { std::memcpy(&file[8], &version, 4); };
  // Version 2 (before the view azimuths): each frame's record ends 8 bytes sooner.
  std::string v2 = bytes.substr(0, range_at + 8 + 8 + model.vertices().size() * 12 + model.faces().size() * 13 + 4);
  const std::size_t frame_record = 53;
  for (int k = 0; k < 3; ++k) v2 += bytes.substr(v2.size() + 8 * std::size_t(k), frame_record);
  v2 += bytes.substr(v2.size() + 8 * 3);
  set_version(v2, 2);
  testing::WriteBytes(dir / "v2.bin", v2);
  {
    const TextureModel old = TextureModel::Load(dir / "v2.bin");
    ASSERT_EQ(old.frames().size(), 3u);
    EXPECT_TRUE(std::isnan(old.frames()[1].view_azimuth_deg));
    EXPECT_DOUBLE_EQ(old.frames()[1].fit_rms, model.frames()[1].fit_rms);
    EXPECT_EQ(old.Quantile(100, 0.5f), model.Quantile(100, 0.5f));
    const TextureModelSummary old_summary = TextureModel::ReadSummary(dir / "v2.bin");
    ASSERT_EQ(old_summary.frames.size(), 3u);
    EXPECT_TRUE(std::isnan(old_summary.frames[2].view_azimuth_deg));
    EXPECT_EQ(old_summary.frames[2].frame_id, 2);
  }
  {
    // A version 1 file (before the ground skirt: no skirt range in the header) still loads.
    std::string v1 = v2.substr(0, range_at) + v2.substr(range_at + 8);
    set_version(v1, 1);
    testing::WriteBytes(dir / "v1.bin", v1);
    const TextureModel old = TextureModel::Load(dir / "v1.bin");
    EXPECT_EQ(old.skirt_faces(), 0u);
    EXPECT_EQ(old.faces().size(), model.faces().size());
    EXPECT_EQ(TextureModel::ReadSummary(dir / "v1.bin").frames.size(), 3u);
  }
  {
    // A view azimuth that no camera gives is a damaged file.
    std::string bad = bytes;
    const double wild = 1e9;
    std::memcpy(&bad[range_at + 16 + model.vertices().size() * 12 + model.faces().size() * 13 + 4 + frame_record], &wild, 8);
    testing::WriteBytes(dir / "azimuth.bin", bad);
    EXPECT_THROW(TextureModel::Load(dir / "azimuth.bin"), FileError);
  }
  testing::WriteBytes(dir / "short.bin", bytes.substr(0, bytes.size() - 10));
  EXPECT_THROW(TextureModel::Load(dir / "short.bin"), FileError);
  // Cut inside the frames, or inside the header: the summary is refused too.
  const std::size_t frames_at = range_at + 16 + model.vertices().size() * 12 + model.faces().size() * 13;
  testing::WriteBytes(dir / "cut.bin", bytes.substr(0, frames_at + 4 + 70));
  EXPECT_THROW(TextureModel::ReadSummary(dir / "cut.bin"), FileError);
  testing::WriteBytes(dir / "stub.bin", bytes.substr(0, 20));
  EXPECT_THROW(TextureModel::ReadSummary(dir / "stub.bin"), FileError);
  EXPECT_THROW(TextureModel::ReadSummary(dir / "none.bin"), FileError);
  std::string bad = bytes;
  bad[0] = 'X';
  testing::WriteBytes(dir / "magic.bin", bad);
  EXPECT_THROW(TextureModel::Load(dir / "magic.bin"), FileError);
  bad = bytes;
  bad[300] ^= 0x5A;  // inside the vertices: the checksum catches it
  testing::WriteBytes(dir / "flip.bin", bad);
  EXPECT_THROW(TextureModel::Load(dir / "flip.bin"), FileError);
  testing::WriteBytes(dir / "empty.bin", "");
  EXPECT_THROW(TextureModel::Load(dir / "empty.bin"), FileError);
}

// ------------------------------------------------------------------ ground skirt

// The views' border rays, as BuildTexture makes them.
std::vector<SkirtView> ViewsOf(const Collection& col) {
  std::vector<SkirtView> views;
  const int w = col.camera.width - 1, h = col.camera.height - 1;
  for (const Rigid3d& pose : col.poses) {
    SkirtView v;
    v.centre = pose.Inverse().translation.cast<float>();
    const Eigen::Matrix3f world_from_cam = pose.RotationMatrix().transpose().cast<float>();
    for (auto [u, r] : {std::pair{0, 0}, {w, 0}, {w, h}, {0, h}}) v.border_rays.push_back(world_from_cam * col.grid.Direction(float(u), float(r)));
    views.push_back(v);
  }
  return views;
}

// The faces of `scene` whose centroid lies within `half` of the centre on both axes and outside the
// square hole of `hole` (0: none): a "reconstruction" that covers part of what the frames see.
void Crop(const Scene& scene, float half, float hole, std::vector<std::array<std::uint32_t, 3>>* faces) {
  for (const auto& f : scene.f) {
    const Eigen::Vector3f c = (scene.v[f[0]] + scene.v[f[1]] + scene.v[f[2]]) / 3.0f;
    const float r = std::max(std::abs(c.x()), std::abs(c.y()));
    if (r < half && !(r < hole && c.z() < 0.05f)) faces->push_back(f);
  }
}

// Only the vertices `faces` use (a mesh as the reconstruction writes it: every vertex marks the cover).
std::vector<Eigen::Vector3f> Compact(const std::vector<Eigen::Vector3f>& v, std::vector<std::array<std::uint32_t, 3>>* faces) {
  std::vector<Eigen::Vector3f> out;
  std::unordered_map<std::uint32_t, std::uint32_t> index;
  for (auto& f : *faces)
    for (auto& k : f) {
      auto [it, fresh] = index.try_emplace(k, std::uint32_t(out.size()));
      if (fresh) out.push_back(v[k]);
      k = it->second;
    }
  return out;
}

TEST(GroundSkirt, CoversWhatTheFramesSeeAroundTheMeshAtItsGroundButNotItsLargeHoles) {
  const Collection col;
  std::vector<std::array<std::uint32_t, 3>> faces;
  Crop(col.scene, 30, 0, &faces);
  const std::vector<Eigen::Vector3f> v = Compact(col.scene.v, &faces);
  GroundSkirtOptions o;
  o.min_views = 1;
  const GroundSkirt skirt = BuildGroundSkirt(v, faces, ViewsOf(col), o);
  ASSERT_FALSE(skirt.faces.empty());
  EXPECT_NEAR(skirt.area_m2, double(skirt.faces.size()) / 2 * o.cell_m * o.cell_m, 1e-6);
  // At the mesh's ground (0 m; its box roof at 20 m does not raise it), less below_m.
  for (const Eigen::Vector3f& p : skirt.vertices) ASSERT_NEAR(p.z(), -o.below_m, 1e-4);
  bool far_ground = false;
  for (const auto& f : skirt.faces) {
    const Eigen::Vector3f a = skirt.vertices[f[0]], b = skirt.vertices[f[1]], c = skirt.vertices[f[2]];
    EXPECT_GT((b - a).cross(c - a).z(), 0) << "counter-clockwise seen from above";
    const Eigen::Vector3f m = (a + b + c) / 3.0f;
    // Nothing deeper inside the mesh than its outer ring of cells.
    EXPECT_GT(std::max(std::abs(m.x()), std::abs(m.y())), 30 - 2 * o.cell_m) << m.transpose();
    if (std::max(std::abs(m.x()), std::abs(m.y())) > 60) far_ground = true;
  }
  EXPECT_TRUE(far_ground);

  // A hole inside the mesh larger than holes_max_m2 (about 800 m^2 around the box) stays a hole.
  faces.clear();
  Crop(col.scene, 30, 15, &faces);
  const std::vector<Eigen::Vector3f> holed_v = Compact(col.scene.v, &faces);
  const GroundSkirt holed = BuildGroundSkirt(holed_v, faces, ViewsOf(col), o);
  for (const auto& f : holed.faces) {
    const Eigen::Vector3f m = (holed.vertices[f[0]] + holed.vertices[f[1]] + holed.vertices[f[2]]) / 3.0f;
    EXPECT_GT(std::max(std::abs(m.x()), std::abs(m.y())), 30 - 2 * o.cell_m) << m.transpose();
  }
  EXPECT_EQ(holed.faces.size(), skirt.faces.size());

  // The whole 200 x 200 m scene: a skirt only beyond its edges, where the frames see past it.
  const GroundSkirt whole = BuildGroundSkirt(col.scene.v, col.scene.f, ViewsOf(col), o);
  for (const auto& f : whole.faces) {
    const Eigen::Vector3f m = (whole.vertices[f[0]] + whole.vertices[f[1]] + whole.vertices[f[2]]) / 3.0f;
    ASSERT_GT(std::max(std::abs(m.x()), std::abs(m.y())), 100 - 2 * o.cell_m) << m.transpose();
  }
  // One that covers everything the frames see needs none.
  const Collection wide(20.0f, 10, 36.0, 800.0f);
  EXPECT_TRUE(BuildGroundSkirt(wide.scene.v, wide.scene.f, ViewsOf(wide), o).faces.empty());
  // No views, no skirt; a broken view (NaN centre) adds nothing.
  EXPECT_TRUE(BuildGroundSkirt(holed_v, faces, {}, o).faces.empty());
  std::vector<SkirtView> with_broken = ViewsOf(col);
  with_broken.push_back(with_broken[0]);
  with_broken.back().centre.x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(BuildGroundSkirt(holed_v, faces, with_broken, o).faces.size(), holed.faces.size());
}

// A reconstruction's pits (a few cells metres under the ground, as noisy edges and outliers make them) do
// not drag the skirt down: its ground is the level most low cells share, not the lowest.
TEST(GroundSkirt, PitsInTheMeshDoNotLowerIt) {
  const Collection col;
  std::vector<std::array<std::uint32_t, 3>> faces;
  Crop(col.scene, 30, 0, &faces);
  std::vector<Eigen::Vector3f> v = col.scene.v;
  int pits = 0;
  // The skirt's ground comes from every vertex given; these reach 100 m out, where it starts. An 8 x 8 m
  // patch of them near there, 12 m deep:
  for (Eigen::Vector3f& p : v)
    if (p.x() >= 85 && p.x() <= 95 && std::abs(p.y()) <= 4 && p.z() == 0.0f) p.z() = -12.0f, ++pits;
  ASSERT_EQ(pits, 25);
  GroundSkirtOptions o;
  o.min_views = 1;
  const GroundSkirt skirt = BuildGroundSkirt(v, faces, ViewsOf(col), o);
  ASSERT_FALSE(skirt.faces.empty());
  for (const Eigen::Vector3f& p : skirt.vertices) ASSERT_NEAR(p.z(), -o.below_m, 1e-4) << p.transpose();
  // The lowest cell's height, as the skirt took it before, lies at the pit's depth.
  o.ground_quantile = 0;
  o.ground_tolerance_m = 0;
  float lowest = 0;
  for (const Eigen::Vector3f& p : BuildGroundSkirt(v, faces, ViewsOf(col), o).vertices) lowest = std::min(lowest, p.z());
  EXPECT_LT(lowest, -10.0f);
}

// The faces of `scene` whose centroid lies within 60 m of the centre on both axes, without the ground
// faces of two square holes: a small one (10 x 10 m, centred at 40, 40: ground that walls hid) and a
// large one around the box (30 x 30 m, the box's roof kept: a roof the reconstruction lost would look
// like it).
void TwoHoledCrop(const Scene& scene, std::vector<std::array<std::uint32_t, 3>>* faces) {
  for (const auto& f : scene.f) {
    const Eigen::Vector3f c = (scene.v[f[0]] + scene.v[f[1]] + scene.v[f[2]]) / 3.0f;
    const bool ground = c.z() < 0.05f;
    if (std::max(std::abs(c.x()), std::abs(c.y())) >= 60) continue;
    if (ground && std::max(std::abs(c.x()), std::abs(c.y())) < 15) continue;
    if (ground && std::max(std::abs(c.x() - 40), std::abs(c.y() - 40)) < 5) continue;
    faces->push_back(f);
  }
}

TEST(GroundSkirt, FillsTheMeshsSmallHolesAtItsGroundButNotItsLargeOnes) {
  const Collection col(20.0f, 10, 36.0, 100.0f);
  std::vector<std::array<std::uint32_t, 3>> faces;
  TwoHoledCrop(col.scene, &faces);
  const std::vector<Eigen::Vector3f> v = Compact(col.scene.v, &faces);
  GroundSkirtOptions o;
  o.min_views = 1;
  ASSERT_EQ(o.holes_max_m2, 200);  // the default: the small hole (about 100 m^2 of cells), not the large one (about 800)
  const auto inside = [](const GroundSkirt& skirt, double cx, double cy, double half) {
    int n = 0;
    for (const auto& f : skirt.faces) {
      const Eigen::Vector3f m = (skirt.vertices[f[0]] + skirt.vertices[f[1]] + skirt.vertices[f[2]]) / 3.0f;
      if (std::max(std::abs(m.x() - cx), std::abs(m.y() - cy)) < half) ++n;
    }
    return n;
  };
  const GroundSkirt skirt = BuildGroundSkirt(v, faces, ViewsOf(col), o);
  ASSERT_FALSE(skirt.faces.empty());
  EXPECT_GT(inside(skirt, 40, 40, 4), 0) << "the small hole is skirted";
  EXPECT_EQ(inside(skirt, 0, 0, 13), 0) << "the large one is not";
  EXPECT_GT(inside(skirt, 0, 0, 100), inside(skirt, 0, 0, 58)) << "beyond the mesh as before";
  for (const Eigen::Vector3f& p : skirt.vertices) ASSERT_NEAR(p.z(), -o.below_m, 1e-4) << "at the ground, under the box's roof too";

  o.holes_max_m2 = 1e6;
  const GroundSkirt all = BuildGroundSkirt(v, faces, ViewsOf(col), o);
  EXPECT_GT(inside(all, 40, 40, 4), 0);
  EXPECT_GT(inside(all, 0, 0, 13), 0) << "every hole";
  o.holes_max_m2 = 0;
  const GroundSkirt none = BuildGroundSkirt(v, faces, ViewsOf(col), o);
  EXPECT_EQ(inside(none, 40, 40, 4), 0);
  EXPECT_EQ(inside(none, 0, 0, 13), 0) << "no hole";
  EXPECT_LT(none.area_m2, skirt.area_m2);
  EXPECT_LT(skirt.area_m2, all.area_m2);
}

TEST(GroundSkirt, TheModelLearnsItAsGuessedSurfaceThatTrueOrthosLeaveOut) {
  const Collection col(20.0f, 10, 36.0, 400.0f);  // the frames see ground out to 400 m
  std::vector<std::array<std::uint32_t, 3>> cropped;
  Crop(col.scene, 30, 0, &cropped);
  // The cropped mesh with its own vertices only.
  std::vector<std::array<std::uint32_t, 3>> faces = cropped;
  std::vector<Eigen::Vector3f> v = Compact(col.scene.v, &faces);
  GroundSkirtOptions o;
  o.min_views = 2;
  const GroundSkirt skirt = BuildGroundSkirt(v, faces, ViewsOf(col), o);
  const auto first = std::uint32_t(v.size());
  v.insert(v.end(), skirt.vertices.begin(), skirt.vertices.end());
  for (const auto& f : skirt.faces) faces.push_back({first + f[0], first + f[1], first + f[2]});
  TextureModel model(v, faces, 0.7, 64, std::uint32_t(skirt.vertices.size()));
  EXPECT_EQ(model.skirt_faces(), skirt.faces.size());
  const RayScene model_rays(model.vertices(), model.faces());
  tbb::task_arena arena(2);
  for (int k = 0; k < 8; ++k) model.AddFrame(k, col.Frame(k, 40 + k), col.grid, col.poses[k], model_rays, {}, arena);
  const TexelStats stats = model.Stats(4, arena);

  // A held-out view: the ground beyond the mesh is predicted, as guessed surface, about as well as the mesh's.
  const RenderedView view = RenderPerspective(model_rays, {&model.atlas(), &stats}, col.grid, col.poses[9], {true, false}, arena);
  const cv::Mat truth = col.Frame(9, 99);
  const double g = col.gains[9] / col.gains[0], b = col.offsets[9] - g * col.offsets[0];
  std::vector<double> err_guessed, err_mesh;
  for (int r = 0; r < truth.rows; ++r)
    for (int c = 0; c < truth.cols; ++c) {
      const std::uint8_t m = view.mask.at<std::uint8_t>(r, c);
      const double e = std::abs(truth.at<std::uint8_t>(r, c) - (g * view.expected.at<float>(r, c) + b));
      if (m == kTexelGuessed) err_guessed.push_back(e);
      if (m == kTexelObserved) err_mesh.push_back(e);
    }
  ASSERT_GT(err_guessed.size(), truth.total() / 10);
  ASSERT_GT(err_mesh.size(), truth.total() / 50);
  const double median_guessed = Median(err_guessed), median_mesh = Median(err_mesh);
  EXPECT_LT(median_guessed, 4.0);
  EXPECT_LT(median_guessed, 2 * median_mesh + 1);

  // A true ortho leaves the guesses out (no surface there), unless asked for them.
  OrthoGrid grid;
  grid.x0 = -60, grid.y0 = 60, grid.gsd = 1, grid.width = 120, grid.height = 120, grid.z_top = 100;
  const TexturedSurface surface{&model.atlas(), &stats, &model.skirt_face_flags()};
  const RenderedView mesh_only = RenderOrtho(model_rays, surface, grid, {true, false, false, false}, arena);
  const RenderedView with_skirt = RenderOrtho(model_rays, surface, grid, {true, false}, arena);
  int guessed = 0;
  for (int r = 0; r < 120; r += 3)
    for (int c = 0; c < 120; c += 3) {
      const double x = -60 + c + 0.5, y = 60 - r - 0.5;
      const double out = std::max(std::abs(x), std::abs(y));
      if (out < 30 - 2 * o.cell_m) {
        EXPECT_EQ(mesh_only.mask.at<std::uint8_t>(r, c), kTexelObserved) << x << " " << y;
      }
      if (out > 32) {
        EXPECT_EQ(mesh_only.mask.at<std::uint8_t>(r, c), kTexelNoSurface) << x << " " << y;
        EXPECT_TRUE(std::isnan(mesh_only.height.at<float>(r, c)));
        guessed += with_skirt.mask.at<std::uint8_t>(r, c) == kTexelGuessed;
      }
    }
  EXPECT_GT(guessed, 100);
  // The model's own ortho grid spans the mesh, not the skirt.
  const OrthoGrid own = OrthoGridOver(model, 1.0);
  EXPECT_LE(own.width, 66);  // the cropped mesh spans +-32 m
  EXPECT_LE(own.height, 66);

  // Saved and loaded, the skirt is the same; a damaged skirt range is refused.
  testing::TempDir dir;
  model.Save(dir / "m.bin");
  const TextureModel back = TextureModel::Load(dir / "m.bin");
  EXPECT_EQ(back.skirt_faces(), model.skirt_faces());
  const TexelStats back_stats = back.Stats(4, arena);
  for (std::size_t i = 0; i < stats.size(); i += 11) ASSERT_EQ(back_stats.texels[i].state, stats.texels[i].state);
  // The range sits after magic, version, texel size, the CRS (empty here), the origin and three counts.
  const std::size_t at = 8 + 4 + 8 + 4 + model.crs.size() + 24 + 24;
  const std::string bytes = testing::ReadBytes(dir / "m.bin");
  std::uint32_t begin = 0;
  std::memcpy(&begin, &bytes[at], 4);
  ASSERT_TRUE(model.IsSkirtVertex(begin));
  ASSERT_FALSE(model.IsSkirtVertex(begin - 1));
  for (std::uint32_t bad_begin : {0u, 5u, 0xFFFFFFF0u}) {
    std::string bad = bytes;
    std::memcpy(&bad[at], &bad_begin, 4);
    testing::WriteBytes(dir / "bad.bin", bad);
    EXPECT_THROW(TextureModel::Load(dir / "bad.bin"), FileError) << bad_begin;
  }
}

// The direction a frame looks from, clockwise from grid north: what `view_azimuth_deg` selects frames by.
TEST(ViewAzimuth, IsWhereTheCameraSitsSeenFromWhatItLooksAt) {
  for (const double az : {0.0, 45.0, 90.0, 180.0, -90.0, -135.0}) {
    const double a = az * M_PI / 180;
    // Looking at a point 40 m off the origin: the azimuth is the camera's about that point.
    const Eigen::Vector3d target(40, -25, 0);
    const Rigid3d pose = testing::LookingAt(target + Eigen::Vector3d(900 * std::sin(a), 900 * std::cos(a), 1200), target);
    EXPECT_NEAR(std::remainder(ViewAzimuthDeg(pose) - az, 360.0), 0.0, 1e-6) << az;
  }
  // Sectors wrap around the circle; an unknown direction is in none.
  EXPECT_TRUE(LooksFromWithin(175, -175, 10));
  EXPECT_TRUE(LooksFromWithin(-180, 180, 0.5));
  EXPECT_FALSE(LooksFromWithin(170, -175, 10));
  EXPECT_TRUE(LooksFromWithin(30, 0, 30));
  EXPECT_FALSE(LooksFromWithin(std::nan(""), 0, 180));
}

TEST(TextureOptions, CheckNamesTheBadField) {
  testing::ExpectCheckRejects<TextureOptions>("view_halfwidth_deg", [](TextureOptions& t) { t.view_halfwidth_deg = 0; });
  testing::ExpectCheckRejects<TextureOptions>("view_azimuth_deg", [](TextureOptions& t) { t.view_azimuth_deg = 400; });
  TextureOptions o;
  EXPECT_NO_THROW(o.Check());
  testing::ExpectCheckRejects<TextureOptions>("frame_step", [](TextureOptions& t) { t.frame_step = 0; });
  o.sampling.max_incidence_deg = 95;
  EXPECT_THROW(o.Check(), InvalidOption);
  testing::ExpectCheckRejects<TextureOptions>("skirt_cell_m", [](TextureOptions& t) { t.skirt_cell_m = 0.1; });
  testing::ExpectCheckRejects<TextureOptions>("skirt_holes_max_m2", [](TextureOptions& t) { t.skirt_holes_max_m2 = -1; });
}

}  // namespace
}  // namespace wami

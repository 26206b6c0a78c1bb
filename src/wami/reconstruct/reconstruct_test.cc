#include "wami/reconstruct/reconstruct.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>

#include "spdlog/fmt/fmt.h"
#include "wami/sensor/attitude.h"

#include "wami/core/error.h"
#include "wami/core/testing.h"
#include "wami/evaluate/reconstruction_eval.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/reconstruct/depth_map_io.h"
#include "wami/sensor/geodesy.h"
#include "wami/sensor/stare.h"
#include "wami/simulate/simulate.h"

namespace wami {
namespace {

// One small simulated arc (12 frames over ~90 degrees of orbit, 320 x 240, ~1 m GSD), shared by the tests.
class SimulatedArc : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    SimulateOptions o = SimulateOptions::Preset("test");
    o.sensor.width = 320;
    o.sensor.height = 240;
    o.sensor.focal_px = 2600;
    o.orbit.frames = 12;
    o.orbit.frame_rate_hz = 12 / (0.25 * 2 * M_PI * o.orbit.radius_m / o.orbit.speed_mps);
    o.movers.vehicles = 0;
    o.movers.dismounts = 0;
    Simulate(o, dir_->path(), 2, false);
    dataset_ = new Dataset(ReadDataset(dir_->path()));
    truth_cameras_ = new CameraSet(ReadCameraSet(dir_->path() / "truth/truth.json"));
    truth_ = new TruthSurface(ReadTruthSurface(dir_->path() / "truth/mesh.ply", dataset_->origin));
  }
  static void TearDownTestSuite() {
    delete truth_;
    delete truth_cameras_;
    delete dataset_;
    delete dir_;
  }
  static MatchView View(int k, const ReconstructOptions& o = {}) {
    const FrameRecord& f = dataset_->frames[k];
    return MakeMatchView(ReadImage(dataset_->Resolve(f.image)), truth_cameras_->intrinsics,
                         truth_cameras_->cam_from_world.at(f.id), f.id, o.scale, o.smoothing_sigma_px);
  }
  static RayScene TruthScene() {
    std::vector<Eigen::Vector3f> v;
    for (const auto& x : truth_->mesh.vertices) v.push_back(x.cast<float>());
    return RayScene(v, truth_->mesh.faces);
  }
  static double GroundZ() {
    std::vector<Rigid3d> poses;
    for (const auto& [id, pose] : truth_cameras_->cam_from_world) poses.push_back(pose);
    return FitStareGround(poses, -2000, 1000).ground_z;
  }
  static ReconstructOptions SmallOptions() {
    ReconstructOptions o;
    o.references = 3;
    o.max_neighbours = 8;
    return o;
  }

  static testing::TempDir* dir_;
  static Dataset* dataset_;
  static CameraSet* truth_cameras_;
  static TruthSurface* truth_;
};
testing::TempDir* SimulatedArc::dir_ = nullptr;
Dataset* SimulatedArc::dataset_ = nullptr;
CameraSet* SimulatedArc::truth_cameras_ = nullptr;
TruthSurface* SimulatedArc::truth_ = nullptr;

TEST_F(SimulatedArc, FilterConcentratesOnTheTruthAndItsIntervalsHoldIt) {
  const ReconstructOptions o;
  const RayScene truth = TruthScene();
  DepthFilter filter(o.filter, View(5, o), GroundZ(), 7);
  const DepthAccuracy prior = EvaluateDepthMap(filter.Estimate(), truth, 2);
  for (int k : {6, 4, 7, 3, 8, 2, 9, 1}) filter.Update(View(k, o));
  const DepthMap map = filter.Estimate();
  const DepthAccuracy after = EvaluateDepthMap(map, truth, 2);
  ASSERT_GT(after.pixels, 10000u);
  // From the uniform prior (tens of metres) to a couple of GSDs at the median over all pixels, faint ones
  // included (measured: 61 m -> 1.45 m at ~1 m GSD).
  EXPECT_GT(prior.height_error.median, 20.0);
  EXPECT_LT(after.height_error.median, 2.5);
  EXPECT_LT(after.height_error.median, prior.height_error.median / 20);
  // The 90 % intervals are neither overconfident nor vacuous.
  EXPECT_GT(after.inside_depth_interval, 0.85);
  EXPECT_LT(after.inside_depth_interval, 0.98);
  // Pixels whose LE90 is small are accurate.
  std::vector<float> confident;
  const Eigen::Matrix3d k_inv = map.K.inverse();
  const Rigid3d world_from_cam = map.cam_from_world.Inverse();
  for (int v = 0; v < map.height; v += 2)
    for (int u = 0; u < map.width; u += 2) {
      const std::size_t pix = std::size_t(v) * map.width + u;
      if (!(map.le90[pix] < 2.0f)) continue;
      const Eigen::Vector3d dir = world_from_cam.rotation * (k_inv * Eigen::Vector3d(u, v, 1));
      const RayHit hit = truth.Intersect(world_from_cam.translation.cast<float>(), dir.normalized().cast<float>());
      if (hit.valid()) confident.push_back(float(std::abs((map.depth[pix] - hit.t / dir.norm()) * dir.z())));
    }
  std::printf("prior median %.2f m; after: median %.3f m, mean %.3f m, inside 90%% interval %.3f, LE90 %.3f; "
              "%zu confident pixels, median %.3f m\n", prior.height_error.median, after.height_error.median,
              after.height_error.mean, after.inside_depth_interval, after.inside_le90, confident.size(),
              confident.empty() ? 0.0 : Summarise(confident).median);
  ASSERT_GT(confident.size(), 50u);
  EXPECT_LT(Summarise(confident).median, 0.6);

}

// A frame in which no depth of a pixel finds a good match (its surface hidden there) tells the pixel
// nothing: with the bar above every correlation the filter learns nothing; off (the default) or at 0.7 it
// does.
TEST_F(SimulatedArc, FramesWithoutAGoodMatchAreSkippedForThePixel) {
  const RayScene truth = TruthScene();
  auto run = [&](double min_match_ncc, double* informed) {
    ReconstructOptions o;
    o.filter.min_match_ncc = min_match_ncc;
    DepthFilter filter(o.filter, View(5, o), GroundZ(), 7);
    *informed = 0;
    for (int k : {6, 4, 7, 3}) *informed = std::max(*informed, filter.Update(View(k, o)).informed_fraction);
    return EvaluateDepthMap(filter.Estimate(), truth, 2).height_error.median;
  };
  double informed_never = 0, informed_off = 0, informed_bar = 0;
  const double never = run(0.999, &informed_never);
  const double off = run(ReconstructOptions().filter.min_match_ncc, &informed_off);
  const double bar = run(0.7, &informed_bar);
  std::printf("median height error: bar 0.999 %.2f m (informed %.3f), off %.2f m (%.3f), bar 0.7 %.2f m (%.3f)\n",
              never, informed_never, off, informed_off, bar, informed_bar);
  EXPECT_LT(informed_never, 0.05);
  EXPECT_GT(never, 10.0);
  EXPECT_GT(informed_off, 0.5);
  EXPECT_GT(informed_bar, 0.5);
  EXPECT_LT(informed_bar, informed_off);  // some frames skipped for some pixels
  EXPECT_LT(off, 4.0);
  EXPECT_LT(bar, 4.0);
}

TEST_F(SimulatedArc, FilterGivesTheSameResultOnOneAndTwoThreads) {
  const ReconstructOptions o;
  auto run = [&](int threads) {
    tbb::task_arena arena(threads);
    DepthMap map;
    arena.execute([&] {
      DepthFilter filter(o.filter, View(5, o), GroundZ(), 3);
      for (int k : {6, 4, 7}) filter.Update(View(k, o));
      map = filter.Estimate();
    });
    return map;
  };
  const DepthMap a = run(1), b = run(2);
  ASSERT_EQ(a.depth.size(), b.depth.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < a.depth.size(); ++i)
    differ += !(a.depth[i] == b.depth[i] || (std::isnan(a.depth[i]) && std::isnan(b.depth[i])));
  EXPECT_EQ(differ, 0u);
}

TEST_F(SimulatedArc, ReconstructionWritesEveryProductInTheCrs) {
  testing::TempDir out;
  const ReconstructOptions o = SmallOptions();
  ReconstructResult r = Reconstruct(o, *dataset_, *truth_cameras_, 2);
  ASSERT_EQ(r.depth_maps.size(), 3u);
  EXPECT_GT(r.report.points, 20000u);
  EXPECT_GT(r.report.megapixels_per_second, 0.0);
  const MeshAccuracy acc = EvaluateMesh(r.mesh, r.grid, *truth_);
  EXPECT_GT(acc.all.count, 2000u);
  EXPECT_LT(acc.all.median, 0.6);  // ~1 m GSD here
  EXPECT_GT(acc.inside_dem_le90, 0.8);  // the DEM's uncertainty raster holds the truth about 9 times in 10
  EXPECT_LT(acc.inside_dem_le90, 0.995);
  WriteReconstruction(out.path(), o, *dataset_, r);

  const PointCloud cloud = ReadLas(out / "cloud.las");
  EXPECT_EQ(cloud.size(), r.report.points);
  for (const char* name : {"le90", "ce90", "cov_zz", "mean_dz", "views"}) EXPECT_NE(cloud.FindScalar(name), nullptr) << name;
  EXPECT_NE(cloud.crs_wkt.find("32617"), std::string::npos);
  // Coordinates are the CRS's: near the simulated city's UTM position.
  EXPECT_NEAR(cloud.Bounds().center().x(), dataset_->origin.x(), 1000);
  const TriangleMesh mesh = ReadPlyMesh(out / "mesh.ply");
  EXPECT_EQ(mesh.faces.size(), r.mesh.faces.size());
  EXPECT_NEAR(mesh.Bounds().center().y(), dataset_->origin.y(), 1000);
  const Raster dem = ReadRaster(out / "dem.tif");
  ASSERT_TRUE(dem.geo_transform.has_value());
  EXPECT_DOUBLE_EQ(dem.geo_transform->gt[1], o.surface.spacing_m);
  EXPECT_EQ(dem.nodata[0], -9999.0);
  EXPECT_FALSE(dem.crs_wkt.empty());
  EXPECT_TRUE(std::filesystem::exists(out / "dem_le90.tif"));
  ASSERT_FALSE(r.report.dted_file.empty());
  EXPECT_EQ(ReadRasterInfo(out / r.report.dted_file).driver, "DTED");
  EXPECT_TRUE(std::filesystem::exists(out / "reconstruct_report.json"));
  EXPECT_TRUE(std::filesystem::exists(out / "mesh.obj"));

  // Depth maps come back with their camera and every uncertainty band.
  const DepthMap& m0 = r.depth_maps[0];
  const StoredDepthMap back = ReadDepthMap(out / "depth" / fmt::format("frame_{:06d}.tif", m0.frame_id));
  EXPECT_EQ(back.map.frame_id, m0.frame_id);
  EXPECT_TRUE(back.map.K.isApprox(m0.K));
  EXPECT_LT((back.map.cam_from_world.translation - m0.cam_from_world.translation).norm(), 1e-9);
  EXPECT_TRUE((back.world_origin - dataset_->origin).isZero());
  std::size_t same = 0, valid = 0;
  for (std::size_t i = 0; i < m0.depth.size(); ++i) {
    if (!(m0.depth[i] > 0)) continue;
    ++valid;
    same += back.map.depth[i] == m0.depth[i] && back.map.depth_hi[i] == m0.depth_hi[i] && back.map.depth_std[i] == m0.depth_std[i] &&
            back.map.ce90[i] == m0.ce90[i];
  }
  EXPECT_GT(valid, 1000u);
  EXPECT_EQ(same, valid);
  const cv::Mat picture = ReadImage(out / "depth" / fmt::format("frame_{:06d}.png", m0.frame_id));
  EXPECT_EQ(picture.cols, 2 * m0.width + 8);

  // The uncertainty's calibration from the files equals the in-memory one; after a planted similarity of
  // the truth it holds only when the similarity is given.
  const std::filesystem::path truth_ply = dir_->path() / "truth" / "mesh.ply";
  std::vector<const DepthMap*> maps;
  for (const DepthMap& m : r.depth_maps) maps.push_back(&m);
  const RayScene scene = TruthScene();
  const DepthAccuracy direct = EvaluateDepthMaps(maps, scene, 2);
  const UncertaintyCalibration from_files = EvaluateUncertainty(out / "depth", truth_ply, std::nullopt, 2);
  EXPECT_EQ(from_files.per_map.size(), 3u);
  EXPECT_EQ(from_files.pooled.pixels, direct.pixels);
  EXPECT_NEAR(from_files.pooled.inside_depth_interval, direct.inside_depth_interval, 1e-9);
  EXPECT_GT(direct.inside_depth_interval, 0.7);
  EXPECT_GT(direct.gaussian_coverage[3], 0.5);
  EXPECT_LE(direct.gaussian_coverage[0], direct.gaussian_coverage[5]);
  const Sim3d moved(1.002, Eigen::Quaterniond(Eigen::AngleAxisd(0.01, Eigen::Vector3d(0.2, 0.3, 1).normalized())),
                    Eigen::Vector3d(30, -20, 5));
  TriangleMesh truth_moved = ReadPlyMesh(truth_ply);
  for (auto& v : truth_moved.vertices) v = moved * v;
  WritePlyMesh(out / "truth_moved.ply", truth_moved);
  const UncertaintyCalibration with = EvaluateUncertainty(out / "depth", out / "truth_moved.ply", moved, 2);
  const UncertaintyCalibration without = EvaluateUncertainty(out / "depth", out / "truth_moved.ply", std::nullopt, 2);
  std::printf("90 %% intervals hold %.3f of true depths (Gaussian 90 %%: %.3f, |err|/std median %.2f); moved truth: %.3f with the "
              "similarity, %.3f without\n", direct.inside_depth_interval, direct.gaussian_coverage[3], direct.median_normalised_error,
              with.pooled.inside_depth_interval, without.pooled.inside_depth_interval);
  EXPECT_TRUE(with.georegistered);
  EXPECT_NEAR(with.pooled.inside_depth_interval, direct.inside_depth_interval, 0.02);
  EXPECT_NEAR(with.pooled.height_error.median, 1.002 * direct.height_error.median, 0.05);
  EXPECT_LT(without.pooled.inside_depth_interval, direct.inside_depth_interval - 0.3);

  // A TIFF without its JSON, or a folder without maps, is refused naming the file.
  std::filesystem::remove(out / "depth" / fmt::format("frame_{:06d}.json", m0.frame_id));
  auto expect_file_error = [](auto&& call, const std::string& needle) {
    try {
      call();
      ADD_FAILURE() << "no FileError for " << needle;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_file_error([&] { ReadDepthMap(out / "depth" / fmt::format("frame_{:06d}.tif", m0.frame_id)); }, "needs its JSON");
  expect_file_error([&] { EvaluateUncertainty(out.path(), truth_ply, std::nullopt); }, "no depth maps");
}

TEST_F(SimulatedArc, FramesWhoseImagesDoNotReadAreSkippedAndListed) {
  Dataset ds = *dataset_;
  ds.frames[4].image = "frames/missing.png";
  testing::WriteBytes(ds.Resolve("frames/broken.png"), "\x89PNG\r\n\x1a\n but nothing else");
  ds.frames[7].image = "frames/broken.png";
  const ReconstructResult r = Reconstruct(SmallOptions(), ds, *truth_cameras_, 2);
  int skipped = 0;
  for (const std::string& w : r.report.warnings)
    if (w.find("skipped") != std::string::npos) {
      ++skipped;
      EXPECT_TRUE(w.find(fmt::format("frame {}:", ds.frames[4].id)) == 0 || w.find(fmt::format("frame {}:", ds.frames[7].id)) == 0) << w;
    }
  EXPECT_EQ(skipped, 2);
  ASSERT_FALSE(r.report.references.empty());
  for (const auto& ref : r.report.references)
    for (auto id : ref.neighbours) EXPECT_TRUE(id != ds.frames[4].id && id != ds.frames[7].id) << id;
  EXPECT_GT(r.cloud.size(), 1000u);
}

TEST_F(SimulatedArc, FramesWithoutCamerasAreSkippedAndLoneReferencesReported) {
  CameraSet cams = *truth_cameras_;
  for (int k = 6; k < 12; ++k) cams.cam_from_world.erase(dataset_->frames[k].id);
  ReconstructOptions o = SmallOptions();
  o.references = 2;
  o.max_baseline_deg = 20;
  const ReconstructResult r = Reconstruct(o, *dataset_, cams, 2);
  ASSERT_FALSE(r.report.warnings.empty());
  EXPECT_NE(r.report.warnings[0].find("6 of 12 frames have no camera"), std::string::npos);
  // Only the frames with cameras feed the filters.
  for (const auto& ref : r.report.references)
    for (auto id : ref.neighbours) EXPECT_LT(id, dataset_->frames[6].id);

  CameraSet lone = *truth_cameras_;
  for (int k = 1; k < 12; ++k) lone.cam_from_world.erase(dataset_->frames[k].id);
  EXPECT_THROW(Reconstruct(o, *dataset_, lone, 2), Error);
}

TEST(Surface, GridsATwoLevelCloudIntoStepsWithSteepFacets) {
  PointCloud cloud;
  ScalarField le90{"le90", {}};
  for (double x = 0.25; x < 40; x += 0.5)
    for (double y = 0.25; y < 40; y += 0.5) {
      if (x > 30 && y > 30) continue;  // a hole
      const bool roof = x > 10 && x < 20 && y > 10 && y < 20;
      cloud.xyz.emplace_back(x, y, roof ? 12.0 : 2.0);
      le90.values.push_back(0.3f);
    }
  cloud.scalars.push_back(le90);
  SurfaceOptions o;
  o.fill_cells = 3;
  const HeightGrid g = GridCloud(o, cloud);
  EXPECT_EQ(g.cols, 40);
  EXPECT_EQ(g.rows, 40);
  EXPECT_FLOAT_EQ(g.at(15, 25), 12.0f);  // row 25 is y in (14, 15]
  EXPECT_FLOAT_EQ(g.at(5, 5), 2.0f);
  // The hole is filled 3 cells in from its edges, and no farther.
  EXPECT_FALSE(std::isnan(g.at(31, 8)));
  EXPECT_TRUE(std::isnan(g.at(37, 3)));
  const TriangleMesh mesh = MeshFromGrid(g);
  mesh.CheckConsistent();
  int steep = 0;
  for (const auto& f : mesh.faces) {
    const Eigen::Vector3d n = (mesh.vertices[f[1]] - mesh.vertices[f[0]]).cross(mesh.vertices[f[2]] - mesh.vertices[f[0]]);
    EXPECT_GT(n.z(), 0) << "faces wind counter-clockwise seen from above";
    steep += n.normalized().z() < 0.2;
  }
  EXPECT_GT(steep, 40);  // the roof's four walls
  const Raster dem = DemRaster(g, Eigen::Vector3d(500000, 4400000, 100), "EPSG:32617");
  EXPECT_DOUBLE_EQ(dem.geo_transform->gt[0], 500000.0);
  EXPECT_DOUBLE_EQ(dem.geo_transform->gt[3], 4400040.0);
  EXPECT_FLOAT_EQ(dem.bands[0].at<float>(25, 15), 112.0f);
  EXPECT_FLOAT_EQ(dem.bands[0].at<float>(3, 37), -9999.0f);
}

// A DEM cell's LE90 takes in the step its surface may lie across: a cell whose points, moved by their
// CE90 (1 m), can reach the far side of a 10 m step carries the step; farther cells keep the points' LE90.
TEST(Surface, CellsBesideAStepCarryItInTheirUncertainty) {
  PointCloud cloud;
  ScalarField le90{"le90", {}}, ce90{"ce90", {}};
  for (double x = 0.25; x < 30; x += 0.5)
    for (double y = 0.25; y < 10; y += 0.5) {
      cloud.xyz.emplace_back(x, y, x >= 15 ? 12.0 : 2.0);
      le90.values.push_back(0.4f);
      ce90.values.push_back(1.0f);
    }
  cloud.scalars = {le90, ce90};
  const HeightGrid g = GridCloud(SurfaceOptions(), cloud);
  auto le90_at = [&](int col) { return g.le90[std::size_t(5) * g.cols + col]; };
  EXPECT_NEAR(le90_at(5), 0.4f, 1e-5);   // 10 m from the step
  EXPECT_NEAR(le90_at(25), 0.4f, 1e-5);
  for (int col : {13, 14, 15, 16}) EXPECT_NEAR(le90_at(col), std::hypot(0.4f, 10.0f), 1e-4) << "column " << col;
  EXPECT_NEAR(le90_at(12), 0.4f, 1e-5);  // its points 2-3 m from the step: beyond 1 m
  // Without a CE90 in the cloud there is no horizontal error to carry: the points' LE90 stays.
  PointCloud no_ce90 = cloud;
  no_ce90.scalars.pop_back();
  EXPECT_NEAR(GridCloud(SurfaceOptions(), no_ce90).le90[std::size_t(5) * g.cols + 14], 0.4f, 1e-5);
  // Hidden ground beside the step, hole-filled from the lower side: its LE90 grows from the measured edge
  // (one spacing per cell) and does not take the step in.
  PointCloud hidden;
  ScalarField hidden_le90{"le90", {}}, hidden_ce90{"ce90", {}};
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (cloud.xyz[i].x() >= 13 && cloud.xyz[i].x() < 15) continue;
    hidden.xyz.push_back(cloud.xyz[i]);
    hidden_le90.values.push_back(0.4f);
    hidden_ce90.values.push_back(1.0f);
  }
  hidden.scalars = {hidden_le90, hidden_ce90};
  const HeightGrid h = GridCloud(SurfaceOptions(), hidden);
  for (int col : {13, 14}) {
    const std::size_t cell = std::size_t(5) * h.cols + col;
    EXPECT_EQ(h.count[cell], 0) << "column " << col;
    EXPECT_NEAR(h.height[cell], 2.0f, 1e-4) << "column " << col;
    EXPECT_LT(h.le90[cell], 3.0f) << "column " << col;
  }
  EXPECT_GT(h.le90[std::size_t(5) * h.cols + 15], 10.0f);  // the roof's edge still carries the step
}

// A hole beside a wall (ground the building hides from the views) takes the ground's height, not the
// roof's, and a hole inside the roof still takes the roof's.
TEST(Surface, HolesBesideAStepTakeItsLowerSide) {
  PointCloud cloud;
  for (double x = 0.25; x < 30; x += 0.5)
    for (double y = 0.25; y < 20; y += 0.5) {
      const bool roof = x >= 10 && x < 20;
      if (x >= 6 && x < 10) continue;             // 4 m of hidden ground west of the wall
      if (x >= 14 && x < 16 && y >= 8 && y < 12) continue;  // a 2 x 4 m hole in the roof
      cloud.xyz.emplace_back(x, y, roof ? 25.0 : 3.0);
    }
  SurfaceOptions o;
  const HeightGrid g = GridCloud(o, cloud);
  ASSERT_EQ(g.cols, 30);
  for (int col = 6; col < 10; ++col) {
    EXPECT_NEAR(g.at(col, 10), 3.0f, 1e-4) << "hidden ground, column " << col;
  }
  EXPECT_NEAR(g.at(14, 10), 25.0f, 1e-4);
  EXPECT_NEAR(g.at(15, 10), 25.0f, 1e-4);
  // The plain mean of the neighbours (a step far below fill_step_m) is kept on gentle ground.
  o.fill_step_m = 100;
  const HeightGrid mixed = GridCloud(o, cloud);
  EXPECT_GT(mixed.at(9, 10), 3.5f);  // without the rule, the roof leaks into the hidden ground
}

// A cell whose points split at a vertical gap holds two surfaces: it takes one of them, never a height in
// the gap, the upper when it holds upper_cluster_share (0.3) of the weight.
TEST(Surface, ACellSplitByAGapTakesOneOfItsSurfaces) {
  PointCloud cloud;
  auto add = [&](double x, double z, int count) {
    for (int i = 0; i < count; ++i) cloud.xyz.emplace_back(x, 0.5, z + 0.01 * i);
  };
  add(0.5, 2.0, 6), add(0.5, 10.0, 4);  // 40 % above a 8 m gap: the upper surface
  add(1.5, 2.0, 8), add(1.5, 10.0, 2);  // 20 %: the lower one
  add(2.5, 2.0, 5), add(2.5, 4.0, 5);   // a 2 m step is no gap: the median of all
  SurfaceOptions o;
  o.fill_cells = 0;
  const HeightGrid g = GridCloud(o, cloud);
  ASSERT_EQ(g.cols, 3);
  EXPECT_NEAR(g.at(0, 0), 10.01f, 1e-4);
  EXPECT_NEAR(g.at(1, 0), 2.03f, 1e-4);
  EXPECT_NEAR(g.at(2, 0), 2.04f, 1e-4);
}

TEST(Surface, DtedTileCarriesTheDemHeights) {
  testing::TempDir dir;
  PointCloud cloud;
  for (double x = 0; x < 300; x += 1)
    for (double y = 0; y < 300; y += 1) cloud.xyz.emplace_back(x, y, 25.0);
  const HeightGrid g = GridCloud({}, cloud);
  // Columbus, Ohio in UTM 17N; heights of 25 + 200 m.
  const Eigen::Vector3d origin(330000, 4420000, 200);
  const std::string name = WriteDtedTile(dir.path(), g, origin, "EPSG:32617");
  const Geodetic centre = ProjectedCrs("EPSG:32617").GeodeticFromProjected(origin + Eigen::Vector3d(150, 150, 0));
  EXPECT_EQ(name, fmt::format("n{:02d}w{:03d}.dt2", int(std::floor(RadToDeg(centre.lat))), -int(std::floor(RadToDeg(centre.lon)))));
  const Raster tile = ReadRaster(dir / name);
  EXPECT_EQ(tile.width(), 3601);
  int valid = 0;
  for (int r = 0; r < tile.height(); ++r)
    for (int c = 0; c < tile.width(); ++c) {
      const double v = tile.bands[0].type() == CV_16S ? tile.bands[0].at<std::int16_t>(r, c) : tile.bands[0].at<float>(r, c);
      if (v > -1000) {
        EXPECT_EQ(v, 225);
        ++valid;
      }
    }
  EXPECT_GT(valid, 50);  // 300 m is ~10 x 12 arc-seconds
}

TEST(ReconstructOptions, BadValuesNameTheField) {
  ReconstructOptions o;
  o.filter.particles = 1;
  EXPECT_THROW(o.Check(), InvalidOption);
  o = {};
  o.scale = 0;
  EXPECT_THROW(o.Check(), InvalidOption);
  testing::ExpectCheckRejects<ReconstructOptions>("surface.spacing_m", [](ReconstructOptions& r) { r.surface.spacing_m = -1; });
  testing::ExpectCheckRejects<ReconstructOptions>("filter.min_match_ncc", [](ReconstructOptions& r) { r.filter.min_match_ncc = 1; });
  testing::ExpectCheckRejects<ReconstructOptions>("filter.min_match_ncc", [](ReconstructOptions& r) { r.filter.min_match_ncc = -1.5; });
  o = {};
  o.fusion.max_le90_m = 0;
  EXPECT_THROW(o.Check(), InvalidOption);
}

}  // namespace
}  // namespace wami

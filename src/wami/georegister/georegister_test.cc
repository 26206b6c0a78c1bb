#include "wami/georegister/georegister.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/random.h"
#include "wami/io/cameras_io.h"
#include "wami/georegister/test_town.h"
#include "wami/sensor/attitude.h"
#include "wami/sensor/camera.h"

namespace wami {
namespace {

Sim3d Planted(double dx, double dy, double dz, double heading_deg, double tilt_deg, double scale, const Eigen::Vector3d& about) {
  const Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(heading_deg * M_PI / 180, Eigen::Vector3d::UnitZ())) *
                               Eigen::Quaterniond(Eigen::AngleAxisd(tilt_deg * M_PI / 180, Eigen::Vector3d(1, 0.5, 0).normalized()));
  // about `about`: p' = about + d + s R (p - about)
  const Sim3d to(1, Eigen::Quaterniond::Identity(), about + Eigen::Vector3d(dx, dy, dz));
  const Sim3d from(1, Eigen::Quaterniond::Identity(), -about);
  return to * Sim3d(scale, q, Eigen::Vector3d::Zero()) * from;
}

std::vector<Eigen::Vector3d> CheckPoints(const PointCloud& pc) {
  std::vector<Eigen::Vector3d> v;
  for (std::size_t i = 0; i < pc.size(); i += 97) v.push_back(pc.xyz[i]);
  return v;
}

constexpr char kUtm[] = "EPSG:32617";
const Eigen::Vector3d kCentre(329000, 4425000, 0);

GeoregisterOptions FastOptions() {
  GeoregisterOptions o;
  o.bootstrap = 4;
  return o;
}

TEST(AltitudeGrid, WeightedMeanStdAndMask) {
  std::vector<Eigen::Vector3d> pts;
  for (double y = 0; y < 20; y += 0.25)
    for (double x = 0; x < 20; x += 0.25) pts.emplace_back(x, y, x < 10 ? 5.0 : 15.0);
  const GridSpec spec = GridSpec::Covering({-10, 0}, {30, 20}, 1.0);
  const AltitudeGrid g = BuildAltitudeGrid(pts, spec, 3.0);
  auto at = [&](double x, double y) {
    const Eigen::Vector2d u = spec.CellAt({x, y});
    return g.Index(int(std::lround(u.x())), int(std::lround(u.y())));
  };
  EXPECT_NEAR(g.altitude[at(3.5, 10.5)], 5.0, 1e-5);
  EXPECT_NEAR(g.altitude_std[at(3.5, 10.5)], 0.0, 1e-3);
  EXPECT_NEAR(g.altitude[at(16.5, 10.5)], 15.0, 1e-5);
  // At the step the mean lies between and the spread is large.
  EXPECT_GT(g.altitude_std[at(9.5, 10.5)], 3.0);
  EXPECT_NEAR(g.altitude[at(9.5, 10.5)] + g.altitude[at(10.5, 10.5)], 20.0, 1.0);
  EXPECT_LT(g.CentroidOffset(at(3.5, 10.5)), 0.01);
  EXPECT_GT(g.CentroidOffset(at(-1.5, 10.5)), 1.0);  // one-sided support at the edge
  // 3 m beyond the last point nothing is in reach.
  EXPECT_EQ(g.mask[at(-4.5, 10.5)], 0);
  EXPECT_EQ(g.mask[at(-2.5, 10.5)], 1);
  EXPECT_TRUE(std::isnan(g.altitude[at(-4.5, 10.5)]));
  const AltitudeGrid c = Downsample(g);
  EXPECT_EQ(c.spec.spacing, 2.0);
  EXPECT_NEAR(c.altitude[c.Index(int((3.0 - c.spec.left) / 2), int((c.spec.top - 11.0) / 2))], 5.0, 1e-5);
}

TEST(MutualInformation, InvariantToShiftAndReversal) {
  Rng rng(3);
  std::vector<float> a(5000), noise(5000);
  for (std::size_t i = 0; i < a.size(); ++i) a[i] = float(rng.Uniform(0, 10)), noise[i] = float(rng.Uniform(0, 10));
  auto mi = [&](const std::vector<float>& x, const std::vector<float>& y) {
    const Binning bx = Binning::FromQuantiles(x, 16), by = Binning::FromQuantiles(y, 16);
    JointHistogram h(16, 16);
    for (std::size_t i = 0; i < x.size(); ++i) h.Add(bx.Position(x[i]), by.Position(y[i]));
    return h.MutualInformation();
  };
  std::vector<float> shifted = a, reversed = a;
  for (float& v : shifted) v += 100;
  for (float& v : reversed) v = 50 - 2 * v;
  const double self = mi(a, a);
  EXPECT_GT(self, 1.5);
  EXPECT_NEAR(mi(a, shifted), self, 1e-6);
  EXPECT_NEAR(mi(a, reversed), self, 0.05);
  EXPECT_LT(mi(a, noise), 0.1);
}

TEST(NelderMead, FindsMinimumOfQuadratic) {
  const auto f = [](const Eigen::VectorXd& x) { return (x - Eigen::Vector3d(1, -2, 0.5)).squaredNorm(); };
  const Eigen::VectorXd x = NelderMead(f, Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones(), 500, 1e-6);
  EXPECT_NEAR(x[0], 1, 1e-4);
  EXPECT_NEAR(x[1], -2, 1e-4);
  EXPECT_NEAR(x[2], 0.5, 1e-4);
}

// The model (dense, with walls) arrives displaced by a planted similarity; registration recovers it.
TEST(Georegister, RecoversPlantedSimilarity) {
  const Town town = MakeTown(150, 45, 11);
  PointCloud ref = SampleTown(town, 160, 2.1, 0.1, false, 1, kCentre);
  PointCloud model = SampleTown(town, 140, 0.7, 0.15, true, 2, kCentre);
  ref.crs_wkt = model.crs_wkt = kUtm;
  const Eigen::Vector3d about = kCentre + Eigen::Vector3d(10, -20, 210);
  const Sim3d model_from_truth = Planted(24, -17, 6, 1.6, 0.03, 1.004, about);
  const std::vector<Eigen::Vector3d> check = CheckPoints(model);
  ApplySimilarity(model_from_truth, &model);
  const GeoregisterResult r = Georegister(FastOptions(), model, ref, 2);
  const Sim3d truth = model_from_truth.Inverse();
  std::vector<Eigen::Vector3d> moved;
  for (const auto& p : check) moved.push_back(model_from_truth * p);
  const TransformDifference d = CompareTransforms(r.report.ref_from_model, truth, moved);

  EXPECT_LT(d.horizontal_rms_m, 0.15) << r.report.ToJson().dump(1);
  EXPECT_LT(d.vertical_rms_m, 0.05);
  // A 280 m tile whose model has walls (LIDAR has none): heading and scale are the weakest (0.014 deg and
  // 7e-5 here, 0.04 m at the tile's edge); the 700 m simulator tile is measured in docs/benchmarks.md.
  EXPECT_LT(d.rotation_deg, 0.03);
  EXPECT_LT(d.scale_error, 3e-4);
  EXPECT_FALSE(r.report.low_confidence) << r.report.ToJson().dump(1);
  // The bootstrap uncertainty is of the order of the actual error, not orders of magnitude off.
  EXPECT_GT(r.report.uncertainty.horizontal_rms_m, 0.0);
  EXPECT_LT(r.report.uncertainty.horizontal_rms_m, 0.3);
  // The coarse search alone is within a few cells.
  EXPECT_LT((r.report.search_offset_m - Eigen::Vector2d(-24, 17)).norm(), 2.0);  // the inverse of the planted shift
}

TEST(Georegister, JointSearchBaselineAgrees) {
  const Town town = MakeTown(150, 45, 12);
  PointCloud ref = SampleTown(town, 160, 2.1, 0.1, false, 3, kCentre);
  PointCloud model = SampleTown(town, 140, 0.8, 0.15, false, 4, kCentre);
  const Sim3d model_from_truth = Planted(-13, 9, -4, 0.4, 0, 1.0, kCentre + Eigen::Vector3d(0, 0, 210));
  const std::vector<Eigen::Vector3d> check = CheckPoints(model);
  ApplySimilarity(model_from_truth, &model);
  GeoregisterOptions o = FastOptions();
  o.search = "joint";
  o.bootstrap = 0;
  const GeoregisterResult r = Georegister(o, model, ref, 2);
  std::vector<Eigen::Vector3d> moved;
  for (const auto& p : check) moved.push_back(model_from_truth * p);
  const TransformDifference d = CompareTransforms(r.report.ref_from_model, model_from_truth.Inverse(), moved);
  EXPECT_LT(d.horizontal_rms_m, 0.2) << r.report.ToJson().dump(1);
  EXPECT_LT(d.vertical_rms_m, 0.05);
}

TEST(Georegister, WorksInFeet) {
  // Oregon Lambert, international feet: the same town with every coordinate in feet.
  const Town town = MakeTown(150, 45, 13);
  const double ft = 0.3048;
  const Eigen::Vector3d centre_ft(4.25e6, 8.7e5, 0);
  auto to_feet = [&](PointCloud pc) {
    for (auto& p : pc.xyz) p = p / ft;
    return pc;
  };
  PointCloud ref = to_feet(SampleTown(town, 160, 2.1, 0.1, false, 5, centre_ft * ft));
  PointCloud model = to_feet(SampleTown(town, 140, 0.8, 0.15, false, 6, centre_ft * ft));
  ref.crs_wkt = model.crs_wkt = "EPSG:2992";
  const Sim3d model_from_truth = Planted(30 / ft, 12 / ft, 3 / ft, -1.0, 0, 0.998, centre_ft + Eigen::Vector3d(0, 0, 700));
  const std::vector<Eigen::Vector3d> check = CheckPoints(model);
  ApplySimilarity(model_from_truth, &model);
  const GeoregisterResult r = Georegister(FastOptions(), model, ref, 2);
  EXPECT_NEAR(r.report.metres_per_unit, ft, 1e-9);
  std::vector<Eigen::Vector3d> moved;
  for (const auto& p : check) moved.push_back(model_from_truth * p);
  const TransformDifference d = CompareTransforms(r.report.ref_from_model, model_from_truth.Inverse(), moved);
  EXPECT_LT(d.horizontal_rms_m * ft, 0.15) << r.report.ToJson().dump(1);  // CRS units -> metres
  EXPECT_LT(d.vertical_rms_m * ft, 0.05);
  EXPECT_LT(d.scale_error, 2e-4);
}

// What the model holds and the LIDAR does not (cars parked between the two epochs, here 500 of them)
// stands above it: over every cell it pulls the model's heights down by centimetres; over the cells flat
// in both grids it does not.
TEST(Georegister, HeightsAndTiltsComeFromTheFlatCells) {
  const Town town = MakeTown(150, 45, 14);
  std::vector<Eigen::AlignedBox2d> cars;
  Rng rng(8);
  while (cars.size() < 500) {
    const Eigen::Vector2d c(rng.Uniform(-140, 140), rng.Uniform(-140, 140)), h = rng.Uniform(0, 1) < 0.5 ? Eigen::Vector2d(2.25, 0.9) : Eigen::Vector2d(0.9, 2.25);
    if (town.Height(c.x(), c.y()) < 205) cars.emplace_back(c - h, c + h);
  }
  auto with_cars = [&](double x, double y) {
    double z = town.Height(x, y);
    for (const auto& car : cars)
      if (car.contains(Eigen::Vector2d(x, y))) z = std::max(z, town.Height(car.center().x(), car.center().y()) + 1.5);
    return z;
  };
  PointCloud ref = SampleTown(town, 160, 2.1, 0.1, false, 7, kCentre);
  PointCloud model;
  for (double y = -140; y < 140; y += 0.7)
    for (double x = -140; x < 140; x += 0.7) {
      const double px = x + rng.Uniform(-0.3, 0.3), py = y + rng.Uniform(-0.3, 0.3);
      model.xyz.push_back(kCentre + Eigen::Vector3d(px, py, with_cars(px, py) + rng.Normal(0.05)));
    }
  ref.crs_wkt = model.crs_wkt = kUtm;
  const Sim3d model_from_truth = Planted(12, -9, 4, 0.8, 0.02, 1.001, kCentre + Eigen::Vector3d(0, 0, 210));
  const std::vector<Eigen::Vector3d> check = CheckPoints(model);
  ApplySimilarity(model_from_truth, &model);
  std::vector<Eigen::Vector3d> moved;
  for (const auto& p : check) moved.push_back(model_from_truth * p);
  GeoregisterOptions every_cell = FastOptions();
  every_cell.flat_std_m = 0;
  const GeoregisterResult all = Georegister(every_cell, model, ref, 2);
  const GeoregisterResult flat = Georegister(FastOptions(), model, ref, 2);
  const TransformDifference d_all = CompareTransforms(all.report.ref_from_model, model_from_truth.Inverse(), moved);
  const TransformDifference d_flat = CompareTransforms(flat.report.ref_from_model, model_from_truth.Inverse(), moved);
  EXPECT_FALSE(all.report.flat_applied);
  ASSERT_TRUE(flat.report.flat_applied) << flat.report.ToJson().dump(1);
  EXPECT_GT(flat.report.flat_cells, 10000u);
  EXPECT_GT(d_all.vertical_rms_m, 0.03) << all.report.ToJson().dump(1);
  EXPECT_LT(d_flat.vertical_rms_m, 0.015) << flat.report.ToJson().dump(1);
  EXPECT_LT(d_flat.vertical_rms_m, 0.4 * d_all.vertical_rms_m);
  EXPECT_NEAR(flat.report.flat_vertical_step_m, d_all.vertical_rms_m, 0.02);
  // The horizontal stays the 7-DOF refinement's.
  EXPECT_LT(std::abs(d_flat.horizontal_rms_m - d_all.horizontal_rms_m), 0.01);
  EXPECT_LT(flat.report.uncertainty.vertical_rms_m, 0.01);
}

// A LIDAR too noisy for any cell to pass as flat: the heights stay every cell's, and a warning says so.
TEST(Georegister, WithoutFlatCellsTheHeightsStayEveryCells) {
  const Town town = MakeTown(150, 45, 15);
  PointCloud ref = SampleTown(town, 160, 2.1, 1.2, false, 9, kCentre);
  PointCloud model = SampleTown(town, 140, 0.8, 0.05, false, 10, kCentre);
  ref.crs_wkt = model.crs_wkt = kUtm;
  const GeoregisterResult r = Georegister(FastOptions(), model, ref, 2);
  EXPECT_FALSE(r.report.flat_applied);
  EXPECT_LT(r.report.flat_cells, 1000u);
  EXPECT_EQ(r.report.flat_vertical_step_m, 0.0);
  bool warned = false;
  for (const auto& w : r.report.warnings) warned |= w.find("flat cells") != std::string::npos;
  EXPECT_TRUE(warned) << r.report.ToJson().dump(1);
}

// A rotation the translation-only coarse search does not model smears its peak over a large tile; the
// same search at the solution's rotation says the answer is not ambiguous, so it is not flagged.
TEST(Georegister, ASmearedCoarsePeakIsMeasuredAgainAtTheSolution) {
  const Town town = MakeTown(600, 500, 5);
  PointCloud ref = SampleTown(town, 620, 2.1, 0.1, false, 1, kCentre);
  PointCloud model = SampleTown(town, 580, 1.5, 0.15, true, 2, kCentre);
  ref.crs_wkt = model.crs_wkt = kUtm;
  const Eigen::Vector3d about = kCentre + Eigen::Vector3d(0, 0, 210);
  const Sim3d model_from_truth = Planted(20, 10, 3, 2.9, 0.0, 1.004, about);
  const std::vector<Eigen::Vector3d> check = CheckPoints(model);
  ApplySimilarity(model_from_truth, &model);
  const GeoregisterResult r = Georegister(FastOptions(), model, ref, 2);
  EXPECT_LT(r.report.search_peak_ratio, 1.05);  // the coarse search alone would call it ambiguous
  EXPECT_GT(r.report.search_peak_ratio_at_solution, 1.5);
  EXPECT_FALSE(r.report.low_confidence) << r.report.ToJson().dump(1);
  std::vector<Eigen::Vector3d> moved;
  for (const auto& p : check) moved.push_back(model_from_truth * p);
  const TransformDifference d = CompareTransforms(r.report.ref_from_model, model_from_truth.Inverse(), moved);
  EXPECT_LT(d.horizontal_rms_m, 0.15);
  EXPECT_LT(d.rotation_deg, 0.03);
}

TEST(Georegister, FlatAreaIsLowConfidence) {
  Town flat;  // no blocks, and a plane without undulation: nothing fixes the horizontal offset
  PointCloud ref, model;
  for (double y = -150; y < 150; y += 2)
    for (double x = -150; x < 150; x += 2) ref.xyz.push_back(kCentre + Eigen::Vector3d(x, y, 200 + 0.01 * x));
  for (double y = -140; y < 140; y += 0.8)
    for (double x = -140; x < 140; x += 0.8) model.xyz.push_back(kCentre + Eigen::Vector3d(x + 5, y, 203 + 0.01 * x));
  ref.crs_wkt = model.crs_wkt = kUtm;
  const GeoregisterResult r = Georegister(FastOptions(), model, ref, 2);
  EXPECT_TRUE(r.report.low_confidence);
  bool flat_warning = false;
  for (const auto& w : r.report.warnings) flat_warning |= w.find("flat") != std::string::npos;
  EXPECT_TRUE(flat_warning);
}

TEST(Georegister, RefusesDisjointOrMismatchedInputs) {
  const Town town = MakeTown(150, 30, 14);
  PointCloud ref = SampleTown(town, 100, 2.1, 0.1, false, 7, kCentre);
  PointCloud far = SampleTown(town, 100, 1.0, 0.1, false, 8, kCentre + Eigen::Vector3d(5000, 0, 0));
  ref.crs_wkt = far.crs_wkt = kUtm;
  EXPECT_THROW(Georegister(FastOptions(), far, ref, 2), Error);
  PointCloud other = SampleTown(town, 100, 1.0, 0.1, false, 9, kCentre);
  other.crs_wkt = "EPSG:32618";
  EXPECT_THROW(Georegister(FastOptions(), other, ref, 2), Error);
  GeoregisterOptions bad;
  bad.grid_spacing_m = -1;
  EXPECT_THROW(bad.Check(), InvalidOption);
  bad = {};
  bad.search = "sideways";
  EXPECT_THROW(bad.Check(), InvalidOption);
  bad = {};
  bad.refine_tolerance_m = 0;
  EXPECT_THROW(bad.Check(), InvalidOption);
}

TEST(Georegister, TransformFileRoundTrips) {
  GeoregisterReport rep;
  rep.ref_from_model = Planted(20, -5, 3, 1.2, 0.05, 1.003, kCentre);
  const Sim3d back = SimilarityFromJson(nlohmann::json::parse(rep.TransformJson().dump()));
  EXPECT_LT((back.ToMatrix4() - rep.ref_from_model.ToMatrix4()).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_THROW(SimilarityFromJson(nlohmann::json{{"matrix", {{1, 0}}}}), Error);
  EXPECT_THROW(SimilarityFromJson(nlohmann::json::object()), Error);
}

TEST(Georegister, CamerasMoveWithTheModel) {
  const Sim3d t = Planted(20, -5, 3, 1.2, 0.05, 1.003, kCentre + Eigen::Vector3d(0, 0, 200));
  const Camera cam = Camera::Pinhole(640, 480, 2000, 320, 240);
  const Eigen::Vector3d origin = kCentre + Eigen::Vector3d(0, 0, 200);
  const Rigid3d pose(Eigen::Matrix3d(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX())), Eigen::Vector3d(10, -4, 1500));
  nlohmann::json cams = {{"schema", "wami.cameras"}, {"origin", {origin.x(), origin.y(), origin.z()}},
                         {"frames", {{{"frame", 0}, {"cam_from_world", PoseToJson(pose)}}}}};
  const nlohmann::json moved = TransformCameras(cams, t);
  const Rigid3d after = PoseFromJson(moved["frames"][0]["cam_from_world"]);
  for (const Eigen::Vector3d& x_world : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(100, -50, 20), Eigen::Vector3d(-80, 70, -5)}) {
    const Eigen::Vector3d x_crs = x_world + origin;
    const Eigen::Vector3d x_crs_moved = t * x_crs;
    const Eigen::Vector2d before_px = cam.Project(pose * x_world).value();
    const Eigen::Vector2d after_px = cam.Project(after * (x_crs_moved - origin)).value();
    EXPECT_LT((before_px - after_px).norm(), 1e-6);
  }
}

// The mount follows the frame's turn as the cameras see it: a turn about the vertical goes into it whole,
// a tilt averages out over an orbit's headings.
TEST(Georegister, RegisteredCamerasTakeTheFramesTurnIntoTheirMount) {
  const Eigen::Vector3d origin(329280, 4425364, 0);
  const Eigen::Matrix3d body_from_camera =
      (Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(0.002, Eigen::Vector3d::UnitY())).toRotationMatrix() *
      BodyFromCameraNominal();
  const Eigen::Matrix3d enu_from_ned = (Eigen::Matrix3d() << 0, 1, 0, 1, 0, 0, 0, 0, -1).finished();
  std::vector<Eigen::Matrix3d> world_from_body;
  nlohmann::json cams = {{"schema", "wami.cameras"}, {"origin", {origin.x(), origin.y(), origin.z()}}, {"frames", nlohmann::json::array()}};
  for (int k = 0; k < 36; ++k) {  // level flight round a full circle
    world_from_body.push_back(enu_from_ned * Eigen::AngleAxisd(k * M_PI / 18, Eigen::Vector3d::UnitZ()).toRotationMatrix());
    const Eigen::Matrix3d cam_from_world = (world_from_body.back() * body_from_camera).transpose();
    const Eigen::Vector3d centre(1500 * std::sin(k * M_PI / 18), 1500 * std::cos(k * M_PI / 18), 2300);
    cams["frames"].push_back({{"frame", k}, {"cam_from_world", PoseToJson(Rigid3d(cam_from_world, -cam_from_world * centre))}});
  }
  cams["body_from_camera"] = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) cams["body_from_camera"].push_back({body_from_camera(i, 0), body_from_camera(i, 1), body_from_camera(i, 2)});
  auto mount_of = [](const nlohmann::json& doc) { return Matrix3FromJson(doc["body_from_camera"]); };
  const double yaw = 0.03 * M_PI / 180, tilt = 0.02 * M_PI / 180;
  const Eigen::Vector3d about = origin + Eigen::Vector3d(0, 0, 200);
  auto turned_by = [&](const Eigen::Matrix3d& r) {
    return Sim3d(1, Eigen::Quaterniond::Identity(), about) * Sim3d(1, Eigen::Quaterniond(r), Eigen::Vector3d(0.4, -0.3, 0.1)) *
           Sim3d(1, Eigen::Quaterniond::Identity(), -about);
  };
  // About the vertical: every registered camera is its INS attitude times the new mount.
  const Eigen::Matrix3d q = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const nlohmann::json moved = TransformCameras(cams, turned_by(q), true);
  const Eigen::Matrix3d mount = mount_of(moved);
  EXPECT_NEAR(moved["mount_turned_deg"].get<double>(), 0.03, 1e-6);
  for (int k = 0; k < 36; ++k) {
    const Eigen::Matrix3d world_from_camera = PoseFromJson(moved["frames"][k]["cam_from_world"]).RotationMatrix().transpose();
    EXPECT_LT(Eigen::AngleAxisd(Eigen::Matrix3d(world_from_camera.transpose() * world_from_body[k] * mount)).angle(), 1e-9) << k;
  }
  // A tilt of the frame: the mount barely moves (its mean over the headings).
  const nlohmann::json tilted = TransformCameras(cams, turned_by(Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX()).toRotationMatrix()), true);
  EXPECT_LT(tilted["mount_turned_deg"].get<double>(), 0.0005);
  // Not asked: the mount stays as calibrated.
  const nlohmann::json kept = TransformCameras(cams, turned_by(q));
  EXPECT_LT((mount_of(kept) - body_from_camera).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_FALSE(kept.contains("mount_turned_deg"));
}

// The cameras' frame registration: the 3D one's tilt and heights, the ortho's horizontal, turn and scale.
TEST(Georegister, FrameRegistrationTakesTheOrthosHorizontal) {
  const Eigen::Vector3d about = kCentre + Eigen::Vector3d(0, 0, 200);
  const Sim3d three_d = Planted(3.9, -2.7, 0.44, 0.05, 0.02, 1.0012, about);
  OrthoRegisterReport ortho;
  ortho.pivot_crs = about.head<2>() + Eigen::Vector2d(12, -7);
  ortho.transform.translation = Eigen::Vector2d(3.6, -2.4);
  ortho.transform.angle = 0.006 * M_PI / 180;
  ortho.transform.scale = 1.0004;
  const Sim3d frame = FrameRegistration(three_d, about.z(), ortho);
  EXPECT_EQ(frame.scale, 1.0004);
  const Eigen::Matrix3d r = frame.rotation.toRotationMatrix(), r3 = three_d.rotation.toRotationMatrix();
  EXPECT_NEAR(std::atan2(r(1, 0), r(0, 0)), ortho.transform.angle, 1e-12);
  EXPECT_LT((r.row(2) - r3.row(2)).cwiseAbs().maxCoeff(), 1e-12);  // the 3D one's tilt
  for (const Eigen::Vector2d& d : {Eigen::Vector2d(0, 0), Eigen::Vector2d(150, -90), Eigen::Vector2d(-120, 140)}) {
    const Eigen::Vector3d p(ortho.pivot_crs.x() + d.x(), ortho.pivot_crs.y() + d.y(), about.z());
    // On the pivot's level: the ortho's horizontal (to the tilt's second order), the 3D one's height (to the scales' difference).
    EXPECT_LT(((frame * p).head<2>() - ortho.transform.Apply(p.head<2>(), ortho.pivot_crs)).norm(), 1e-4);
    EXPECT_NEAR((frame * p).z(), (three_d * p).z(), 1e-4);
  }
  const Eigen::Vector3d pivot(ortho.pivot_crs.x(), ortho.pivot_crs.y(), about.z());
  EXPECT_NEAR((frame * pivot).z(), (three_d * pivot).z(), 1e-9);
}

// A textured model ortho vs a reference photo of another tone curve (reversed) and a planted offset.
TEST(RegisterOrtho, RecoversOffsetUnderIntensityReversal) {
  const int n = 600;
  const double gsd = 0.5;
  Rng rng(21);
  cv::Mat scene(n + 200, n + 200, CV_32F);
  // Smooth random texture: sum of blobs.
  scene = 0;
  for (int k = 0; k < 900; ++k) {
    const cv::Point c(rng.UniformInt(0, scene.cols - 1), rng.UniformInt(0, scene.rows - 1));
    cv::circle(scene, c, rng.UniformInt(3, 18), cv::Scalar(rng.Uniform(-1, 1)), -1, cv::LINE_AA);
  }
  Raster ref, model;
  const double left = 329000, top = 4426000;
  ref.bands = {cv::Mat(n + 200, n + 200, CV_8U)};
  for (int r = 0; r < scene.rows; ++r)
    for (int c = 0; c < scene.cols; ++c) ref.bands[0].at<uchar>(r, c) = cv::saturate_cast<uchar>(128 - 40 * scene.at<float>(r, c));
  ref.geo_transform = GeoTransform::NorthUp(left, top, gsd);
  ref.crs_wkt = kUtm;
  ref.nodata = {std::nullopt};
  // Model: the scene shifted by (7.3, -4.6) m, i.e. its pixel (c, r) shows scene (c + 100 - dx/gsd, ...).
  const double dx = 7.3, dy = -4.6;
  model.bands = {cv::Mat(n, n, CV_32F)};
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) {
      const double sc = c + 100 - dx / gsd, sr = r + 100 + dy / gsd;
      cv::Mat patch;
      cv::getRectSubPix(scene, cv::Size(1, 1), cv::Point2f(float(sc), float(sr)), patch);
      model.bands[0].at<float>(r, c) = 0.3f * patch.at<float>(0, 0) + 0.5f;
    }
  model.geo_transform = GeoTransform::NorthUp(left + 100 * gsd, top - 100 * gsd, gsd);
  model.crs_wkt = kUtm;
  model.nodata = {std::nullopt};
  OrthoRegisterOptions o;
  o.max_offset_m = 20;
  const OrthoRegisterReport rep = RegisterOrtho(o, model, ref, 2);
  // model position p shows scene point p - (dx, dy): the model -> reference map subtracts the offset.
  EXPECT_NEAR(rep.transform.translation.x(), -dx, 0.25 * gsd) << rep.ToJson().dump(1);
  EXPECT_NEAR(rep.transform.translation.y(), -dy, 0.25 * gsd);
  EXPECT_NEAR(rep.transform.angle, 0, 0.002);
  EXPECT_NEAR(rep.transform.scale, 1, 5e-4);
}

}  // namespace
}  // namespace wami

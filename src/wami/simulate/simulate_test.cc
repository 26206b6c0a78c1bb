#include "wami/simulate/simulate.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <fmt/format.h>

#include <fstream>
#include <set>
#include <sstream>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"
#include "wami/core/testing.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/raycast/ray_scene.h"
#include "wami/simulate/city.h"
#include "wami/simulate/movers.h"
#include "wami/simulate/platform.h"
#include "wami/simulate/renderer.h"

namespace wami {
namespace {

namespace fs = std::filesystem;
using namespace wami::sim;

const Eigen::Vector3d kOrigin(329000, 4425000, 0);

// ------------------------------------------------------------------ options

TEST(SimOptions, PresetsAreValidAndDistinct) {
  for (const char* name : {"demo", "test", "clif"}) EXPECT_NO_THROW(SimulateOptions::Preset(name).Check()) << name;
  EXPECT_EQ(SimulateOptions::Preset("clif").sensor.width, 4016);
  EXPECT_EQ(SimulateOptions::Preset("clif").sensor.height, 2672);
  EXPECT_GE(SimulateOptions::Preset("clif").orbit.frames, 850);
  EXPECT_EQ(SimulateOptions::Preset("demo").orbit.frames, 60);
  EXPECT_THROW(SimulateOptions::Preset("nope"), InvalidOption);
}

TEST(SimOptions, CheckNamesTheBadField) {
  testing::ExpectCheckRejects<SimulateOptions>("orbit.frames", [](SimulateOptions& o) { o.orbit.frames = 0; });
  SimulateOptions o;
  o.sensor.focal_px = 300;
  o.sensor.k1 = -4;  // a wide lens with this much barrel folds the corners over
  EXPECT_THROW(o.Check(), InvalidOption);
  o = SimulateOptions();
  o.scene.stack_max_height_m = 50;  // below the minimum
  EXPECT_THROW(o.Check(), InvalidOption);
}

TEST(SimOptions, EveryFieldRoundTripsThroughJson) {
  SimulateOptions a = SimulateOptions::Preset("clif");
  const auto j = FieldsToJson(ListFields(a));
  SimulateOptions b;
  ApplyJson(ListFields(b), nlohmann::json::parse(j.dump()), "test");
  EXPECT_EQ(FieldsToJson(ListFields(b)).dump(), j.dump());
  EXPECT_GE(ListFields(a).size(), 80u);
}

// ------------------------------------------------------------------ city

TEST(City, HasEverythingTheIssueAsksFor) {
  const SimulateOptions o = SimulateOptions::Preset("demo");
  const City city = GenerateCity(o.scene, o.seed);
  ASSERT_GE(city.stacks.size(), 2u);
  for (const Stack& s : city.stacks) {
    EXPECT_GE(s.height, 80.0);
    EXPECT_LE(s.height, 120.0);
  }
  ASSERT_TRUE(city.stadium.has_value());
  ASSERT_TRUE(city.construction.has_value());
  int pitched = 0, uniform = 0, textured = 0, windows = 0;
  double hmax = 0;
  for (const Building& b : city.buildings) {
    EXPECT_GE(b.height, 5.0 - 1e-9);
    EXPECT_LE(b.height, 60.0 + 1e-9);
    hmax = std::max(hmax, b.height);
    pitched += b.ridge > 0;
    uniform += b.uniform_roof;
    textured += b.ridge == 0 && !b.uniform_roof;
    windows += b.windows;
  }
  EXPECT_GE(city.buildings.size(), 30u);
  EXPECT_GT(pitched, 0);
  EXPECT_GT(uniform, 3);
  EXPECT_GT(textured, 3);
  EXPECT_GT(windows, 0);
  EXPECT_GT(hmax, 30.0);
  EXPECT_GT(city.trees.size(), 200u);
  EXPECT_GT(city.stalls.size(), 60u);
  // Terrain rolls, but gently.
  double lo = 1e9, hi = -1e9;
  for (double x = -300; x <= 300; x += 10)
    for (double y = -300; y <= 300; y += 10) {
      lo = std::min(lo, city.TerrainHeight(x, y));
      hi = std::max(hi, city.TerrainHeight(x, y));
    }
  EXPECT_GT(hi - lo, 1.0);
  EXPECT_LT(hi - lo, 12.0);
  // Roads: the grid lines are carriageways, block interiors are not.
  EXPECT_TRUE(city.OnRoad(city.road_lines[1], 3.0 - city.half + 50));
  EXPECT_FALSE(city.OnRoad(city.road_lines[1] + 0.5 * o.scene.block_m, city.road_lines[1] + 0.5 * o.scene.block_m));
  // Deterministic.
  const City again = GenerateCity(o.scene, o.seed);
  ASSERT_EQ(again.buildings.size(), city.buildings.size());
  EXPECT_EQ(again.buildings.back().centre, city.buildings.back().centre);
  const City other = GenerateCity(o.scene, o.seed + 1);
  EXPECT_NE(other.buildings.front().centre, city.buildings.front().centre);
}

TEST(City, EpochsDifferOnlyAtTheConstructionSite) {
  const SimulateOptions o = SimulateOptions::Preset("test");
  const City city = GenerateCity(o.scene, o.seed);
  ASSERT_TRUE(city.construction.has_value());
  const SceneMesh a = BuildStaticMesh(city, Epoch::kImagery), b = BuildStaticMesh(city, Epoch::kLidar);
  const RayScene ra(a.vertices, a.triangles), rb(b.vertices, b.triangles);
  int inside_diff = 0, inside = 0;
  for (double x = -city.extent + 1; x < city.extent; x += 3.7)
    for (double y = -city.extent + 1; y < city.extent; y += 3.7) {
      const Eigen::Vector3f o3(float(x), float(y), 1000.0f), down(0, 0, -1);
      const RayHit ha = ra.Intersect(o3, down), hb = rb.Intersect(o3, down);
      ASSERT_TRUE(ha.valid() && hb.valid());
      const bool in_site = city.construction->contains(Eigen::Vector2d(x, y));
      if (in_site) {
        ++inside;
        inside_diff += std::abs(ha.t - hb.t) > 0.5f;
      } else {
        EXPECT_NEAR(ha.t, hb.t, 1e-4) << x << " " << y;
      }
    }
  EXPECT_GT(inside_diff, inside / 4);
}

// ------------------------------------------------------------------ camera and rendering geometry

// A flat dark ground with one bright square: the renderer's picture of the square must sit where the
// camera model projects it, with its area (area sampling), to a small fraction of a pixel.
TEST(Renderer, PutsSurfacesWhereTheCameraProjectsThem) {
  const SimulateOptions o = SimulateOptions::Preset("test");
  const City city = GenerateCity(o.scene, o.seed);  // only for SurfaceAt's context
  SceneMesh mesh;
  mesh.AddQuad({-500, -500, 0}, {500, -500, 0}, {500, 500, 0}, {-500, 500, 0}, kPerson, kClassPerson, 0.1f, 0);
  const Eigen::Vector2d square_centre(3.3, -1.7);
  const double half = 1.5;
  mesh.AddQuad({float(square_centre.x() - half), float(square_centre.y() - half), 0.01f},
               {float(square_centre.x() + half), float(square_centre.y() - half), 0.01f},
               {float(square_centre.x() + half), float(square_centre.y() + half), 0.01f},
               {float(square_centre.x() - half), float(square_centre.y() + half), 0.01f}, kPerson, kClassPerson, 0.9f, 0);
  const RayScene rays(mesh.vertices, mesh.triangles);
  const Renderer renderer(city, Layer{&mesh, &rays});
  Camera cam = Camera::Pinhole(160, 120, 1200, 81.3, 58.9);
  cam.params[camera_param::kK1] = -0.3;
  const RayGrid grid(cam);
  // Oblique view from the south-west, 800 m away.
  const Eigen::Vector3d centre(-300, -400, 600), aim(0, 0, 0);
  const Eigen::Vector3d z = (aim - centre).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized() * -1.0;
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d world_from_cam;
  world_from_cam << x, y, z;
  const Rigid3d cam_from_world(Eigen::Matrix3d(world_from_cam.transpose()), -world_from_cam.transpose() * centre);
  Light light;
  light.sun = Eigen::Vector3f(0, 0, 1);
  light.ambient = 0;
  tbb::task_arena arena(2);
  const cv::Mat img = renderer.RenderPerspective(grid, cam_from_world, nullptr, light, 4, 5, arena);
  // Centroid and total of the square's excess brightness.
  double sum = 0, su = 0, sv = 0;
  for (int r = 0; r < img.rows; ++r)
    for (int c = 0; c < img.cols; ++c) {
      const double e = img.at<float>(r, c) - 0.1;
      sum += e;
      su += e * c;
      sv += e * r;
    }
  ASSERT_GT(sum, 0);
  const auto projected = cam.Project(cam_from_world * Eigen::Vector3d(square_centre.x(), square_centre.y(), 0.01));
  ASSERT_TRUE(projected.has_value());
  // The projected centre of a square is not exactly its image centroid under perspective; over 3 m at
  // 800 m the difference is ~1e-3 px.
  EXPECT_NEAR(su / sum, projected->x(), 0.03);
  EXPECT_NEAR(sv / sum, projected->y(), 0.03);
  // Area: the square's image area from its projected corners (shoelace), times the contrast.
  double area = 0;
  Eigen::Vector2d corners[4];
  const double sx[4] = {-1, 1, 1, -1}, sy[4] = {-1, -1, 1, 1};
  for (int k = 0; k < 4; ++k)
    corners[k] = *cam.Project(cam_from_world * Eigen::Vector3d(square_centre.x() + sx[k] * half,
                                                               square_centre.y() + sy[k] * half, 0.01));
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector2d& p = corners[k];
    const Eigen::Vector2d& q = corners[(k + 1) % 4];
    area += 0.5 * (p.x() * q.y() - q.x() * p.y());
  }
  EXPECT_NEAR(sum / 0.8, std::abs(area), 0.02 * std::abs(area));
}

// ------------------------------------------------------------------ platform and metadata

TEST(Platform, MetadataDiffersFromTruthAsConfigured) {
  SimulateOptions o = SimulateOptions::Preset("demo");
  const ProjectedCrs crs(o.scene.crs);
  const Eigen::Vector3d aim(0, 0, 200);
  const Platform p = SimulatePlatform(o, crs, kOrigin, aim, o.seed);
  ASSERT_EQ(int(p.frames.size()), o.orbit.frames);
  EXPECT_NEAR(p.nominal_camera.fx() / p.true_camera.fx(), 1.005, 1e-12);
  EXPECT_EQ(p.nominal_camera.params[camera_param::kK1], 0.0);
  EXPECT_NE(p.true_camera.params[camera_param::kK1], 0.0);
  const double boresight_deg = RadToDeg(Eigen::AngleAxisd(p.boresight_error.Rotation()).angle());
  EXPECT_NEAR(boresight_deg, std::sqrt(0.2 * 0.2 + 0.18 * 0.18 + 0.1 * 0.1), 0.01);
  double max_gps = 0, max_look_error = 0;
  for (const FrameTruth& f : p.frames) {
    // Flying height and orbit radius.
    EXPECT_NEAR(f.camera_centre.z() - aim.z(), o.orbit.altitude_agl_m, 15.0);
    EXPECT_NEAR(f.camera_centre.head<2>().norm(), o.orbit.radius_m, 1.0);
    // The aim point projects near the principal point.
    const auto px = p.true_camera.Project(f.cam_from_world * f.aim_point);
    ASSERT_TRUE(px.has_value());
    EXPECT_NEAR(px->x(), p.true_camera.cx(), 0.5);
    EXPECT_NEAR(px->y(), p.true_camera.cy(), 0.5);
    // Reported GPS: truth plus errors of a few metres.
    const Eigen::Vector3d reported = crs.ProjectedFromGeodetic(f.reported.position) - kOrigin;
    max_gps = std::max(max_gps, (reported - f.camera_centre).norm());
    EXPECT_NEAR((reported - f.camera_centre).norm(), f.gps_error_enu_m.norm(), 0.01);
    // The camera from the reported attitude and the nominal mount looks within a degree of the truth.
    const Eigen::Matrix3d grid_from_enu = crs.GridFromEnu(f.reported.position);
    const Eigen::Matrix3d world_from_cam_meta =
        grid_from_enu * EnuFromNed() * NedFromBody(f.reported.attitude) * p.nominal_mount.BodyFromCamera();
    const Eigen::Matrix3d world_from_cam_true = f.cam_from_world.RotationMatrix().transpose();
    const double err = RadToDeg(Eigen::AngleAxisd(world_from_cam_meta.transpose() * world_from_cam_true).angle());
    max_look_error = std::max(max_look_error, err);
    // With the true mount, only the INS error remains.
    const Eigen::Matrix3d world_from_cam_ins =
        grid_from_enu * EnuFromNed() * NedFromBody(f.reported.attitude) * p.body_from_camera_true;
    EXPECT_NEAR(RadToDeg(Eigen::AngleAxisd(world_from_cam_ins.transpose() * world_from_cam_true).angle()),
                RadToDeg(f.ins_error_rad.norm()), 0.02);
  }
  EXPECT_GT(max_gps, 0.5);
  EXPECT_LT(max_gps, 15.0);
  EXPECT_GT(max_look_error, 0.1);
  EXPECT_LT(max_look_error, 1.0);
  // The orbit closes: the last frame is within one frame step of the first.
  EXPECT_LT((p.frames.back().camera_centre - p.frames.front().camera_centre).norm(),
            2 * o.orbit.speed_mps / o.orbit.frame_rate_hz);
}

// ------------------------------------------------------------------ movers

// Another pass over the same city: the traffic changes, the parked cars do not.
TEST(Movers, ATrafficSeedRedrawsTheTrafficAndKeepsTheParkedCars) {
  SimulateOptions o = SimulateOptions::Preset("demo");
  const City city = GenerateCity(o.scene, o.seed);
  const std::vector<double> times = {0.0, 0.5, 1.0};
  const std::vector<Mover> base = SimulateMovers(city, o.movers, times, o.seed);
  o.movers.traffic_seed = 77;
  const std::vector<Mover> other = SimulateMovers(city, o.movers, times, o.seed);
  ASSERT_EQ(base.size(), other.size());
  const auto of = [](const std::vector<Mover>& ms, bool parked, MoverClass cls) {
    std::vector<const Mover*> out;
    for (const Mover& m : ms)
      if (m.parked == parked && m.cls == cls) out.push_back(&m);
    return out;
  };
  for (const auto& [parked, cls] : {std::pair{true, MoverClass::kVehicle}, std::pair{false, MoverClass::kVehicle},
                                    std::pair{false, MoverClass::kDismount}}) {
    const auto a = of(base, parked, cls), b = of(other, parked, cls);
    ASSERT_EQ(a.size(), b.size());
    ASSERT_GT(a.size(), 10u);
    int same = 0;
    for (std::size_t k = 0; k < a.size(); ++k) same += (a[k]->At(0).xy - b[k]->At(0).xy).norm() < 1e-9;
    if (parked) EXPECT_EQ(same, int(a.size()));
    else EXPECT_EQ(same, 0);
  }
  for (std::size_t k = 0; k < other.size(); ++k) EXPECT_EQ(other[k].id, int(k));
}

TEST(Movers, DriveTheRoadsWalkTheSidewalksAndPark) {
  const SimulateOptions o = SimulateOptions::Preset("demo");
  const City city = GenerateCity(o.scene, o.seed);
  std::vector<double> times;
  for (int k = 0; k < 300; ++k) times.push_back(0.5 * k);
  const std::vector<Mover> movers = SimulateMovers(city, o.movers, times, o.seed);
  int vehicles = 0, parked = 0, people = 0, stopped_some_time = 0;
  std::size_t on_road = 0, vehicle_states = 0;
  for (const Mover& m : movers) {
    if (m.parked) {
      ++parked;
      EXPECT_EQ(m.states.size(), 1u);
      EXPECT_EQ(m.At(42).speed, 0.0);
      continue;
    }
    ASSERT_EQ(m.states.size(), times.size());
    bool stopped = false;
    for (std::size_t k = 0; k < times.size(); ++k) {
      const MoverState& s = m.states[k];
      if (m.cls == MoverClass::kVehicle) {
        EXPECT_LE(s.speed, o.movers.vehicle_max_speed_mps + 1e-9);
        ++vehicle_states;
        on_road += city.OnRoad(s.xy.x(), s.xy.y());
        stopped |= s.speed < 0.2;
        if (k > 0) {
          EXPECT_LE((s.xy - m.states[k - 1].xy).norm(), 0.5 * o.movers.vehicle_max_speed_mps + 0.5);
        }
      } else {
        EXPECT_LE(s.speed, o.movers.dismount_max_speed_mps + 1e-9);
        EXPECT_FALSE(city.OnRoad(s.xy.x(), s.xy.y()) && city.OnSidewalk(s.xy.x(), s.xy.y()));
      }
    }
    if (m.cls == MoverClass::kVehicle) {
      ++vehicles;
      stopped_some_time += stopped;
      EXPECT_GE(m.length, 4.0);
      EXPECT_LE(m.length, 6.5);
    } else {
      ++people;
      EXPECT_NEAR(m.height, 1.75, 0.16);
    }
  }
  EXPECT_EQ(vehicles, o.movers.vehicles);
  EXPECT_EQ(parked, o.movers.parked);
  EXPECT_EQ(people, o.movers.dismounts);
  EXPECT_GT(double(on_road) / double(vehicle_states), 0.97);
  EXPECT_GT(stopped_some_time, vehicles / 5);
}

// ------------------------------------------------------------------ end to end

SimulateOptions TinyOptions() {
  SimulateOptions o = SimulateOptions::Preset("test");
  o.orbit.frames = 3;
  return o;
}

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  for (std::string cell; std::getline(ss, cell, ',');) out.push_back(cell);
  return out;
}

TEST(Simulate, WritesADatasetTheReaderAcceptsWithTruthBesideIt) {
  testing::TempDir dir;
  SimulateOptions o = TinyOptions();
  o.lidar.noise_m = 0;  // so that LIDAR points must lie exactly on the LIDAR-epoch mesh
  const SimulateReport report = Simulate(o, dir.path(), 2, false);
  EXPECT_EQ(report.frames, 3);
  const Dataset ds = ReadDataset(dir.path());
  EXPECT_TRUE(ValidateDataset(ds).empty());
  ASSERT_EQ(ds.frames.size(), 3u);
  EXPECT_EQ(ds.crs, "EPSG:32617");
  ASSERT_TRUE(ds.frames[0].gps_ins.has_value());
  EXPECT_NEAR(RadToDeg(ds.frames[0].gps_ins->position.lat), 39.96, 0.05);
  for (const char* f : {"reference/lidar.las", "reference/ortho.tif", "truth/truth.json", "truth/mesh.ply",
                        "truth/mesh_lidar_epoch.ply", "truth/dsm.tif", "truth/classes.tif", "truth/ortho.tif",
                        "truth/movers.csv", "truth/colmap/cameras.txt", "truth/colmap/images.txt",
                        "truth/colmap/points3D.txt", "quicklook/truth_dsm.png"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  const cv::Mat frame = ReadImage(dir / ds.frames[1].image);
  EXPECT_EQ(frame.cols, 256);
  EXPECT_EQ(frame.type(), CV_8U);

  // LIDAR: in the CRS, first returns on the LIDAR-epoch truth mesh (read back from its PLY).
  const PointCloud lidar = ReadLas(dir / "reference/lidar.las");
  EXPECT_GT(lidar.size(), 10000u);
  EXPECT_NE(lidar.crs_wkt.find("32617"), std::string::npos);
  const TriangleMesh truth_mesh = ReadPlyMesh(dir / "truth/mesh_lidar_epoch.ply");
  std::vector<Eigen::Vector3f> v;
  for (const auto& p : truth_mesh.vertices) v.push_back((p - ds.origin).cast<float>());
  const RayScene mesh_rays(v, truth_mesh.faces);
  float top = 0;  // the simulator casts from 50 m above the highest vertex; so do we, for identical floats
  for (const auto& p : v) top = std::max(top, p.z());
  top += 50.0f;
  int checked = 0, off = 0;
  for (std::size_t k = 0; k < lidar.size(); k += 7) {
    const Eigen::Vector3d p = lidar.xyz[k] - ds.origin;
    const RayHit hit = mesh_rays.Intersect(Eigen::Vector3f(float(p.x()), float(p.y()), top), {0, 0, -1});
    ASSERT_TRUE(hit.valid());
    ++checked;
    // Rays that graze a silhouette edge (tree crowns) may pass on one side or the other.
    if (std::abs(double(top) - hit.t - p.z()) > 0.002) ++off;
    else EXPECT_GT(hit.normal.z(), 0.3f);  // no wall returns
  }
  EXPECT_GT(checked, 2000);
  EXPECT_LE(off, checked / 1000) << off << " of " << checked << " LIDAR points off the truth mesh";

  // Truth DSM agrees with the imagery-epoch mesh; the class raster uses the documented codes.
  const Raster dsm = ReadRaster(dir / "truth/dsm.tif");
  const Raster classes = ReadRaster(dir / "truth/classes.tif");
  EXPECT_EQ(dsm.width(), classes.width());
  std::set<int> seen;
  for (int r = 0; r < classes.height(); r += 3)
    for (int c = 0; c < classes.width(); c += 3) seen.insert(classes.bands[0].at<std::uint8_t>(r, c));
  for (int cls : {int(kClassBareGround), int(kClassPaved), int(kClassRoofTextured), int(kClassTree)})
    EXPECT_TRUE(seen.count(cls)) << cls;

  // Truth cameras and mover pixels agree: project each mover through the truth camera.
  const auto truth = nlohmann::json::parse(ReadFileText(dir / "truth/truth.json"));
  Camera cam;
  cam.width = truth["camera"]["width"];
  cam.height = truth["camera"]["height"];
  for (int i = 0; i < 9; ++i) cam.params[i] = truth["camera"]["params"][i];
  std::ifstream csv(dir / "truth/movers.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line.rfind("frame,id,class,x,y,z,u,v,visible_fraction,moving", 0), 0u);
  int rows = 0, visible = 0;
  while (std::getline(csv, line)) {
    const auto cell = Split(line);
    ASSERT_GE(cell.size(), 10u);
    const int frame = std::stoi(cell[0]);
    const Rigid3d cam_from_world = PoseFromJson(truth["frames"][frame]["cam_from_world"]);
    const Eigen::Vector3d xyz(std::stod(cell[3]), std::stod(cell[4]), std::stod(cell[5]));
    const auto px = cam.Project(cam_from_world * (xyz - ds.origin));
    ASSERT_TRUE(px.has_value());
    EXPECT_NEAR(px->x(), std::stod(cell[6]), 0.01);
    EXPECT_NEAR(px->y(), std::stod(cell[7]), 0.01);
    EXPECT_TRUE(cell[2] == "vehicle" || cell[2] == "dismount");
    const double vis = std::stod(cell[8]);
    EXPECT_GE(vis, 0.0);
    EXPECT_LE(vis, 1.0);
    if (!cam.InImage(*px)) {
      EXPECT_EQ(vis, 0.0);
    }
    visible += vis > 0.5;
    ++rows;
  }
  EXPECT_EQ(rows, 3 * (o.movers.vehicles + o.movers.parked + o.movers.dismounts));
  EXPECT_GT(visible, rows / 4);

  // COLMAP text: one camera, one image line pair per frame, pixel centres shifted by 0.5.
  const std::string cameras = ReadFileText(dir / "truth/colmap/cameras.txt");
  EXPECT_NE(cameras.find("1 OPENCV 256 192"), std::string::npos);
  EXPECT_NE(cameras.find(fmt::format("{:.6f}", cam.cx() + 0.5)), std::string::npos);
}

// A visible vehicle's truth pixel is where the renderer draws it: the difference between a frame with
// and without the movers, in ambient light (no shadows), is centred on the CSV position.
TEST(Simulate, MoverPixelsMatchTheRenderedVehicles) {
  SimulateOptions o = SimulateOptions::Preset("test");
  o.sensor.width = 640;
  o.sensor.height = 480;
  o.sensor.focal_px = 8000;  // ~0.33 m pixels: a car covers ~14 x 6 pixels
  const City city = GenerateCity(o.scene, o.seed);
  const std::vector<Mover> movers = SimulateMovers(city, o.movers, {0.0}, o.seed);
  const SceneMesh mesh = BuildStaticMesh(city, Epoch::kImagery);
  const RayScene rays(mesh.vertices, mesh.triangles);
  const Renderer renderer(city, Layer{&mesh, &rays});
  const ProjectedCrs crs(o.scene.crs);
  const Platform p = SimulatePlatform(o, crs, kOrigin, Eigen::Vector3d(0, 0, city.TerrainHeight(0, 0)), o.seed);
  const RayGrid grid(p.true_camera);
  Light light;
  light.sun_irradiance = 0;
  light.ambient = 1;
  light.glint_gain = 0;
  tbb::task_arena arena(2);
  const Rigid3d& pose = p.frames[0].cam_from_world;
  const cv::Mat empty = renderer.RenderPerspective(grid, pose, nullptr, light, 2, 1, arena);
  int checked = 0;
  for (const Mover& m : movers) {
    if (m.parked || m.cls != MoverClass::kVehicle || std::abs(m.albedo - 0.17f) < 0.1f) continue;
    SceneMesh one;
    AddMoverGeometry(city, m, m.At(0), &one);
    const RayScene one_rays(one.vertices, one.triangles);
    const Layer layer{&one, &one_rays};
    const auto px = p.true_camera.Project(pose * MoverCentre(city, m, m.At(0)));
    if (!px || px->x() < 20 || px->y() < 20 || px->x() > o.sensor.width - 20 || px->y() > o.sensor.height - 20) continue;
    const cv::Mat with = renderer.RenderPerspective(grid, pose, &layer, light, 2, 1, arena);
    double sum = 0, su = 0, sv = 0;
    for (int r = 0; r < with.rows; ++r)
      for (int c = 0; c < with.cols; ++c) {
        const double d = std::abs(with.at<float>(r, c) - empty.at<float>(r, c));
        if (d < 1e-4) continue;
        sum += d;
        su += d * c;
        sv += d * r;
      }
    if (sum < 1.0) continue;  // hidden by a building or a tree
    // The image centroid of a box differs from the projection of its centre by a small fraction of its
    // size (seen 0.02-0.18 px for a 14-pixel car).
    EXPECT_NEAR(su / sum, px->x(), 0.5) << m.id;
    EXPECT_NEAR(sv / sum, px->y(), 0.5) << m.id;
    if (++checked == 3) break;
  }
  EXPECT_GE(checked, 1);
}

// The two shortcuts of the renderer (shadow rays against the shadow casters only; mover rays only near
// the movers' footprint) change nothing in the picture.
TEST(Renderer, ShortcutsGiveTheSamePicture) {
  const SimulateOptions o = SimulateOptions::Preset("test");
  const City city = GenerateCity(o.scene, o.seed);
  const std::vector<Mover> movers = SimulateMovers(city, o.movers, {0.0}, o.seed);
  SceneMesh mesh = BuildStaticMesh(city, Epoch::kImagery);
  SceneMesh mover_mesh;
  for (const Mover& m : movers) AddMoverGeometry(city, m, m.At(0), m.parked ? &mesh : &mover_mesh);
  const RayScene rays(mesh.vertices, mesh.triangles), mover_rays(mover_mesh.vertices, mover_mesh.triangles);
  const ShadowCasters casters = SelectShadowCasters(mesh, o.light.sun_elevation_deg);
  EXPECT_FALSE(casters.includes_terrain);
  EXPECT_LT(casters.triangles.size(), mesh.size() / 2);
  const RayScene caster_rays(casters.vertices, casters.triangles);
  const ProjectedCrs crs(o.scene.crs);
  SimulateOptions big = o;
  big.sensor.width = 400;
  big.sensor.height = 300;
  big.sensor.focal_px = 5000;
  const Platform p = SimulatePlatform(big, crs, kOrigin, Eigen::Vector3d(0, 0, city.TerrainHeight(0, 0)), o.seed);
  const RayGrid grid(p.true_camera);
  const Light light = Light::FromSun(150, 35, 0.2, 6, 200);
  const Rigid3d& pose = p.frames[0].cam_from_world;
  const Footprint footprint(mover_mesh, ReachOnTheGround(grid, pose, light, 2.6));
  tbb::task_arena arena(2);
  const Renderer plain(city, Layer{&mesh, &rays}), fast(city, Layer{&mesh, &rays}, &caster_rays);
  const Layer all_movers{&mover_mesh, &mover_rays}, near_movers{&mover_mesh, &mover_rays, &footprint};
  const cv::Mat a = plain.RenderPerspective(grid, pose, &all_movers, light, 2, 3, arena);
  const cv::Mat b = fast.RenderPerspective(grid, pose, &near_movers, light, 2, 3, arena);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  // And the movers are in the picture at all.
  const cv::Mat none = plain.RenderPerspective(grid, pose, nullptr, light, 2, 3, arena);
  EXPECT_GT(cv::norm(a, none, cv::NORM_L1), 10.0);
}

TEST(Simulate, SameSeedGivesIdenticalFilesWhateverTheThreadCount) {
  testing::TempDir a, b;
  const SimulateOptions o = TinyOptions();
  Simulate(o, a.path(), 1, false);
  Simulate(o, b.path(), 2, false);
  int files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(a.path())) {
    if (!entry.is_regular_file()) continue;
    const fs::path rel = fs::relative(entry.path(), a.path());
    if (rel == "simulate_report.json") continue;  // timings
    ASSERT_TRUE(fs::exists(b.path() / rel)) << rel;
    EXPECT_TRUE(testing::ReadBytes(entry.path()) == testing::ReadBytes(b.path() / rel)) << rel;
    ++files;
  }
  EXPECT_GE(files, 20);
  // Another seed gives another collection.
  testing::TempDir c;
  SimulateOptions other = o;
  other.seed = 2;
  Simulate(other, c.path(), 2, false);
  EXPECT_FALSE(testing::ReadBytes(a / "frames/frame_000000.png") == testing::ReadBytes(c / "frames/frame_000000.png"));
}

TEST(Simulate, RefusesAnOutputPathThatIsAFile) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "file", "x");
  EXPECT_THROW(Simulate(TinyOptions(), dir / "file", 1, false), FileError);
}

}  // namespace
}  // namespace wami

#include "wami/simulate/simulate.h"

#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <chrono>
#include <opencv2/imgproc.hpp>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "spdlog/spdlog.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"
#include "wami/core/progress.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"
#include "wami/io/quicklook.h"
#include "wami/io/raster_io.h"
#include "wami/raycast/ray_scene.h"
#include "wami/simulate/city.h"
#include "wami/simulate/movers.h"
#include "wami/simulate/platform.h"
#include "wami/simulate/random.h"
#include "wami/simulate/renderer.h"

namespace wami {

namespace fs = std::filesystem;
using namespace wami::sim;
using nlohmann::ordered_json;

ordered_json SimulateReport::ToJson() const {
  ordered_json j;
  j["out_dir"] = out_dir;
  j["frames"] = frames;
  j["width"] = width;
  j["height"] = height;
  j["samples_per_pixel"] = samples_per_pixel;
  j["threads"] = threads;
  j["static_triangles"] = static_triangles;
  j["lidar_points"] = lidar_points;
  j["buildings"] = buildings;
  j["stacks"] = stacks;
  j["trees"] = trees;
  j["vehicles"] = vehicles;
  j["parked"] = parked;
  j["dismounts"] = dismounts;
  j["render_seconds"] = render_seconds;
  j["render_mpx_per_s"] = render_mpx_per_s;
  j["total_seconds"] = total_seconds;
  j["stage_seconds"] = stage_seconds;
  return j;
}

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// Grey level of one pixel: gain/offset, shot noise (Poisson; Gaussian above 50 electrons), read noise.
std::uint8_t SensorGrey(float radiance, const FrameTruth& f, const SimSensorOptions& s, std::uint64_t h) {
  const double e_per_dn = s.full_well_e / 255.0;
  const double mean_e = std::max(0.0, f.gain * s.exposure_dn * double(radiance)) * e_per_dn;
  const double u1 = 1.0 - UnitFromBits(Mix64(h)), u2 = UnitFromBits(Mix64(h ^ 0xabcdefULL));
  const double gauss = std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  double e;
  if (mean_e < 50) {
    // Poisson by inversion of the cumulative distribution.
    const double u = UnitFromBits(Mix64(h ^ 0x5555ULL));
    double p = std::exp(-mean_e), cdf = p;
    int k = 0;
    while (u > cdf && k < 200) {
      ++k;
      p *= mean_e / k;
      cdf += p;
    }
    e = k + s.read_noise_e * gauss;
  } else {
    e = mean_e + std::sqrt(mean_e + s.read_noise_e * s.read_noise_e) * gauss;
  }
  const double dn = e / e_per_dn + f.offset_dn;
  return std::uint8_t(std::clamp(std::lround(dn), 0L, 255L));
}

TriangleMesh ToTriangleMesh(const City& city, const SceneMesh& m, const Eigen::Vector3d& origin, const std::string& wkt) {
  TriangleMesh t;
  t.vertices.reserve(m.vertices.size());
  for (const auto& v : m.vertices) t.vertices.push_back(v.cast<double>() + origin);
  t.faces = m.triangles;
  ScalarField cls{"class", std::vector<float>(m.vertices.size(), 0.0f)};
  for (std::size_t f = 0; f < m.triangles.size(); ++f)
    for (std::uint32_t v : m.triangles[f]) {
      int c = m.cls[f];
      if (m.material[f] == kTerrain) c = city.Ground(m.vertices[v].x(), m.vertices[v].y()).cls;
      cls.values[v] = float(c);
    }
  t.vertex_scalars.push_back(std::move(cls));
  t.crs_wkt = wkt;
  return t;
}

std::uint8_t LasClass(int cls) {
  switch (cls) {
    case kClassBareGround:
    case kClassPaved: return 2;  // ground
    case kClassTree: return 5;   // high vegetation
    case kClassRoofTextured:
    case kClassRoofUniform:
    case kClassWall:
    case kClassStack:
    case kClassStadium: return 6;  // building
    default: return 1;             // unclassified (construction, vehicles)
  }
}

void WriteText(const fs::path& path, const std::string& text) { WriteFileAtomic(path, text); }

// Fraction of a mover's camera-facing surface that is inside the image and not hidden.
double VisibleFraction(const City& city, const Mover& m, const MoverState& st, const Camera& cam,
                       const Rigid3d& cam_from_world, const Eigen::Vector3d& centre_world, const Layer& statics,
                       const Layer* movers) {
  const Eigen::Vector3d c = MoverCentre(city, m, st);
  const Eigen::Vector3d ex(std::cos(st.heading), std::sin(st.heading), 0), ey(-std::sin(st.heading), std::cos(st.heading), 0);
  const Eigen::Vector3d ez = Eigen::Vector3d::UnitZ();
  const double hx = 0.5 * m.length, hy = 0.5 * m.width, hz = 0.5 * m.height;
  struct Face {
    Eigen::Vector3d n, u, v;
    double hu, hv, h;
  };
  const Face faces[5] = {{ez, ex, ey, hx, hy, hz}, {ex, ey, ez, hy, hz, hx}, {-ex, ey, ez, hy, hz, hx},
                         {ey, ex, ez, hx, hz, hy}, {-ey, ex, ez, hx, hz, hy}};
  double seen = 0, total = 0;
  for (const Face& f : faces) {
    const Eigen::Vector3d fc = c + f.h * f.n;
    const Eigen::Vector3d to_cam = centre_world - fc;
    const double cosine = f.n.dot(to_cam.normalized());
    if (cosine <= 0) continue;
    const double weight = cosine * f.hu * f.hv / 9.0;
    for (int a = -1; a <= 1; ++a)
      for (int b = -1; b <= 1; ++b) {
        const Eigen::Vector3d p = fc + 0.8 * a * f.hu * f.u + 0.8 * b * f.hv * f.v;
        total += weight;
        const auto px = cam.Project(cam_from_world * p);
        if (!px || !cam.InImage(*px)) continue;
        const Eigen::Vector3d d = p - centre_world;
        const float dist = float(d.norm());
        const Eigen::Vector3f dir = (d / d.norm()).cast<float>();
        const Eigen::Vector3f o = centre_world.cast<float>();
        bool hidden = false;
        for (const Layer* layer : {&statics, movers}) {
          if (!layer || !layer->rays || layer->rays->empty()) continue;
          const RayHit hit = layer->rays->Intersect(o, dir, 0.0f, dist - 0.05f);
          if (!hit.valid()) continue;
          const bool self = (layer->mesh->material[hit.triangle] == kVehicle || layer->mesh->material[hit.triangle] == kPerson) &&
                            layer->mesh->object[hit.triangle] == std::uint32_t(m.id);
          if (!self) hidden = true;
        }
        if (!hidden) seen += weight;
      }
  }
  return total > 0 ? seen / total : 0.0;
}

}  // namespace

SimulateReport Simulate(const SimulateOptions& options, const fs::path& out_dir, int threads, bool show_progress) {
  options.Check();
  const auto t_start = std::chrono::steady_clock::now();
  SimulateReport report;
  report.out_dir = out_dir.string();
  report.threads = threads > 0 ? threads : tbb::this_task_arena::max_concurrency();
  tbb::task_arena arena(report.threads);

  std::error_code ec;
  for (const char* sub : {"", "frames", "reference", "truth", "truth/colmap"}) {
    fs::create_directories(out_dir / sub, ec);
    if (ec) throw FileError((out_dir / sub).string(), "cannot create the folder: " + ec.message());
  }
  fs::remove(out_dir / "dataset.json", ec);  // until the end, the folder is not a finished collection

  // Where: the scene centre, rounded to the metre, is the world origin.
  const ProjectedCrs crs(options.scene.crs);
  const Eigen::Vector3d centre_crs = crs.ProjectedFromGeodetic(
      Geodetic::FromDegrees(options.scene.centre_lat_deg, options.scene.centre_lon_deg, options.scene.ground_height_m));
  const Eigen::Vector3d origin(std::round(centre_crs.x()), std::round(centre_crs.y()), 0.0);
  const std::string wkt = crs.wkt();

  auto t = std::chrono::steady_clock::now();
  const City city = GenerateCity(options.scene, options.seed);
  std::vector<double> times_rel;
  for (int k = 0; k < options.orbit.frames; ++k) times_rel.push_back(k / options.orbit.frame_rate_hz);
  const std::vector<Mover> movers = SimulateMovers(city, options.movers, times_rel, options.seed);
  SceneMesh imagery_mesh = BuildStaticMesh(city, Epoch::kImagery);
  for (const Mover& m : movers)
    if (m.parked) AddMoverGeometry(city, m, m.At(0), &imagery_mesh);
  const SceneMesh lidar_mesh = BuildStaticMesh(city, Epoch::kLidar);
  const RayScene imagery_rays(imagery_mesh.vertices, imagery_mesh.triangles);
  const RayScene lidar_rays(lidar_mesh.vertices, lidar_mesh.triangles);
  const Layer imagery{&imagery_mesh, &imagery_rays}, lidar_layer{&lidar_mesh, &lidar_rays};
  const ShadowCasters casters = SelectShadowCasters(imagery_mesh, options.light.sun_elevation_deg);
  const RayScene caster_rays(casters.vertices, casters.triangles);
  const Renderer renderer(city, imagery, &caster_rays), lidar_renderer(city, lidar_layer);
  report.static_triangles = imagery_mesh.size();
  report.buildings = int(city.buildings.size());
  report.stacks = int(city.stacks.size());
  report.trees = int(city.trees.size());
  for (const Mover& m : movers) {
    if (m.cls == MoverClass::kDismount) ++report.dismounts;
    else if (m.parked) ++report.parked;
    else ++report.vehicles;
  }
  report.stage_seconds["scene"] = Seconds(t);
  spdlog::info("simulate: scene of {} triangles ({} buildings, {} stacks, {} trees), {} vehicles, {} parked, {} people",
               report.static_triangles, report.buildings, report.stacks, report.trees, report.vehicles, report.parked,
               report.dismounts);

  // Platform and cameras.
  const Eigen::Vector3d aim(0, 0, city.TerrainHeight(0, 0));
  const Platform platform = SimulatePlatform(options, crs, origin, aim, options.seed);
  const Camera& cam = platform.true_camera;
  const RayGrid grid(cam);
  const Light light = Light::FromSun(options.light.sun_azimuth_deg, options.light.sun_elevation_deg,
                                     options.light.ambient, options.light.glint_gain, options.light.glint_exponent);

  // Frames.
  t = std::chrono::steady_clock::now();
  double render_s = 0;
  std::ostringstream csv;
  csv << "frame,id,class,x,y,z,u,v,visible_fraction,moving,parked,heading_deg,speed_mps,length_m,width_m,height_m\n";
  {
    std::optional<Progress> progress;
    if (show_progress) progress.emplace("simulate: render", options.orbit.frames, "frames");
    const int n = options.sensor.samples_per_axis;
    for (int k = 0; k < options.orbit.frames; ++k) {
      const FrameTruth& f = platform.frames[k];
      const auto t_frame = std::chrono::steady_clock::now();
      SceneMesh mover_mesh;
      for (const Mover& m : movers)
        if (!m.parked) AddMoverGeometry(city, m, m.At(k), &mover_mesh);
      const RayScene mover_rays(mover_mesh.vertices, mover_mesh.triangles);
      double tallest = 0;
      for (const Mover& m : movers) tallest = std::max(tallest, m.parked ? 0.0 : m.height);
      const Footprint footprint(mover_mesh, ReachOnTheGround(grid, f.cam_from_world, light, tallest));
      const Layer mover_layer{&mover_mesh, &mover_rays, &footprint};
      const std::uint64_t frame_seed = Hash(options.seed, 0xF7A3E000ULL + std::uint64_t(k));
      const cv::Mat radiance = renderer.RenderPerspective(grid, f.cam_from_world, &mover_layer, light, n, frame_seed, arena);
      cv::Mat grey(cam.height, cam.width, CV_8U);
      arena.execute([&] {
        tbb::parallel_for(0, cam.height, [&](int v) {
          const float* in = radiance.ptr<float>(v);
          std::uint8_t* out = grey.ptr<std::uint8_t>(v);
          for (int u = 0; u < cam.width; ++u)
            out[u] = SensorGrey(in[u], f, options.sensor, Hash(frame_seed, 0x5E45ULL, std::uint64_t(v) * cam.width + u));
        });
      });
      render_s += Seconds(t_frame);
      WriteImage(out_dir / "frames" / fmt::format("frame_{:06d}.png", k), grey);
      const Eigen::Vector3d centre = f.camera_centre;
      for (const Mover& m : movers) {
        const MoverState& st = m.At(k);
        const Eigen::Vector3d c = MoverCentre(city, m, st);
        const auto px = cam.Project(f.cam_from_world * c);
        const double vis = VisibleFraction(city, m, st, cam, f.cam_from_world, centre, imagery, &mover_layer);
        const Eigen::Vector3d w = c + origin;
        csv << fmt::format("{},{},{},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{},{},{:.2f},{:.3f},{:.2f},{:.2f},{:.2f}\n", k,
                           m.id, MoverClassName(m.cls), w.x(), w.y(), w.z(), px ? px->x() : -1e6, px ? px->y() : -1e6,
                           vis, st.speed > 0.2 ? 1 : 0, m.parked ? 1 : 0,
                           90.0 - st.heading * 180 / M_PI, st.speed, m.length, m.width, m.height);
      }
      if (progress) progress->Advance();
    }
  }
  report.frames = options.orbit.frames;
  report.width = cam.width;
  report.height = cam.height;
  report.samples_per_pixel = options.sensor.samples_per_axis * options.sensor.samples_per_axis;
  report.render_seconds = render_s;
  report.render_mpx_per_s = render_s > 0 ? double(cam.width) * cam.height * options.orbit.frames / render_s / 1e6 : 0;
  report.stage_seconds["frames"] = Seconds(t);
  WriteText(out_dir / "truth" / "movers.csv", csv.str());
  spdlog::info("simulate: {} frames of {} x {} at {:.2f} Mpx/s ({} samples per pixel, {} threads)", report.frames,
               cam.width, cam.height, report.render_mpx_per_s, report.samples_per_pixel, report.threads);

  // The LIDAR, orthophotos and truth rasters cover one tile: the built-up square plus a margin.
  const double tile_half = std::min(city.extent, city.half + options.truth.product_margin_m);
  fs::create_directories(out_dir / "quicklook", ec);

  // LIDAR of the LIDAR epoch: vertical first returns at jittered posts, no wall returns.
  t = std::chrono::steady_clock::now();
  {
    const SimLidarOptions& lo = options.lidar;
    const int posts = int(std::floor(2 * tile_half / lo.post_spacing_m));
    PointCloud cloud;
    cloud.crs_wkt = wkt;
    Rng rng = Rng(options.seed).Fork(0x11da7);
    Light flat;
    flat.sun = Eigen::Vector3f(0, 0, 1);
    flat.ambient = 0;
    flat.glint_gain = 0;
    std::vector<Eigen::Vector3f> origins, dirs;
    origins.reserve(std::size_t(posts) * posts);
    for (int j = 0; j < posts; ++j)
      for (int i = 0; i < posts; ++i) {
        const double x = -tile_half + (i + 0.5 + lo.jitter * (rng.Uniform() - 0.5)) * lo.post_spacing_m;
        const double y = -tile_half + (j + 0.5 + lo.jitter * (rng.Uniform() - 0.5)) * lo.post_spacing_m;
        origins.emplace_back(float(x), float(y), lidar_renderer.top());
      }
    const Eigen::Vector3f down(0, 0, -1);
    std::vector<Sample> samples(origins.size());
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, (origins.size() + 15) / 16), [&](const auto& r) {
        Eigen::Vector3f d[16];
        for (auto& v : d) v = down;
        for (std::size_t b = r.begin(); b < r.end(); ++b) {
          const int count = int(std::min<std::size_t>(16, origins.size() - 16 * b));
          lidar_renderer.TraceBatch(count, &origins[16 * b], d, nullptr, flat, &samples[16 * b]);
        }
      });
    });
    double gps_time = 1e5;
    for (std::size_t k = 0; k < origins.size(); ++k) {
      const Sample& s = samples[k];
      gps_time += 1e-5;
      const double noise = rng.Normal(lo.noise_m);
      if (s.t < 0 || s.normal_z < 0.3f) continue;  // a miss, or a wall: no return
      cloud.xyz.emplace_back(origins[k].x() + origin.x(), origins[k].y() + origin.y(),
                             double(origins[k].z()) - s.t + noise + origin.z());
      cloud.intensity.push_back(std::uint16_t(std::clamp(s.radiance / std::max(0.3f, s.normal_z), 0.0f, 1.0f) * 65535.0f));
      cloud.classification.push_back(LasClass(s.cls));
      cloud.return_number.push_back(1);
      cloud.number_of_returns.push_back(1);
      cloud.gps_time.push_back(gps_time);
    }
    LasWriteOptions las;
    las.version_minor = 4;
    las.point_format = 6;
    las.scale = Eigen::Vector3d::Constant(0.001);
    las.creation_day = lo.day_of_year;
    las.creation_year = lo.year;
    las.generating_software = "wami simulate";
    WriteLas(out_dir / "reference" / "lidar.las", cloud, las);
    report.lidar_points = cloud.size();
    cv::Mat heights = RasteriseMaxHeight(cloud, lo.post_spacing_m);
    cv::resize(heights, heights, cv::Size(), 2, 2, cv::INTER_NEAREST);
    WriteImage(out_dir / "quicklook" / "lidar_heights.png", ColourHeights(heights, lo.post_spacing_m / 2));
  }
  report.stage_seconds["lidar"] = Seconds(t);

  // Orthophotos and truth rasters over the whole terrain.
  t = std::chrono::steady_clock::now();
  auto ortho_raster = [&](double gsd, int* w, int* h) {
    *w = *h = int(std::floor(2 * tile_half / gsd));
    Raster r;
    r.geo_transform = GeoTransform::NorthUp(-tile_half + origin.x(), tile_half + origin.y(), gsd);
    r.crs_wkt = wkt;
    return r;
  };
  {
    const SimReferenceOptions& ro = options.reference;
    Light ref = Light::FromSun(ro.sun_azimuth_deg, ro.sun_elevation_deg, options.light.ambient, options.light.glint_gain,
                               options.light.glint_exponent);
    ref.vegetation_inversion = float(ro.vegetation_inversion);
    int w, h;
    Raster r = ortho_raster(ro.gsd_m, &w, &h);
    const Renderer::Ortho o = renderer.RenderOrtho(-tile_half, tile_half, ro.gsd_m, w, h, ref,
                                                   options.sensor.samples_per_axis, Hash(options.seed, 0x0E7FULL), arena);
    cv::Mat grey(h, w, CV_8U);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const double v = std::clamp(ro.gain * options.sensor.exposure_dn * o.radiance.at<float>(y, x) / 255.0, 0.0, 1.0);
        grey.at<std::uint8_t>(y, x) = std::uint8_t(std::lround(255.0 * std::pow(v, ro.gamma)));
      }
    r.bands = {grey};
    r.band_names = {"grey"};
    r.nodata = {std::nullopt};
    WriteGeoTiff(out_dir / "reference" / "ortho.tif", r);
    WriteImage(out_dir / "quicklook" / "reference_ortho.png", grey);
  }
  {
    const SimTruthOptions& to = options.truth;
    int w, h;
    Raster ortho = ortho_raster(to.ortho_gsd_m, &w, &h);
    const Renderer::Ortho o = renderer.RenderOrtho(-tile_half, tile_half, to.ortho_gsd_m, w, h, light,
                                                   options.sensor.samples_per_axis, Hash(options.seed, 0x7E0ULL), arena);
    cv::Mat expected;
    o.radiance.convertTo(expected, CV_32F, options.sensor.exposure_dn, options.sensor.offset_dn);
    ortho.bands = {expected};
    ortho.band_names = {"expected_grey"};
    ortho.nodata = {std::nullopt};
    WriteGeoTiff(out_dir / "truth" / "ortho.tif", ortho);
    cv::Mat ortho8;
    expected.convertTo(ortho8, CV_8U);
    WriteImage(out_dir / "quicklook" / "truth_ortho.png", ortho8);
    Raster dsm = ortho_raster(to.dsm_gsd_m, &w, &h);
    const Renderer::Ortho d = to.dsm_gsd_m == to.ortho_gsd_m
                                  ? o
                                  : renderer.RenderOrtho(-tile_half, tile_half, to.dsm_gsd_m, w, h, light, 1,
                                                         Hash(options.seed, 0xD5ULL), arena);
    dsm.bands = {d.height};
    dsm.band_names = {"height_m"};
    dsm.nodata = {-9999.0};
    WriteImage(out_dir / "quicklook" / "truth_dsm.png", ColourHeights(d.height, to.dsm_gsd_m));
    dsm.bands[0] = d.height.clone();
    cv::patchNaNs(dsm.bands[0], -9999.0);
    WriteGeoTiff(out_dir / "truth" / "dsm.tif", dsm);
    Raster classes = dsm;
    classes.bands = {d.cls};
    classes.band_names = {"surface_class"};
    classes.nodata = {0.0};
    WriteGeoTiff(out_dir / "truth" / "classes.tif", classes);
  }
  report.stage_seconds["rasters"] = Seconds(t);

  // Meshes.
  t = std::chrono::steady_clock::now();
  PlyWriteOptions ply;
  ply.float32 = true;
  ply.offset = origin;
  WritePlyMesh(out_dir / "truth" / "mesh.ply", ToTriangleMesh(city, imagery_mesh, origin, wkt), ply);
  WritePlyMesh(out_dir / "truth" / "mesh_lidar_epoch.ply", ToTriangleMesh(city, lidar_mesh, origin, wkt), ply);
  report.stage_seconds["meshes"] = Seconds(t);

  // Truth cameras: JSON and COLMAP text (world frame = CRS - origin; COLMAP pixel centres at +0.5).
  ordered_json truth;
  truth["schema"] = "wami.simulation_truth";
  truth["version"] = 1;
  truth["crs"] = options.scene.crs;
  truth["origin"] = {origin.x(), origin.y(), origin.z()};
  truth["frame_note"] = "world = CRS coordinates - origin; cam_from_world maps world to camera (x right, y down, z forward)";
  truth["camera"] = CameraToJson(platform.true_camera);
  truth["nominal_camera"] = CameraToJson(platform.nominal_camera);
  truth["boresight_error_deg"] = {{"roll", RadToDeg(platform.boresight_error.roll)},
                                  {"pitch", RadToDeg(platform.boresight_error.pitch)},
                                  {"yaw", RadToDeg(platform.boresight_error.yaw)}};
  truth["nominal_mount_deg"] = {{"roll", RadToDeg(platform.nominal_mount.roll)},
                                {"pitch", RadToDeg(platform.nominal_mount.pitch)},
                                {"yaw", RadToDeg(platform.nominal_mount.yaw)}};
  {
    const Eigen::Matrix3d& r = platform.body_from_camera_true;
    truth["body_from_camera"] = {{r(0, 0), r(0, 1), r(0, 2)}, {r(1, 0), r(1, 1), r(1, 2)}, {r(2, 0), r(2, 1), r(2, 2)}};
  }
  ordered_json frames_json = ordered_json::array();
  std::vector<std::pair<std::string, Rigid3d>> colmap_images;
  for (int k = 0; k < options.orbit.frames; ++k) {
    const FrameTruth& f = platform.frames[k];
    const std::string image = fmt::format("frames/frame_{:06d}.png", k);
    ordered_json fj;
    fj["frame"] = k;
    fj["image"] = image;
    fj["time_s"] = f.time_s;
    fj["cam_from_world"] = PoseToJson(f.cam_from_world);
    fj["camera_centre"] = {f.camera_centre.x(), f.camera_centre.y(), f.camera_centre.z()};
    fj["aim_point"] = {f.aim_point.x(), f.aim_point.y(), f.aim_point.z()};
    fj["attitude_deg"] = {{"yaw", RadToDeg(f.attitude.yaw)}, {"pitch", RadToDeg(f.attitude.pitch)},
                          {"roll", RadToDeg(f.attitude.roll)}};
    fj["gps_error_enu_m"] = {f.gps_error_enu_m.x(), f.gps_error_enu_m.y(), f.gps_error_enu_m.z()};
    fj["ins_error_deg"] = {{"yaw", RadToDeg(f.ins_error_rad[0])}, {"pitch", RadToDeg(f.ins_error_rad[1])},
                           {"roll", RadToDeg(f.ins_error_rad[2])}};
    fj["gain"] = f.gain;
    fj["offset_dn"] = f.offset_dn;
    frames_json.push_back(fj);
    colmap_images.emplace_back(image, f.cam_from_world);
  }
  truth["frames"] = frames_json;
  ordered_json scene_json;
  scene_json["extent_m"] = {-city.extent, -city.extent, city.extent, city.extent};
  scene_json["built_up_half_size_m"] = city.half;
  ordered_json stacks = ordered_json::array();
  for (const Stack& s : city.stacks)
    stacks.push_back({{"x", s.centre.x()}, {"y", s.centre.y()}, {"base_z", s.base_z}, {"height_m", s.height},
                      {"radius_m", s.radius}});
  scene_json["stacks"] = stacks;
  if (city.stadium)
    scene_json["stadium"] = {{"x", city.stadium->centre.x()}, {"y", city.stadium->centre.y()},
                             {"semi_axes_m", {city.stadium->outer_a, city.stadium->outer_b}},
                             {"height_m", city.stadium->height}};
  if (city.construction)
    scene_json["construction_site"] = {city.construction->min().x(), city.construction->min().y(),
                                       city.construction->max().x(), city.construction->max().y()};
  ordered_json tall = ordered_json::array();
  for (const Building& b : city.buildings)
    if (b.height >= 30) tall.push_back({{"x", b.centre.x()}, {"y", b.centre.y()}, {"height_m", b.height + b.ridge}});
  scene_json["tall_buildings"] = tall;
  scene_json["class_codes"] = ordered_json::object();
  for (int c = 0; c <= kClassConstruction; ++c) scene_json["class_codes"][std::to_string(c)] = SurfaceClassName(c);
  truth["scene"] = scene_json;
  truth["products"] = {{"mesh", "truth/mesh.ply"}, {"mesh_lidar_epoch", "truth/mesh_lidar_epoch.ply"},
                       {"dsm", "truth/dsm.tif"}, {"classes", "truth/classes.tif"}, {"ortho", "truth/ortho.tif"},
                       {"movers", "truth/movers.csv"}, {"colmap", "truth/colmap"}};
  SimulateOptions resolved = options;
  truth["options"] = FieldsToJson(ListFields(resolved));
  WriteText(out_dir / "truth" / "truth.json", truth.dump(1) + "\n");
  WriteColmapText(out_dir / "truth" / "colmap", cam, colmap_images,
                  fmt::format("World frame: {} minus ({:.3f}, {:.3f}, {:.3f}); wami simulate truth", options.scene.crs,
                              origin.x(), origin.y(), origin.z()));

  // The manifest: what a real collection carries, and nothing of the truth.
  Dataset ds;
  ds.name = fmt::format("wami-sim-seed{}", options.seed);
  ds.description = fmt::format("wami simulate: {} frames of {} x {} over a synthetic city near ({:.4f}, {:.4f})",
                               options.orbit.frames, cam.width, cam.height, options.scene.centre_lat_deg,
                               options.scene.centre_lon_deg);
  ds.crs = options.scene.crs;
  ds.origin = origin;
  CameraRecord camera;
  camera.id = 0;
  camera.name = "sim-eo-0";
  camera.intrinsics = platform.nominal_camera;
  camera.mount = platform.nominal_mount;
  ds.cameras = {camera};
  for (int k = 0; k < options.orbit.frames; ++k) {
    FrameRecord fr;
    fr.id = k;
    fr.image = fmt::format("frames/frame_{:06d}.png", k);
    fr.time_s = platform.frames[k].time_s;
    fr.camera_id = 0;
    fr.gps_ins = platform.frames[k].reported;
    ds.frames.push_back(fr);
  }
  ds.products = {{"lidar", "reference/lidar.las"}, {"ortho", "reference/ortho.tif"}, {"truth", "truth/truth.json"}};
  report.total_seconds = Seconds(t_start);
  WriteText(out_dir / "simulate_report.json", report.ToJson().dump(2) + "\n");
  WriteDataset(out_dir, ds);
  return report;
}

}  // namespace wami

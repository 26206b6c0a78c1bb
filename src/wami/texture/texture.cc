#include "wami/texture/texture.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/progress.h"
#include "wami/core/statistics.h"
#include "wami/io/image.h"
#include "wami/io/mesh_io.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/geodesy.h"
#include "wami/sensor/stare.h"
#include "wami/texture/ground_skirt.h"

namespace wami {
namespace {
// The ground skirt (ground_skirt.h) of the mesh (world frame) under the footprints of up to 400 of the
// frames, from rays along their image borders.
GroundSkirt SkirtAround(const std::vector<Eigen::Vector3f>& vertices, const std::vector<std::array<std::uint32_t, 3>>& faces,
                        const std::vector<Rigid3d>& poses, const Camera& camera, const TextureOptions& options, double texel) {
  const RayGrid grid(camera);
  const int w = camera.width - 1, h = camera.height - 1;
  const std::array<std::array<int, 2>, 8> border = {{{0, 0}, {w / 2, 0}, {w, 0}, {w, h / 2}, {w, h}, {w / 2, h}, {0, h}, {0, h / 2}}};
  std::vector<SkirtView> views;
  for (std::size_t k = 0; k < poses.size(); k += 1 + poses.size() / 400) {
    SkirtView view;
    view.centre = poses[k].Inverse().translation.cast<float>();
    const Eigen::Matrix3f world_from_cam = poses[k].RotationMatrix().transpose().cast<float>();
    for (const auto& [u, r] : border) view.border_rays.push_back(world_from_cam * grid.Direction(float(u), float(r)));
    views.push_back(std::move(view));
  }
  GroundSkirtOptions so;
  // Cells small enough that no skirt triangle is split for its texels (a split one would lose its flag).
  so.cell_m = std::min(options.skirt_cell_m, 0.6 * options.max_texel_resolution * texel);
  so.min_views = std::min<int>(so.min_views, int(views.size()));
  so.holes_max_m2 = options.skirt_holes_max_m2;
  return BuildGroundSkirt(vertices, faces, views, so);
}
}  // namespace

void TextureOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("texture: " + what); };
  if (!(texel_size_m >= 0 && texel_size_m <= 100)) fail(fmt::format("texel_size_m must be in [0, 100] (0 = auto), got {}", texel_size_m));
  if (max_texel_resolution < 1 || max_texel_resolution > TexelAtlas::kMaxResolution)
    fail(fmt::format("max_texel_resolution must be in [1, {}], got {}", TexelAtlas::kMaxResolution, max_texel_resolution));
  if (frame_step < 1) fail(fmt::format("frame_step must be >= 1, got {}", frame_step));
  if (!(view_azimuth_deg >= -360 && view_azimuth_deg <= 360)) fail(fmt::format("view_azimuth_deg must be in [-360, 360], got {}", view_azimuth_deg));
  if (!(view_halfwidth_deg > 0 && view_halfwidth_deg <= 180)) fail(fmt::format("view_halfwidth_deg must be in (0, 180], got {}", view_halfwidth_deg));
  if (view_sectors != 0 && (view_sectors < 2 || view_sectors > 36)) fail(fmt::format("view_sectors must be 0 (none) or in [2, 36], got {}", view_sectors));
  if (view_sectors != 0 && view_halfwidth_deg < 180) fail("view_sectors makes models of every direction; leave view_halfwidth_deg at 180");
  if (fill_passes < 0 || fill_passes > 1000) fail(fmt::format("fill_passes must be in [0, 1000], got {}", fill_passes));
  if (!(ortho_gsd_m >= 0 && ortho_gsd_m <= 1000)) fail(fmt::format("ortho_gsd_m must be in [0, 1000] (0 = texel size), got {}", ortho_gsd_m));
  if (!(oblique_elevation_deg >= 5 && oblique_elevation_deg <= 85)) fail("oblique_elevation_deg must be in [5, 85]");
  if (!(skirt_cell_m >= 0.5 && skirt_cell_m <= 100)) fail(fmt::format("skirt_cell_m must be in [0.5, 100], got {}", skirt_cell_m));
  if (!(skirt_holes_max_m2 >= 0)) fail(fmt::format("skirt_holes_max_m2 must be >= 0, got {}", skirt_holes_max_m2));
  if (!(sampling.depth_tolerance_m > 0 && sampling.depth_tolerance_m <= 100)) fail("sampling.depth_tolerance_m must be in (0, 100]");
  if (!(sampling.max_incidence_deg > 0 && sampling.max_incidence_deg < 90)) fail("sampling.max_incidence_deg must be in (0, 90)");
  if (sampling.min_fit_texels < 10) fail(fmt::format("sampling.min_fit_texels must be >= 10, got {}", sampling.min_fit_texels));
  if (sampling.fit_stride < 1) fail(fmt::format("sampling.fit_stride must be >= 1, got {}", sampling.fit_stride));
  if (sampling.min_fit_count < 1) fail("sampling.min_fit_count must be >= 1");
}

nlohmann::ordered_json TextureReport::ToJson() const {
  nlohmann::ordered_json j;
  j["triangles"] = triangles;
  j["texels"] = texels;
  j["texel_size_m"] = texel_size_m;
  j["observed_area_fraction"] = observed_area_fraction;
  j["filled_area_fraction"] = filled_area_fraction;
  j["median_observations"] = median_observations;
  j["median_spread_grey"] = median_spread;
  j["skirt_triangles"] = skirt_triangles;
  j["skirt_area_m2"] = skirt_area_m2;
  j["model_bytes"] = model_bytes;
  j["input_megapixels"] = input_megapixels;
  j["accumulate_seconds"] = accumulate_seconds;
  j["megapixels_per_second"] = megapixels_per_second;
  j["total_seconds"] = total_seconds;
  j["warnings"] = warnings;
  if (!view_sectors.empty()) {
    nlohmann::ordered_json vs = nlohmann::ordered_json::array();
    for (const ViewSector& v : view_sectors)
      vs.push_back({{"azimuth_deg", v.azimuth_deg}, {"halfwidth_deg", v.halfwidth_deg}, {"frames", v.frames}, {"file", v.file}});
    j["view_sectors"] = vs;
  }
  nlohmann::ordered_json fr = nlohmann::ordered_json::array();
  for (const auto& f : frames)
    fr.push_back({{"frame", f.frame_id}, {"gain", f.gain}, {"offset", f.offset}, {"normalised", f.normalised},
                  {"texels_seen", f.texels_seen}, {"fit_candidates", f.fit_candidates}, {"fit_texels", f.fit_texels}, {"fit_rms_grey", f.fit_rms},
                  {"view_azimuth_deg", std::isfinite(f.view_azimuth_deg) ? nlohmann::ordered_json(f.view_azimuth_deg) : nlohmann::ordered_json()},
                  {"seconds", f.seconds}});
  j["frames"] = fr;
  return j;
}

namespace {

std::unique_ptr<RayScene> SceneOf(const TextureModel& m) { return std::make_unique<RayScene>(m.vertices(), m.faces()); }

// Area-weighted fractions of observed and filled texels, median observations and spread.
void Summarise(const TextureModel& m, const TexelStats& s, TextureReport* r) {
  double area = 0, observed = 0, filled = 0;
  std::vector<float> counts, spreads;
  const TexelAtlas& atlas = m.atlas();
  for (std::size_t t = 0; t < m.faces().size(); ++t) {
    if (m.IsSkirtFace(std::uint32_t(t))) continue;  // of the mesh's own area
    const auto& f = m.faces()[t];
    const double a = 0.5 * (m.vertices()[f[1]] - m.vertices()[f[0]]).cross(m.vertices()[f[2]] - m.vertices()[f[0]]).norm();
    const int res = atlas.resolution(std::uint32_t(t));
    const double per = a / double(res * res);
    for (std::uint32_t i = atlas.first(std::uint32_t(t)); i < atlas.end(std::uint32_t(t)); ++i) {
      area += per;
      if (s.texels[i].state == kTexelObserved) {
        observed += per;
        if (i % 7 == 0) counts.push_back(s.texels[i].count), spreads.push_back(s.texels[i].spread);
      } else if (s.texels[i].state == kTexelFilled) {
        filled += per;
      }
    }
  }
  r->observed_area_fraction = area > 0 ? observed / area : 0;
  r->filled_area_fraction = area > 0 ? filled / area : 0;
  r->median_observations = counts.empty() ? 0.0 : Median(counts);
  r->median_spread = spreads.empty() ? 0.0 : Median(spreads);
  r->triangles = m.faces().size();
  r->texels = atlas.texel_count();
  r->texel_size_m = atlas.texel_size_m();
  r->model_bytes = double(m.memory_bytes());
}

}  // namespace

TexturedModel BuildTexture(const TextureOptions& options, const Dataset& ds, const CameraSet& cameras,
                           const TriangleMesh& mesh_crs, std::unique_ptr<TextureModel> existing, TextureReport* report,
                           int threads, const std::vector<std::int64_t>& holdout) {
  options.Check();
  const auto t_start = std::chrono::steady_clock::now();
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  TextureReport local;
  TextureReport& rep = report ? *report : local;

  struct Usable {
    const FrameRecord* frame;
    Rigid3d pose;
  };
  std::vector<Usable> usable;
  for (const FrameWithCamera& f : FramesWithCameras(ds, cameras, "texture", &rep.warnings)) {
    const FrameRecord& rec = ds.frames[f.index];
    if (std::find(holdout.begin(), holdout.end(), rec.id) == holdout.end()) usable.push_back({&rec, f.cam_from_world});
  }
  if (usable.empty()) throw Error("texture: no frame has a camera");
  if (options.view_halfwidth_deg < 180) {
    // A reconstruction's faults look alike from one direction: a model of the frames looking the way the
    // frames to be searched do predicts them (docs/texture.md).
    const std::size_t before = usable.size();
    std::erase_if(usable, [&](const Usable& u) {
      const double azimuth = ViewAzimuthDeg(u.pose);
      return !LooksFromWithin(azimuth, options.view_azimuth_deg, options.view_halfwidth_deg);
    });
    if (usable.empty())
      throw Error(fmt::format("texture: no frame looks from within {} deg of azimuth {} deg (of {} with cameras)",
                              options.view_halfwidth_deg, options.view_azimuth_deg, before));
    spdlog::info("texture: {} of {} frames look from within {} deg of azimuth {} deg", usable.size(), before,
                 options.view_halfwidth_deg, options.view_azimuth_deg);
  }

  std::unique_ptr<TextureModel> model = std::move(existing);
  if (!model) {
    if (mesh_crs.faces.empty()) throw Error("texture: the mesh has no triangles");
    std::vector<Eigen::Vector3f> v(mesh_crs.vertices.size());
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = (mesh_crs.vertices[i] - ds.origin).cast<float>();
    double texel = options.texel_size_m;
    if (texel == 0) {
      // Median slant GSD: distance from each camera to where its axis meets the mesh's median height.
      std::vector<float> z;
      for (std::size_t i = 0; i < v.size(); i += 1 + v.size() / 20000) z.push_back(v[i].z());
      const float median_z = Median(std::move(z));
      std::vector<double> gsd;
      for (const Usable& u : usable) {
        const auto aim = AimPoint(u.pose, median_z);
        if (aim) gsd.push_back((u.pose.Inverse().translation - *aim).norm() / cameras.intrinsics.fx());
      }
      if (gsd.empty()) throw Error("texture: no camera looks down at the mesh; give --texel_size_m");
      texel = Median(std::move(gsd));
      spdlog::info("texture: texel size {:.3f} m (median ground sample distance)", texel);
    }
    std::vector<std::array<std::uint32_t, 3>> faces = mesh_crs.faces;
    std::uint32_t skirt_vertices = 0;
    if (options.ground_skirt) {
      std::vector<Rigid3d> poses;
      for (const Usable& u : usable) poses.push_back(u.pose);
      const GroundSkirt skirt = SkirtAround(v, faces, poses, cameras.intrinsics, options, texel);
      const auto first = std::uint32_t(v.size());
      skirt_vertices = std::uint32_t(skirt.vertices.size());
      v.insert(v.end(), skirt.vertices.begin(), skirt.vertices.end());
      for (const auto& f : skirt.faces) faces.push_back({first + f[0], first + f[1], first + f[2]});
      rep.skirt_triangles = skirt.faces.size(), rep.skirt_area_m2 = skirt.area_m2;
      spdlog::info("texture: ground skirt of {} triangles, {:.3f} km^2, where the frames see beyond the mesh", skirt.faces.size(), skirt.area_m2 / 1e6);
    }
    model = std::make_unique<TextureModel>(std::move(v), std::move(faces), texel, options.max_texel_resolution, skirt_vertices);
    model->crs = ds.crs;
    model->origin = ds.origin;
  } else if ((model->origin - ds.origin).norm() > 1e-6) {
    throw Error("texture: the existing model's origin differs from the dataset's; it was built for another collection");
  }
  spdlog::info("texture: {} triangles, {} texels of {:.2f} m, {:.0f} MB", model->faces().size(), model->atlas().texel_count(),
               model->atlas().texel_size_m(), model->memory_bytes() / 1e6);
  std::unique_ptr<RayScene> scene = SceneOf(*model);
  const RayGrid rays(cameras.intrinsics);

  std::vector<const Usable*> todo;
  for (std::size_t k = 0; k < usable.size(); k += std::size_t(options.frame_step))
    if (!model->HasFrame(usable[k].frame->id)) todo.push_back(&usable[k]);
  Progress progress("texture", std::int64_t(todo.size()), "frames");
  const auto t_acc = std::chrono::steady_clock::now();
  for (const Usable* u : todo) {
    cv::Mat image;
    try {
      image = ReadImage(ds.Resolve(u->frame->image));
    } catch (const Error& e) {
      rep.warnings.push_back(fmt::format("frame {}: skipped: {}", u->frame->id, e.what()));
      spdlog::warn("texture: {}", rep.warnings.back());
      progress.Advance();
      continue;
    }
    if (image.cols != cameras.intrinsics.width || image.rows != cameras.intrinsics.height) {
      rep.warnings.push_back(fmt::format("frame {}: image {}x{} differs from the camera's {}x{}; skipped", u->frame->id,
                                         image.cols, image.rows, cameras.intrinsics.width, cameras.intrinsics.height));
      spdlog::warn("texture: {}", rep.warnings.back());
      progress.Advance();
      continue;
    }
    const FrameObservation obs = model->AddFrame(u->frame->id, image, rays, u->pose, *scene, options.sampling, arena);
    if (obs.texels_seen == 0) {
      rep.warnings.push_back(fmt::format("frame {} sees none of the mesh", obs.frame_id));
    } else if (!obs.normalised && model->frames().size() > 1) {
      rep.warnings.push_back(fmt::format("frame {}: {} of its texels were modelled before (fewer than sampling.min_fit_texels "
                                         "or no usable fit); gain 1, offset 0", obs.frame_id, obs.fit_candidates));
    }
    rep.frames.push_back(obs);
    rep.input_megapixels += image.cols * double(image.rows) / 1e6;
    progress.Advance();
  }
  progress.Finish();
  if (!todo.empty() && rep.frames.empty()) throw Error("texture: no frame's image could be read (see the warnings above)");
  rep.accumulate_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_acc).count();
  rep.megapixels_per_second = rep.accumulate_seconds > 0 ? rep.input_megapixels / rep.accumulate_seconds : 0;

  TexturedModel out;
  out.stats = model->Stats(options.fill_passes, arena);
  Summarise(*model, out.stats, &rep);
  // A mesh no frame sees (another CRS or origin, a broken file) would leave a model of nothing but
  // the ground skirt, guessed from the mesh's own heights.
  if (rep.observed_area_fraction == 0 && !rep.frames.empty())
    throw Error("texture: no frame sees the mesh (is it in the cameras' CRS, around the same place?)");
  out.model = std::move(model);
  out.scene = std::move(scene);
  rep.total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  spdlog::info("texture: {} frames added ({:.1f} input Mpx/s); {:.1f} % of the surface seen, {:.1f} % filled; median {} views per texel",
               rep.frames.size(), rep.megapixels_per_second, 100 * rep.observed_area_fraction, 100 * rep.filled_area_fraction,
               rep.median_observations);
  return out;
}

void WriteViewSectors(const TextureOptions& options, const Dataset& ds, const CameraSet& cameras, const TriangleMesh& mesh_crs,
                      const std::filesystem::path& out, TextureReport* report, int threads) {
  options.Check();
  const int n = options.view_sectors;
  if (n == 0) return;
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) throw FileError(out.string(), "cannot create the folder: " + ec.message());
  std::vector<double> azimuths;
  std::vector<std::string> warnings;  // the main model's run reported them
  for (const FrameWithCamera& f : FramesWithCameras(ds, cameras, "texture", &warnings)) azimuths.push_back(ViewAzimuthDeg(f.cam_from_world));
  for (int k = 0; k < n; ++k) {
    TextureOptions sector = options;
    sector.view_sectors = 0;
    sector.view_azimuth_deg = -180.0 + 360.0 * k / n;
    sector.view_halfwidth_deg = std::min(180.0, 360.0 / n);
    TextureReport::ViewSector row{sector.view_azimuth_deg, sector.view_halfwidth_deg, 0, ""};
    row.frames = std::size_t(std::count_if(azimuths.begin(), azimuths.end(), [&](double a) {
      return LooksFromWithin(a, sector.view_azimuth_deg, sector.view_halfwidth_deg);
    }));
    if (row.frames > 0) {
      spdlog::info("texture: view sector {} of {}: {} frames within {:.1f} deg of azimuth {:.1f} deg", k + 1, n, row.frames,
                   sector.view_halfwidth_deg, sector.view_azimuth_deg);
      TextureReport sector_report;
      const TexturedModel model = BuildTexture(sector, ds, cameras, mesh_crs, nullptr, &sector_report, threads);
      row.frames = sector_report.frames.size();
      row.file = fmt::format("view_sector_{}.bin", k);
      model.model->Save(out / row.file);
    }
    report->view_sectors.push_back(row);
  }
}

TexturedModel LoadTexturedModel(const std::filesystem::path& path, int fill_passes, int threads) {
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  TexturedModel out;
  out.model = std::make_unique<TextureModel>(TextureModel::Load(path));
  out.scene = SceneOf(*out.model);
  out.stats = out.model->Stats(fill_passes, arena);
  return out;
}

OrthoGrid OrthoGridOver(const TextureModel& model, double gsd) {
  WAMI_CHECK(gsd > 0);
  Eigen::AlignedBox3f box;
  for (std::size_t i = 0; i < model.vertices().size(); ++i)
    if (!model.IsSkirtVertex(std::uint32_t(i))) box.extend(model.vertices()[i]);  // a true ortho of the mesh only
  OrthoGrid g;
  g.gsd = gsd;
  g.x0 = std::floor(double(box.min().x()) / gsd) * gsd;
  g.y0 = std::ceil(double(box.max().y()) / gsd) * gsd;
  g.width = std::max(1, int(std::ceil((box.max().x() - g.x0) / gsd)));
  g.height = std::max(1, int(std::ceil((g.y0 - box.min().y()) / gsd)));
  g.z_top = box.max().z() + 100.0;
  if (double(g.width) * g.height > 4e8) throw Error(fmt::format("texture: a {}x{} ortho at {} m is too large; use a larger GSD", g.width, g.height, gsd));
  return g;
}

Raster OrthoRaster(const RenderedView& view, const OrthoGrid& grid, const Eigen::Vector3d& origin, const std::string& crs_wkt) {
  Raster r;
  cv::Mat height = view.height + origin.z();  // NaN stays NaN
  r.bands = {view.expected.clone(), view.spread.clone(), height};
  r.band_names = {"expected", "spread", "height"};
  r.nodata = {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN(),
              std::numeric_limits<double>::quiet_NaN()};
  r.geo_transform = GeoTransform::NorthUp(grid.x0 + origin.x(), grid.y0 + origin.y(), grid.gsd);
  r.crs_wkt = crs_wkt;
  return r;
}

cv::Mat IntensityPicture(const cv::Mat& expected) {
  std::vector<float> values;
  for (int r = 0; r < expected.rows; r += 2)
    for (int c = 0; c < expected.cols; c += 2)
      if (const float e = expected.at<float>(r, c); !std::isnan(e)) values.push_back(e);
  float lo = 0, hi = 255;
  if (values.size() > 100) {
    std::sort(values.begin(), values.end());
    lo = values[values.size() / 100], hi = std::max(lo + 1.0f, values[values.size() * 99 / 100]);
  }
  const float scale = 255.0f / (hi - lo);
  cv::Mat out(expected.size(), CV_8UC3);
  for (int r = 0; r < expected.rows; ++r)
    for (int c = 0; c < expected.cols; ++c) {
      const float e = expected.at<float>(r, c);
      if (std::isnan(e)) {
        out.at<cv::Vec3b>(r, c) = cv::Vec3b(60, 45, 40);
      } else {
        const auto g = std::uint8_t(std::clamp((e - lo) * scale, 0.0f, 255.0f) + 0.5f);
        out.at<cv::Vec3b>(r, c) = cv::Vec3b(g, g, g);
      }
    }
  return out;
}

std::pair<Camera, Rigid3d> ViewpointCamera(const TextureModel& model, double azimuth_deg, double elevation_deg, int width) {
  // Centre and extent robust to stray far-away facets: the median vertex, and the 97th percentile of
  // the distances from it.
  const auto& v = model.vertices();
  std::vector<float> xs, ys, zs;
  for (std::size_t i = 0; i < v.size(); i += 1 + v.size() / 50000)
    if (!model.IsSkirtVertex(std::uint32_t(i))) xs.push_back(v[i].x()), ys.push_back(v[i].y()), zs.push_back(v[i].z());
  const Eigen::Vector3d centre(Median(xs), Median(ys), Median(zs));
  std::vector<float> dist;
  for (std::size_t i = 0; i < xs.size(); ++i) dist.push_back(float((Eigen::Vector3d(xs[i], ys[i], zs[i]) - centre).norm()));
  std::nth_element(dist.begin(), dist.begin() + dist.size() * 97 / 100, dist.end());
  const double radius = std::max(1.0, double(dist[dist.size() * 97 / 100]));
  const double az = azimuth_deg * M_PI / 180, el = std::clamp(elevation_deg, -89.0, 89.0) * M_PI / 180;  // never straight down: the image x axis needs a horizontal
  const Eigen::Vector3d to_viewer(std::sin(az) * std::cos(el), std::cos(az) * std::cos(el), std::sin(el));
  const double half_fov = 18 * M_PI / 180;
  const double distance = radius / std::sin(half_fov);
  const Eigen::Vector3d eye = centre + distance * to_viewer;
  const Eigen::Vector3d z = -to_viewer;
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d cam_from_world_r;
  cam_from_world_r.row(0) = x.transpose(), cam_from_world_r.row(1) = y.transpose(), cam_from_world_r.row(2) = z.transpose();
  const int height = std::max(8, int(width * 0.75));
  const double f = 0.5 * width / std::tan(half_fov);
  const Camera cam = Camera::Pinhole(width, height, f, 0.5 * (width - 1), 0.5 * (height - 1));
  return {cam, Rigid3d(cam_from_world_r, -cam_from_world_r * eye)};
}

Raster TrueOrthoRaster(const TextureOptions& options, const TexturedModel& textured, int threads, RenderedView* view) {
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  const TextureModel& m = *textured.model;
  const double gsd = options.ortho_gsd_m > 0 ? options.ortho_gsd_m : m.atlas().texel_size_m();
  const OrthoGrid grid = OrthoGridOver(m, gsd);
  RenderedView ortho = RenderOrtho(*textured.scene, textured.surface(), grid, kMeshOnlyLayers, arena);
  const std::string wkt = m.crs.empty() ? std::string() : ProjectedCrs(m.crs).wkt();
  Raster raster = OrthoRaster(ortho, grid, m.origin, wkt);
  if (view) *view = std::move(ortho);
  return raster;
}

void WriteTexture(const std::filesystem::path& out, const TextureOptions& options, const TexturedModel& textured,
                  const TextureReport& report, int threads) {
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) throw FileError(out.string(), "cannot create the folder: " + ec.message());
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  const TextureModel& m = *textured.model;
  textured.model->Save(out / "texture_model.bin");
  RenderedView ortho;
  WriteGeoTiff(out / "ortho.tif", TrueOrthoRaster(options, textured, threads, &ortho));
  WriteImage(out / "ortho.png", IntensityPicture(ortho.expected));
  const auto [cam, pose] = ViewpointCamera(m, 200, options.oblique_elevation_deg, 1200);
  const RayGrid rays(cam);
  WriteImage(out / "oblique.png", IntensityPicture(RenderPerspective(*textured.scene, textured.surface(), rays, pose, kMeshOnlyLayers, arena).expected));
  WriteFileAtomic(out / "texture_report.json", report.ToJson().dump(2) + "\n");
}

namespace {

cv::Mat MaskPicture(const cv::Mat& mask) {
  cv::Mat out(mask.size(), CV_8U);
  const std::uint8_t lut[5] = {0, 255, 160, 80, 200};
  for (int r = 0; r < mask.rows; ++r)
    for (int c = 0; c < mask.cols; ++c) out.at<std::uint8_t>(r, c) = lut[std::min<int>(4, mask.at<std::uint8_t>(r, c))];
  return out;
}

double CoveredFraction(const cv::Mat& mask) {
  return mask.empty() ? 0.0
                      : double(cv::countNonZero(mask == kTexelObserved) + cv::countNonZero(mask == kTexelFilled) +
                               cv::countNonZero(mask == kTexelGuessed)) / double(mask.total());
}

}  // namespace

nlohmann::ordered_json RenderToFiles(const RenderRequest& request) {
  std::filesystem::path model_path = request.model;
  if (std::filesystem::is_directory(model_path)) model_path /= "texture_model.bin";
  const TexturedModel textured = LoadTexturedModel(model_path, 8, request.threads);
  const TextureModel& m = *textured.model;
  std::error_code ec;
  std::filesystem::create_directories(request.out, ec);
  if (ec) throw FileError(request.out.string(), "cannot create the folder: " + ec.message());
  tbb::task_arena arena(request.threads > 0 ? request.threads : tbb::task_arena::automatic);
  nlohmann::ordered_json j;
  if (request.ortho) {
    if (!(request.gsd_m >= 0 && request.gsd_m < 1000)) throw InvalidOption(fmt::format("render: --gsd must be in [0, 1000), got {}", request.gsd_m));
    const OrthoGrid grid = OrthoGridOver(m, request.gsd_m > 0 ? request.gsd_m : m.atlas().texel_size_m());
    const auto t0 = std::chrono::steady_clock::now();
    const RenderedView view = RenderOrtho(*textured.scene, textured.surface(), grid, kMeshOnlyLayers, arena);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::string wkt = m.crs.empty() ? std::string() : ProjectedCrs(m.crs).wkt();
    WriteGeoTiff(request.out / "ortho.tif", OrthoRaster(view, grid, m.origin, wkt));
    WriteImage(request.out / "ortho.png", IntensityPicture(view.expected));
    j["files"] = {"ortho.tif", "ortho.png"};
    j["width"] = grid.width, j["height"] = grid.height, j["gsd_m"] = grid.gsd;
    j["covered_fraction"] = CoveredFraction(view.mask);
    j["render_seconds"] = seconds;
    j["megapixels_per_second"] = grid.width * double(grid.height) / 1e6 / std::max(seconds, 1e-9);
    return j;
  }
  if (request.cameras.empty()) throw InvalidOption("render: give --cameras (and --frame), or --ortho");
  const CameraSet cams = ReadCameraSet(request.cameras);
  std::int64_t frame = 0;
  if (request.frame) {
    frame = *request.frame;
    if (!cams.cam_from_world.count(frame)) throw FileError(request.cameras.string(), fmt::format("no camera for frame {}", frame));
  } else {
    if (cams.cam_from_world.size() != 1)
      throw FileError(request.cameras.string(), fmt::format("holds {} cameras; choose one with --frame", cams.cam_from_world.size()));
    frame = cams.cam_from_world.begin()->first;
  }
  // The camera file's world frame may sit at another origin than the model's.
  const Rigid3d pose = cams.InWorldAt(cams.cam_from_world.at(frame), m.origin);
  const RayGrid rays(cams.intrinsics);
  const auto t0 = std::chrono::steady_clock::now();
  const RenderedView view = RenderPerspective(*textured.scene, textured.surface(), rays, pose, {true, true}, arena);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  Raster r;
  std::vector<cv::Mat> normal;
  cv::split(view.normal, normal);
  for (cv::Mat& n : normal) n.setTo(std::numeric_limits<float>::quiet_NaN(), view.mask == kTexelNoSurface);
  r.bands = {view.expected, view.spread, view.range, normal[0], normal[1], normal[2]};
  r.band_names = {"expected", "spread", "range", "normal_x", "normal_y", "normal_z"};
  r.nodata.assign(6, std::numeric_limits<double>::quiet_NaN());
  const std::string name = fmt::format("frame_{}", frame);
  WriteGeoTiff(request.out / (name + ".tif"), r);
  WriteImage(request.out / (name + ".png"), IntensityPicture(view.expected));
  WriteImage(request.out / (name + "_mask.png"), MaskPicture(view.mask));
  j["files"] = {name + ".tif", name + ".png", name + "_mask.png"};
  j["frame"] = frame;
  j["width"] = cams.intrinsics.width, j["height"] = cams.intrinsics.height;
  j["covered_fraction"] = CoveredFraction(view.mask);
  j["render_seconds"] = seconds;
  j["megapixels_per_second"] = cams.intrinsics.width * double(cams.intrinsics.height) / 1e6 / std::max(seconds, 1e-9);
  return j;
}

}  // namespace wami

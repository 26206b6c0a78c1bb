// `wami georegister` end to end: inputs from files, registration, outputs and pictures.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"
#include "wami/georegister/georegister.h"
#include "wami/io/cameras_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/obj.h"
#include "wami/io/ply.h"
#include "wami/io/quicklook.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace {

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

struct ModelInput {
  bool is_mesh = false;
  PointCloud cloud;  // the cloud, or the mesh's vertices
  TriangleMesh mesh;
  std::string ext;
};

ModelInput ReadModel(const std::filesystem::path& path, double sample_spacing_crs) {
  ModelInput m;
  m.ext = Lower(path.extension().string());
  if (m.ext == ".las") {
    m.cloud = ReadLas(path);
  } else if (m.ext == ".ply") {
    if (ReadPlyHeader(path).FaceCount() > 0) {
      m.is_mesh = true;
      m.mesh = ReadPlyMesh(path);
    } else {
      m.cloud = ReadPlyPointCloud(path);
    }
  } else if (m.ext == ".obj") {
    m.is_mesh = true;
    m.mesh = ReadObjMesh(path);
  } else {
    throw FileError(path.string(), "not a model this command reads (expected .ply, .las or .obj)");
  }
  if (m.is_mesh) m.cloud = SampleSurface(m.mesh, sample_spacing_crs);
  return m;
}

// Meshes are sampled at half the grid spacing, in the file's CRS units.
double MeshSampleSpacing(const GeoregisterOptions& o, const std::filesystem::path& path) {
  std::string crs;
  const std::string ext = Lower(path.extension().string());
  if (ext == ".ply") crs = ReadPlyHeader(path).crs_wkt;
  const double mpu = crs.empty() ? 1.0 : DescribeCrs(crs).metres_per_unit;
  return o.grid_spacing_m / 2 / mpu;
}

PointCloud ReadReference(const std::filesystem::path& path) {
  const std::string ext = Lower(path.extension().string());
  if (ext == ".las") return ReadLas(path, LasReadOptions{.xyz_only = true});
  if (ext == ".ply") return ReadPlyPointCloud(path);
  throw FileError(path.string(), "not a reference cloud this command reads (expected .las or .ply)");
}

cv::Mat GridMat(const std::vector<float>& v, const GridSpec& spec) {
  return cv::Mat(spec.rows, spec.cols, CV_32F, const_cast<float*>(v.data())).clone();
}

cv::Mat Panel(const cv::Mat& picture, const std::string& caption, int width) {
  cv::Mat scaled;
  const double f = double(width) / picture.cols;
  cv::resize(picture, scaled, cv::Size(width, std::max(1, int(std::lround(picture.rows * f)))), 0, 0, f > 1 ? cv::INTER_NEAREST : cv::INTER_AREA);
  cv::Mat out(scaled.rows + 28, width, CV_8UC3, cv::Scalar(255, 255, 255));
  scaled.copyTo(out(cv::Rect(0, 28, width, scaled.rows)));
  cv::putText(out, caption, {6, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  return out;
}

cv::Mat StackRows(const std::vector<cv::Mat>& rows) {
  int h = 0, w = 0;
  for (const cv::Mat& m : rows) h += m.rows, w = std::max(w, m.cols);
  cv::Mat out(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  int y = 0;
  for (const cv::Mat& m : rows) {
    m.copyTo(out(cv::Rect(0, y, m.cols, m.rows)));
    y += m.rows;
  }
  return out;
}

cv::Mat SideBySide(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat out(std::max(a.rows, b.rows), a.cols + b.cols + 8, CV_8UC3, cv::Scalar(255, 255, 255));
  a.copyTo(out(cv::Rect(0, 0, a.cols, a.rows)));
  b.copyTo(out(cv::Rect(a.cols + 8, 0, b.cols, b.rows)));
  return out;
}

// The coarse search's metric over (dx, dy), Turbo colours, the chosen offset as a white cross.
cv::Mat MetricSurfacePicture(const AlignResult& a, const Eigen::Vector2d& chosen) {
  const int n = a.surface_side;
  cv::Mat v(n, n, CV_32F, const_cast<float*>(a.surface.data()));
  double lo, hi;
  cv::minMaxLoc(v, &lo, &hi);
  cv::Mat u8;
  v.convertTo(u8, CV_8U, hi > lo ? 255 / (hi - lo) : 1, hi > lo ? -lo * 255 / (hi - lo) : 0);
  cv::Mat colour;
  cv::applyColorMap(u8, colour, cv::COLORMAP_TURBO);
  const int cell = std::max(4, (440 + n - 1) / n);
  cv::Mat big;
  cv::resize(colour, big, cv::Size(n * cell, n * cell), 0, 0, cv::INTER_NEAREST);
  const int reach = n / 2;
  auto at = [&](const Eigen::Vector2d& d) {
    return cv::Point(int(std::lround((d.x() / a.coarse_spacing_m + reach + 0.5) * cell)),
                     int(std::lround((reach - d.y() / a.coarse_spacing_m + 0.5) * cell)));
  };
  cv::circle(big, at({0, 0}), cell / 2 + 2, cv::Scalar(160, 160, 160), 1, cv::LINE_AA);
  const cv::Point p = at(chosen);
  cv::line(big, p - cv::Point(8, 0), p + cv::Point(8, 0), cv::Scalar(255, 255, 255), 2);
  cv::line(big, p - cv::Point(0, 8), p + cv::Point(0, 8), cv::Scalar(255, 255, 255), 2);
  return Panel(big, fmt::format("MI over offset +-{:.0f} m ({:.0f} m steps); +: result", reach * a.coarse_spacing_m, a.coarse_spacing_m),
               big.cols);
}

Raster GridRaster(const GridSpec& spec, const Eigen::Vector2d& pivot, double mpu, const std::string& crs,
                  const std::vector<std::pair<std::string, const std::vector<float>*>>& bands) {
  Raster r;
  r.geo_transform = GeoTransform::NorthUp(pivot.x() + spec.left / mpu, pivot.y() + spec.top / mpu, spec.spacing / mpu);
  r.crs_wkt = crs;
  for (const auto& [name, v] : bands) {
    cv::Mat m = GridMat(*v, spec);
    if (mpu != 1 && name != "residual_m") m /= mpu;  // heights in the CRS's unit like the inputs
    r.bands.push_back(m);
    r.band_names.push_back(name);
    r.nodata.push_back(std::numeric_limits<double>::quiet_NaN());
  }
  return r;
}

}  // namespace

nlohmann::ordered_json RunGeoregister(const GeoregisterOptions& options, const OrthoRegisterOptions& ortho_options,
                                      const GeoregisterRequest& req) {
  options.Check();
  ortho_options.Check();
  if (req.lidar.empty() && (req.model_ortho.empty() || req.reference_ortho.empty()))
    throw InvalidOption("georegister: give --lidar, or --model-ortho with --reference-ortho (or all three)");
  if (req.model_ortho.empty() != req.reference_ortho.empty())
    throw InvalidOption("georegister: --model-ortho and --reference-ortho go together");
  if (req.model.empty() && !req.lidar.empty()) throw InvalidOption("georegister: --lidar needs --model");
  nlohmann::ordered_json report;
  report["schema"] = "wami.georegister_report";
  report["version"] = 1;
  GeoregisterOptions o3 = options;
  OrthoRegisterOptions o2 = ortho_options;
  report["options"] = FieldsToJson(ListFields(o3));
  report["ortho_options"] = FieldsToJson(ListFields(o2));
  std::error_code ec;
  std::filesystem::create_directories(req.out, ec);
  if (ec) throw FileError(req.out.string(), "cannot create the folder: " + ec.message());

  std::optional<Sim3d> ref_from_model;
  std::optional<Sim3d> frame;     // the cameras' frame's registration (FrameRegistration): the 3D one's unless an agreeing ortho adds to it
  bool frame_from_ortho = false;  // its rotation about the vertical is a confident 3D-to-2D one's
  double pivot_z = 0;             // the 3D registration's pivot height (CRS units)
  std::string crs;
  ModelInput model;
  if (!req.lidar.empty()) {
    model = ReadModel(req.model, MeshSampleSpacing(options, req.model));
    const PointCloud lidar = ReadReference(req.lidar);
    spdlog::info("georegister: model {} ({} points), reference {} ({} points)", req.model.string(), model.cloud.size(),
                 req.lidar.string(), lidar.size());
    GeoregisterResult r;
    try {
      r = Georegister(options, model.cloud, lidar);
    } catch (const InvalidOption&) {
      throw;
    } catch (const Error& e) {
      throw Error(fmt::format("{} vs {}: {}", req.model.string(), req.lidar.string(), e.what()));
    }
    const GeoregisterReport& g = r.report;
    ref_from_model = frame = g.ref_from_model;
    pivot_z = g.pivot_crs.z();
    crs = g.crs_wkt;
    report["inputs"] = {{"model", req.model.string()}, {"reference", req.lidar.string()}};
    report["georegister_3d"] = g.ToJson();
    spdlog::info("georegister: shift at pivot ({:.2f}, {:.2f}, {:.2f}) m, rotation {:.4f} deg, scale {:.6f}; {} s{}",
                 (g.ref_from_model * g.pivot_crs - g.pivot_crs).x() * g.metres_per_unit,
                 (g.ref_from_model * g.pivot_crs - g.pivot_crs).y() * g.metres_per_unit,
                 (g.ref_from_model * g.pivot_crs - g.pivot_crs).z() * g.metres_per_unit,
                 RotationAngle(g.ref_from_model.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI, g.ref_from_model.scale,
                 fmt::format("{:.2f}", g.total_seconds), g.low_confidence ? " (LOW CONFIDENCE)" : "");
    // Grids and pictures.
    const Eigen::Vector2d pivot = g.pivot_crs.head<2>();
    const std::vector<float> residual = ResidualMap(r);
    WriteGeoTiff(req.out / "grid_reference.tif",
                 GridRaster(r.reference_grid.spec, pivot, g.metres_per_unit, crs,
                            {{"altitude", &r.reference_grid.altitude}, {"altitude_std", &r.reference_grid.altitude_std}, {"residual_m", &residual}}));
    WriteGeoTiff(req.out / "grid_model.tif", GridRaster(r.model_grid.spec, pivot, g.metres_per_unit, crs,
                                                         {{"altitude", &r.model_grid.altitude}, {"altitude_std", &r.model_grid.altitude_std}}));
    const int w = 420;
    const double sp = options.grid_spacing_m;
    const cv::Mat grids = StackRows(
        {SideBySide(Panel(ColourHeights(GridMat(r.model_grid.altitude, r.model_grid.spec), sp, false), "model Altitude", w),
                    Panel(ColourHeights(GridMat(r.reference_grid.altitude, r.reference_grid.spec), sp, false), "reference Altitude", w)),
         SideBySide(Panel(ColourHeights(GridMat(r.model_grid.altitude_std, r.model_grid.spec), sp, false), "model AltitudeStd", w),
                    Panel(ColourHeights(GridMat(r.reference_grid.altitude_std, r.reference_grid.spec), sp, false), "reference AltitudeStd", w))});
    WriteImage(req.out / "grids.png", grids);
    WriteImage(req.out / "residual.png",
               Panel(ColourSigned(GridMat(residual, r.reference_grid.spec), 2.0),
                     "reference - registered model altitude, -2 (blue) .. +2 m (red)", std::max(w, std::min(900, r.reference_grid.spec.cols))));
    if (r.align.surface_side > 0) WriteImage(req.out / "metric_surface.png", MetricSurfacePicture(r.align, g.search_offset_m));
  }

  if (!req.model_ortho.empty()) {
    const Raster mo = ReadRaster(req.model_ortho);
    Raster ro = ReadRaster(req.reference_ortho);
    if (ro.crs_wkt.empty() && !crs.empty()) ro.crs_wkt = crs;
    OrthoRegisterReport o;
    try {
      o = RegisterOrtho(ortho_options, mo, ro);
    } catch (const InvalidOption&) {
      throw;
    } catch (const Error& e) {
      throw Error(fmt::format("{} vs {}: {}", req.model_ortho.string(), req.reference_ortho.string(), e.what()));
    }
    nlohmann::ordered_json oj = o.ToJson();
    if (ref_from_model) {
      // Independent check of the 3D result: its horizontal shift at the ortho's pivot vs the 2D one.
      const Eigen::Vector2d shift3d = ShiftAtOrthoPivot(*ref_from_model, o);
      oj["shift_3d_at_pivot_m"] = {shift3d.x(), shift3d.y()};
      oj["difference_from_3d_m"] = OrthoDifferenceFrom3d(*ref_from_model, o);
      oj["agrees_with_3d"] = OrthoAgreesWith3d(*ref_from_model, o);
      if (oj["agrees_with_3d"].get<bool>()) {
        frame_from_ortho = true;
        frame = FrameRegistration(*ref_from_model, pivot_z, o);
      }
    } else {
      // Ortho only: the horizontal similarity about the pivot, heights unchanged.
      const double m = o.metres_per_unit;
      const Eigen::Vector3d c(o.pivot_crs.x(), o.pivot_crs.y(), 0);
      const Sim3d about(o.transform.scale, Eigen::Quaterniond(Eigen::AngleAxisd(o.transform.angle, Eigen::Vector3d::UnitZ())),
                        Eigen::Vector3d(o.transform.translation.x() / m, o.transform.translation.y() / m, 0));
      // Heights are left as they are (an ortho says nothing about them), so the scale applies to x, y
      // only in spirit: a Sim3d scales z too, by the same tiny factor about z = 0.
      ref_from_model = Sim3d(1, Eigen::Quaterniond::Identity(), c) * about * Sim3d(1, Eigen::Quaterniond::Identity(), -c);
      frame = ref_from_model;
      frame_from_ortho = !o.low_confidence;
      crs = ro.crs_wkt;
    }
    report["inputs"]["model_ortho"] = req.model_ortho.string();
    report["inputs"]["reference_ortho"] = req.reference_ortho.string();
    report["georegister_2d"] = oj;
    spdlog::info("georegister: ortho shift ({:.2f}, {:.2f}) m, rotation {:.4f} deg, scale {:.6f}; {:.2f} s{}", o.transform.translation.x(),
                 o.transform.translation.y(), o.transform.angle * 180 / M_PI, o.transform.scale, o.seconds,
                 o.low_confidence ? " (LOW CONFIDENCE)" : "");
  }

  // The transform, and the model and cameras moved by it.
  {
    auto& f = report["frame_registration"];
    f["maps"] = "the cameras' frame -> reference (cameras_registered.json; the detections in wami run): p_ref = matrix * p (CRS units)";
    f["from"] = !report.contains("georegister_3d") ? "3d-to-2d (heights unchanged)"
                : frame_from_ortho                ? "3d (tilt, heights) + 3d-to-2d (horizontal, rotation about the vertical, scale)"
                                                  : "3d";
    f["matrix"] = SimilarityMatrixJson(*frame);
    f["scale"] = frame->scale;
    f["rotation_deg"] = RotationAngle(frame->rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI;
    f["mount_turned"] = false;  // whether cameras_registered.json's mount took its turn (below)
  }
  nlohmann::ordered_json outputs = nlohmann::ordered_json::array();
  if (report.contains("georegister_3d")) {
    WriteFileAtomic(req.out / "transform.json", report["georegister_3d"]["transform"].dump(2) + "\n");
    outputs.push_back("transform.json");
  }
  if (!req.model.empty()) {
    if (model.cloud.empty() && !model.is_mesh) model = ReadModel(req.model, MeshSampleSpacing(options, req.model));
    const std::filesystem::path name = "model_registered" + model.ext;
    if (model.is_mesh) {
      ApplySimilarity(*ref_from_model, &model.mesh);
      if (model.ext == ".obj") WriteObjMesh(req.out / name, model.mesh);
      else WritePlyMesh(req.out / name, model.mesh);
    } else {
      ApplySimilarity(*ref_from_model, &model.cloud);
      if (model.ext == ".las") WriteLas(req.out / name, model.cloud);
      else WritePlyPointCloud(req.out / name, model.cloud);
    }
    outputs.push_back(name.string());
  }
  if (!req.cameras.empty()) {
    std::ifstream in(req.cameras);
    if (!in) throw FileError(req.cameras.string(), "cannot open");
    nlohmann::json cams;
    try {
      cams = nlohmann::json::parse(in);
      if (!cams.contains("frames") || !cams["frames"].is_array()) throw FileError(req.cameras.string(), "no 'frames' list (not a wami.cameras file)");
      cams = TransformCameras(cams, *frame, frame_from_ortho);
      if (cams.contains("mount_turned_deg")) {
        report["frame_registration"]["mount_turned"] = true;
        report["frame_registration"]["mount_turned_deg"] = cams["mount_turned_deg"];
      }
    } catch (const nlohmann::json::exception& e) {
      throw FileError(req.cameras.string(), std::string("malformed camera file: ") + e.what());
    }
    WriteFileAtomic(req.out / "cameras_registered.json", cams.dump(1) + "\n");
    outputs.push_back("cameras_registered.json");
    // The same cameras for COLMAP and TeleSculptor / MAP-Tk, as wami calibrate writes its own (world =
    // CRS - the file's origin).
    const CameraSet registered = ReadCameraSet(req.out / "cameras_registered.json");
    std::vector<std::pair<std::string, Rigid3d>> images;
    std::filesystem::create_directories(req.out / "krtd", ec);
    if (ec) throw FileError((req.out / "krtd").string(), "cannot create the folder: " + ec.message());
    for (const auto& f : cams["frames"]) {
      const std::string image = f.contains("image") && f["image"].is_string() ? f["image"].get<std::string>()
                                                                              : fmt::format("frame_{:06d}", f.value("frame", 0));
      images.emplace_back(image, PoseFromJson(f["cam_from_world"]));
      WriteKrtd(req.out / "krtd" / (std::filesystem::path(image).stem().string() + ".krtd"), registered.intrinsics, images.back().second);
    }
    WriteColmapText(req.out / "colmap", registered.intrinsics, images,
                    fmt::format("World frame: {} minus ({:.3f}, {:.3f}, {:.3f}); wami georegister (the cameras moved by its frame registration)",
                                registered.crs, registered.origin.x(), registered.origin.y(), registered.origin.z()));
    outputs.push_back("krtd/");
    outputs.push_back("colmap/");
  }
  for (const char* f : {"grid_reference.tif", "grid_model.tif", "grids.png", "residual.png", "metric_surface.png"})
    if (std::filesystem::exists(req.out / f)) outputs.push_back(f);
  report["outputs"] = outputs;
  WriteFileAtomic(req.out / "georegister_report.json", report.dump(2) + "\n");
  return report;
}

}  // namespace wami

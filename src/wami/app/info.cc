#include "wami/app/info.h"

#include <cmath>
#include <fstream>
#include <map>
#include <numbers>
#include <opencv2/core.hpp>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"
#include "wami/io/las.h"
#include "wami/io/obj.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace {

json Range(double lo, double hi) { return json::array({lo, hi}); }

json BoundsJson(const Eigen::AlignedBox3d& b) {
  if (b.isEmpty()) return nullptr;
  return {{"x", Range(b.min().x(), b.max().x())}, {"y", Range(b.min().y(), b.max().y())}, {"z", Range(b.min().z(), b.max().z())}};
}

json CrsJson(const std::string& wkt) {
  if (wkt.empty()) return "none";
  try {
    const CrsDescription d = DescribeCrs(wkt);
    json j = {{"name", d.name}, {"type", d.type}};
    if (d.epsg) j["epsg"] = *d.epsg;
    if (!d.datum.empty()) j["datum"] = d.datum;
    if (!d.linear_unit.empty()) j["unit"] = fmt::format("{} ({} m)", d.linear_unit, d.metres_per_unit);
    return j;
  } catch (const Error& e) {
    return {{"unparsed", wkt.substr(0, 80)}, {"problem", e.what()}};
  }
}

template <typename T>
json Histogram(const std::vector<T>& values) {
  std::map<int, std::uint64_t> h;
  for (T v : values) ++h[int(v)];
  json j = json::object();
  for (auto [k, n] : h) j[std::to_string(k)] = n;
  return j;
}

json SummarizeLas(const fs::path& path, const InfoOptions& o) {
  LasHeaderInfo h;
  PointCloud cloud;
  if (o.stats) cloud = ReadLas(path, {}, &h);
  else h = ReadLasHeader(path);
  json j = {{"type", "LAS point cloud"},
            {"version", fmt::format("{}.{}", h.version_major, h.version_minor)},
            {"point_format", h.point_format},
            {"record_length", h.record_length},
            {"points", h.point_count},
            {"software", h.generating_software},
            {"system", h.system_identifier},
            {"created", fmt::format("{} day {}", h.creation_year, h.creation_day)},
            {"crs", CrsJson(h.crs_wkt)},
            {"crs_record", h.crs_source.empty() ? "none" : h.crs_source},
            {"scale", {h.scale.x(), h.scale.y(), h.scale.z()}},
            {"offset", {h.offset.x(), h.offset.y(), h.offset.z()}},
            {"header_bounds", BoundsJson(Eigen::AlignedBox3d(h.min, h.max))}};
  if (!h.extra_bytes.empty()) j["extra_bytes"] = h.extra_bytes;
  if (o.stats && !cloud.empty()) {
    const Eigen::AlignedBox3d b = cloud.Bounds();
    j["bounds"] = BoundsJson(b);
    j["attributes"] = cloud.AttributeNames();
    j["classification"] = Histogram(cloud.classification);
    j["return_number"] = Histogram(cloud.return_number);
    if (!cloud.intensity.empty()) {
      const auto [lo, hi] = std::minmax_element(cloud.intensity.begin(), cloud.intensity.end());
      j["intensity"] = Range(*lo, *hi);
    }
    if (!cloud.gps_time.empty()) {
      const auto [lo, hi] = std::minmax_element(cloud.gps_time.begin(), cloud.gps_time.end());
      j["gps_time"] = Range(*lo, *hi);
    }
    const double tol = h.scale.maxCoeff();
    if ((b.min() - h.min).cwiseAbs().maxCoeff() > tol || (b.max() - h.max).cwiseAbs().maxCoeff() > tol)
      j["warning"] = "the header's bounds differ from the points' bounds";
  }
  return j;
}

json SummarizePly(const fs::path& path, const InfoOptions& o) {
  const PlyHeaderInfo h = ReadPlyHeader(path);
  json j = {{"format", h.format}};
  json elements = json::object();
  for (const auto& e : h.elements) elements[e.name] = {{"count", e.count}, {"properties", e.properties}};
  j["elements"] = elements;
  j["crs"] = CrsJson(h.crs_wkt);
  if (h.FaceCount() > 0) {
    j["type"] = "PLY triangle mesh";
    if (o.stats) {
      const TriangleMesh m = ReadPlyMesh(path);
      j["vertices"] = m.vertices.size();
      j["triangles"] = m.faces.size();
      j["surface_area"] = m.SurfaceArea();
      j["bounds"] = BoundsJson(m.Bounds());
    }
  } else {
    j["type"] = "PLY point cloud";
    j["points"] = h.VertexCount();
    if (o.stats) {
      const PointCloud c = ReadPlyPointCloud(path);
      j["bounds"] = BoundsJson(c.Bounds());
      j["attributes"] = c.AttributeNames();
    }
  }
  return j;
}

json SummarizeObj(const fs::path& path) {
  const TriangleMesh m = ReadObjMesh(path);
  return {{"type", "OBJ triangle mesh"}, {"vertices", m.vertices.size()}, {"triangles", m.faces.size()},
          {"normals", !m.vertex_normals.empty()}, {"surface_area", m.SurfaceArea()}, {"bounds", BoundsJson(m.Bounds())},
          {"crs", CrsJson(m.crs_wkt)}};
}

// Statistics over the valid pixels, computed in the band's own type (no float64 copy of the raster).
json BandStats(const cv::Mat& band, std::optional<double> nodata) {
  cv::Mat mask(band.size(), CV_8U, cv::Scalar(255));
  if (band.depth() == CV_32F || band.depth() == CV_64F) mask = (band == band);  // not NaN
  if (nodata) {
    // Only a nodata value the band's type can hold marks pixels (a saturated -9999 must not hide zeros).
    cv::Mat one(1, 1, band.type(), cv::Scalar(*nodata)), back;
    one.convertTo(back, CV_64F);
    if (back.at<double>(0) == *nodata) mask &= (band != *nodata);
  }
  const int valid = cv::countNonZero(mask);
  json j = {{"valid_pixels", valid}};
  if (valid > 0) {
    double lo, hi;
    cv::minMaxLoc(band, &lo, &hi, nullptr, nullptr, mask);
    cv::Scalar mean, stddev;
    cv::meanStdDev(band, mean, stddev, mask);
    j["min"] = lo;
    j["max"] = hi;
    j["mean"] = mean[0];
    j["stddev"] = stddev[0];
  }
  return j;
}

json GeoJson(const RasterInfo& info) {
  json j;
  if (info.geo_transform) {
    const auto& g = *info.geo_transform;
    j["origin"] = {g.gt[0], g.gt[3]};
    j["pixel_size"] = {g.gt[1], g.gt[5]};
    if (g.gt[2] != 0 || g.gt[4] != 0) j["rotation_terms"] = {g.gt[2], g.gt[4]};
    const Eigen::Vector2d a = g.MapFromRaster(0, 0), b = g.MapFromRaster(info.width, info.height);
    j["bounds"] = {{"x", Range(std::min(a.x(), b.x()), std::max(a.x(), b.x()))}, {"y", Range(std::min(a.y(), b.y()), std::max(a.y(), b.y()))}};
  } else {
    j["georeferenced"] = false;
  }
  j["crs"] = CrsJson(info.crs_wkt);
  return j;
}

json SummarizeRaster(const fs::path& path, const InfoOptions& o) {
  const RasterInfo info = ReadRasterInfo(path);
  json j = {{"type", "raster"}, {"driver", info.driver}, {"size", {info.width, info.height}}};
  j.update(GeoJson(info));
  json bands = json::array();
  Raster r;
  if (o.stats) r = ReadRaster(path);
  for (std::size_t b = 0; b < info.bands.size(); ++b) {
    json jb = {{"type", info.bands[b].type}};
    jb["nodata"] = info.bands[b].nodata ? json(*info.bands[b].nodata) : json("none");
    if (!info.bands[b].description.empty()) jb["description"] = info.bands[b].description;
    if (o.stats) jb.update(BandStats(r.bands[b], info.bands[b].nodata));
    bands.push_back(jb);
  }
  j["bands"] = bands;
  return j;
}

json SummarizeImage(const fs::path& path, const InfoOptions& o) {
  ImageHeader header;
  const cv::Mat image = ReadImage(path, &header);
  json j = {{"type", "image"}, {"format", header.format}, {"size", {image.cols, image.rows}}, {"channels", image.channels()},
            {"depth", image.depth() == CV_8U ? "8-bit" : image.depth() == CV_16U ? "16-bit" : "float"}};
  if (o.stats) {
    json ch = json::array();
    std::vector<cv::Mat> planes;
    cv::split(image, planes);
    for (const auto& p : planes) ch.push_back(BandStats(p, std::nullopt));
    j["channel_stats"] = ch;
  }
  // GDAL finds the georeferencing of a picture wherever it is (world file, .aux.xml, embedded).
  try {
    const RasterInfo info = ReadRasterInfo(path);
    if (info.geo_transform) j.update(GeoJson(info));
  } catch (const FileError&) {
    // A picture GDAL cannot open has no georeferencing to report.
  }
  return j;
}

json SummarizeDataset(const fs::path& path) {
  const Dataset d = ReadDataset(path);
  json j = {{"type", "wami dataset"}, {"name", d.name}, {"frames", d.frames.size()}, {"cameras", d.cameras.size()}};
  j["crs"] = CrsJson(d.crs);
  if (!d.frames.empty()) {
    j["time_s"] = Range(d.frames.front().time_s, d.frames.back().time_s);
    std::size_t with_nav = 0;
    for (const auto& f : d.frames) with_nav += f.gps_ins.has_value();
    j["frames_with_gps_ins"] = with_nav;
  }
  json cams = json::array();
  for (const auto& c : d.cameras)
    cams.push_back({{"id", c.id}, {"size", {c.intrinsics.width, c.intrinsics.height}}, {"fx", c.intrinsics.fx()}, {"fy", c.intrinsics.fy()}});
  j["camera_models"] = cams;
  j["products"] = d.products;
  return j;
}

json SummarizeCrsFile(const fs::path& path) {
  const std::string text = ReadFileText(path);
  try {
    json j = CrsJson(text);
    if (j.is_object() && j.contains("problem")) throw Error(j["problem"].get<std::string>());
    json out = {{"type", "CRS definition"}, {"crs_type", j["type"]}};
    j.erase("type");
    out.update(j);
    return out;
  } catch (const Error& e) {
    throw FileError(path.string(), std::string("not a CRS definition: ") + e.what());
  }
}

json SummarizeKrtd(const fs::path& path) {
  const KrtdCamera k = ReadKrtd(path);
  const Rigid3d world_from_cam = k.cam_from_world.Inverse();
  const Eigen::Vector3d axis = world_from_cam.rotation * Eigen::Vector3d::UnitZ();
  using namespace camera_param;
  return {{"type", "KRTD camera"},
          {"fx", k.intrinsics.fx()}, {"fy", k.intrinsics.fy()},
          {"principal_point", {k.intrinsics.cx(), k.intrinsics.cy()}},
          {"distortion", {{"k1", k.intrinsics.params[kK1]}, {"k2", k.intrinsics.params[kK2]}, {"p1", k.intrinsics.params[kP1]},
                          {"p2", k.intrinsics.params[kP2]}, {"k3", k.intrinsics.params[kK3]}}},
          {"centre", {world_from_cam.translation.x(), world_from_cam.translation.y(), world_from_cam.translation.z()}},
          {"optical_axis", {axis.x(), axis.y(), axis.z()}},
          {"off_nadir_deg", std::acos(std::clamp(-axis.z(), -1.0, 1.0)) * 180 / std::numbers::pi}};
}

json SummarizePos(const fs::path& path) {
  const PosRecord r = ReadPos(path);
  return {{"type", "AFRL POS record"},
          {"source", r.source.empty() ? "AFRL" : r.source},
          {"yaw_pitch_roll_deg", {r.yaw_deg, r.pitch_deg, r.roll_deg}},
          {"lat_lon_deg", {r.lat_deg, r.lon_deg}},
          {"altitude_raw", r.altitude_raw},
          {"altitude_if_feet_m", r.altitude_raw * 0.3048},
          {"gps_week", r.gps_week},
          {"gps_seconds_of_week", r.gps_seconds_of_week},
          {"extra_fields", r.extra.size()}};
}

json SummarizeWorldFile(const fs::path& path) {
  const GeoTransform g = ReadWorldFile(path);
  const Eigen::Vector2d first_centre = g.MapFromRaster(0.5, 0.5);
  return {{"type", "world file"}, {"pixel_size", {g.gt[1], g.gt[5]}}, {"rotation_terms", {g.gt[2], g.gt[4]}},
          {"first_pixel_centre", {first_centre.x(), first_centre.y()}}};
}

bool StartsWith(const fs::path& path, const char* magic) {
  std::ifstream in(path, std::ios::binary);
  std::string head(std::strlen(magic), '\0');
  in.read(head.data(), std::streamsize(head.size()));
  return in && head == magic;
}

}  // namespace

json SummarizeFile(const fs::path& path, const InfoOptions& o) {
  o.Check();
  const std::string where = path.string();
  if (fs::is_directory(path)) {
    if (fs::exists(path / "dataset.json")) {
      json j = SummarizeDataset(path / "dataset.json");
      j["file"] = where;
      return j;
    }
    throw FileError(where, "is a directory without a dataset.json");
  }
  RegularFileSize(path);  // missing or special files fail here with a clear message
  const std::string ext = LowerExtension(path);
  json j;
  if (ext == "las" || ext == "laz" || StartsWith(path, "LASF")) j = SummarizeLas(path, o);
  else if (ext == "ply" || StartsWith(path, "ply")) j = SummarizePly(path, o);
  else if (ext == "obj") j = SummarizeObj(path);
  else if (ext == "tif" || ext == "tiff" || ext == "dt0" || ext == "dt1" || ext == "dt2" || ext == "img" || ext == "vrt" || ext == "asc")
    j = SummarizeRaster(path, o);
  else if (ext == "jpg" || ext == "jpeg" || ext == "png" || ext == "pgm" || ext == "ppm" || ext == "bmp") j = SummarizeImage(path, o);
  else if (ext == "json") j = SummarizeDataset(path);
  else if (ext == "wkt" || ext == "prj") j = SummarizeCrsFile(path);
  else if (ext == "krtd") j = SummarizeKrtd(path);
  else if (ext == "pos" || ext == "txt") j = SummarizePos(path);
  else if (ext == "wld" || ext == "jgw" || ext == "pgw" || ext == "tfw" || ext == "tifw") j = SummarizeWorldFile(path);
  else throw FileError(where, "unrecognised file type" + (ext.empty() ? std::string() : " '." + ext + "'"));
  json out = {{"file", where}};
  out.update(j);
  return out;
}

namespace {
std::string Scalar(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number_float()) return fmt::format("{:.10g}", v.get<double>());
  return v.dump();
}
void Format(const json& j, int indent, std::string& out) {
  const std::string pad(indent * 2, ' ');
  for (auto it = j.begin(); it != j.end(); ++it) {
    const json& v = *it;
    if (v.is_object()) {
      out += pad + it.key() + ":\n";
      Format(v, indent + 1, out);
    } else if (v.is_array() && std::all_of(v.begin(), v.end(), [](const json& x) { return x.is_primitive(); })) {
      std::string items;
      for (std::size_t i = 0; i < v.size(); ++i) items += (i ? ", " : "") + Scalar(v[i]);
      out += pad + it.key() + ": [" + items + "]\n";
    } else if (v.is_array()) {
      out += pad + it.key() + ":\n";
      for (std::size_t i = 0; i < v.size(); ++i) {
        out += pad + "  - [" + std::to_string(i) + "]\n";
        if (v[i].is_object()) Format(v[i], indent + 2, out);
        else out += pad + "    " + Scalar(v[i]) + "\n";
      }
    } else {
      out += pad + it.key() + ": " + Scalar(v) + "\n";
    }
  }
}
}  // namespace

std::string FormatSummary(const json& summary) {
  std::string out = Scalar(summary.value("file", json("?"))) + " (" + Scalar(summary.value("type", json("?"))) + ")\n";
  json rest = summary;
  rest.erase("file");
  rest.erase("type");
  Format(rest, 1, out);
  return out;
}

}  // namespace wami

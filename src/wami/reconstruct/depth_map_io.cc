#include "wami/reconstruct/depth_map_io.h"

#include <fmt/format.h>

#include <algorithm>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/io/cameras_io.h"
#include "wami/io/image.h"
#include "wami/io/quicklook.h"
#include "wami/io/raster_io.h"

namespace wami {
namespace {

constexpr double kNoData = -9999.0;
const char* const kBands[] = {"depth", "le90", "ce90", "depth_lo", "depth_hi", "depth_std"};
constexpr int kBandCount = 6;

// The map's field stored in `band` (DepthMap or const DepthMap).
template <class Map>
auto& Field(Map& m, int band) {
  decltype(&m.depth) fields[] = {&m.depth, &m.le90, &m.ce90, &m.depth_lo, &m.depth_hi, &m.depth_std};
  return *fields[band];
}

}  // namespace

cv::Mat DepthMapPicture(const DepthMap& m, double le90_max_m) {
  cv::Mat neg_depth(m.height, m.width, CV_32F), le(m.height, m.width, CV_8U);
  cv::Mat valid(m.height, m.width, CV_8U, cv::Scalar(0));
  for (int v = 0; v < m.height; ++v)
    for (int u = 0; u < m.width; ++u) {
      const std::size_t pix = std::size_t(v) * m.width + u;
      const bool ok = m.depth[pix] > 0;
      neg_depth.at<float>(v, u) = ok ? -m.depth[pix] : std::numeric_limits<float>::quiet_NaN();
      le.at<std::uint8_t>(v, u) = ok ? std::uint8_t(std::clamp(m.le90[pix] / le90_max_m, 0.0, 1.0) * 255) : 0;
      valid.at<std::uint8_t>(v, u) = ok ? (m.le90[pix] > le90_max_m ? 2 : 1) : 0;
    }
  const cv::Mat depth_colour = ColourHeights(neg_depth, 1.0, false);
  cv::Mat le_colour;
  cv::applyColorMap(le, le_colour, cv::COLORMAP_TURBO);
  for (int v = 0; v < m.height; ++v)
    for (int u = 0; u < m.width; ++u) {
      const std::uint8_t k = valid.at<std::uint8_t>(v, u);
      if (k == 0) le_colour.at<cv::Vec3b>(v, u) = cv::Vec3b(0, 0, 0);
      if (k == 2) le_colour.at<cv::Vec3b>(v, u) = cv::Vec3b(255, 255, 255);
    }
  const int bar = 28;
  cv::Mat out(m.height + bar, 2 * m.width + 8, CV_8UC3, cv::Scalar(255, 255, 255));
  depth_colour.copyTo(out(cv::Rect(0, bar, m.width, m.height)));
  le_colour.copyTo(out(cv::Rect(m.width + 8, bar, m.width, m.height)));
  const double font = std::clamp(m.width / 900.0, 0.4, 0.8);
  cv::putText(out, fmt::format("frame {}: depth (red near, blue far)", m.frame_id), {4, bar - 8}, cv::FONT_HERSHEY_SIMPLEX, font,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(out, fmt::format("LE90, 0 (blue) .. {:g} m (red); white beyond", le90_max_m), {m.width + 12, bar - 8},
              cv::FONT_HERSHEY_SIMPLEX, font, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  return out;
}

void WriteDepthMap(const std::filesystem::path& folder, const DepthMap& map, const Eigen::Vector3d& world_origin,
                   const std::string& crs_wkt) {
  const std::string stem = fmt::format("frame_{:06d}", map.frame_id);
  Raster r = Raster::Make(map.width, map.height, CV_32F, kBandCount, kNoData);
  for (int b = 0; b < kBandCount; ++b) {
    const std::vector<float>& f = Field(map, b);
    WAMI_CHECK(f.size() == std::size_t(map.width) * map.height);
    for (int v = 0; v < map.height; ++v)
      for (int u = 0; u < map.width; ++u) {
        const std::size_t pix = std::size_t(v) * map.width + u;
        if (map.depth[pix] > 0) r.bands[b].at<float>(v, u) = f[pix];
      }
    r.band_names.push_back(kBands[b]);
  }
  r.nodata.assign(kBandCount, kNoData);
  WriteGeoTiff(folder / (stem + ".tif"), r);
  nlohmann::ordered_json j;
  j["schema"] = "wami.depth_map";
  j["version"] = 1;
  j["frame_id"] = map.frame_id;
  j["width"] = map.width;
  j["height"] = map.height;
  j["K"] = nlohmann::ordered_json::array();
  for (int i = 0; i < 3; ++i) j["K"].push_back({map.K(i, 0), map.K(i, 1), map.K(i, 2)});
  j["cam_from_world"] = PoseToJson(map.cam_from_world);
  j["world_origin"] = {world_origin.x(), world_origin.y(), world_origin.z()};
  j["crs_wkt"] = crs_wkt;
  j["bands"] = kBands;
  j["units"] = "metres (camera z for depth, depth_lo/hi the 5 and 95 % quantiles; le90 vertical, ce90 horizontal 90 % errors)";
  WriteFileAtomic(folder / (stem + ".json"), j.dump(2) + "\n");
  WriteImage(folder / (stem + ".png"), DepthMapPicture(map));
}

StoredDepthMap ReadDepthMap(const std::filesystem::path& path) {
  std::filesystem::path tif = path, meta = path;
  tif.replace_extension(".tif");
  meta.replace_extension(".json");
  if (!std::filesystem::exists(meta))
    throw FileError(meta.string(), "missing: a depth map needs its JSON (camera and K) beside the TIFF");
  StoredDepthMap s;
  DepthMap& m = s.map;
  try {
    const nlohmann::json j = nlohmann::json::parse(ReadFileText(meta));
    if (j.value("schema", "") != "wami.depth_map") throw FileError(meta.string(), "not a wami.depth_map file");
    m.frame_id = j.at("frame_id").get<std::int64_t>();
    m.width = j.at("width").get<int>();
    m.height = j.at("height").get<int>();
    m.K = Matrix3FromJson(j.at("K"));
    m.cam_from_world = PoseFromJson(j.at("cam_from_world"));
    const auto& o = j.at("world_origin");
    s.world_origin = {o.at(0).get<double>(), o.at(1).get<double>(), o.at(2).get<double>()};
    s.crs_wkt = j.value("crs_wkt", "");
  } catch (const nlohmann::json::exception& e) {
    throw FileError(meta.string(), std::string("malformed depth map JSON: ") + e.what());
  }
  if (m.width <= 0 || m.height <= 0 || !(m.K(0, 0) > 0) || !(m.K(1, 1) > 0))
    throw FileError(meta.string(), "depth map size or K is not usable");
  const Raster r = ReadRaster(tif);
  if (int(r.bands.size()) < kBandCount)
    throw FileError(tif.string(), fmt::format("{} bands, a depth map has {} ({}); written by an older wami?", r.bands.size(),
                                              kBandCount, "depth, le90, ce90, depth_lo, depth_hi, depth_std"));
  if (r.width() != m.width || r.height() != m.height)
    throw FileError(tif.string(), fmt::format("{} x {} pixels, its JSON says {} x {}", r.width(), r.height(), m.width, m.height));
  const std::size_t n = std::size_t(m.width) * m.height;
  for (int b = 0; b < kBandCount; ++b) {
    cv::Mat band;
    r.bands[b].convertTo(band, CV_32F);
    std::vector<float>& f = Field(m, b);
    f.assign(n, std::numeric_limits<float>::quiet_NaN());
    for (int v = 0; v < m.height; ++v)
      for (int u = 0; u < m.width; ++u) {
        const float x = band.at<float>(v, u);
        if (x != float(kNoData)) f[std::size_t(v) * m.width + u] = x;
      }
  }
  return s;
}

}  // namespace wami

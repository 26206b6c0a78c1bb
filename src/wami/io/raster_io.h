// Georeferenced rasters through GDAL: GeoTIFF (read/write), and anything else GDAL reads (DTED, JPEG or
// PNG with a world file, ...). Nodata is honoured: it is reported per band and kept on writing.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "wami/scene/raster.h"

namespace wami {

struct RasterBandInfo {
  std::string type;  // GDAL data type name ("Byte", "Float32", ...)
  std::optional<double> nodata;
  std::string description;
};
struct RasterInfo {
  std::string driver;  // GDAL short name ("GTiff", "JPEG", "DTED", ...)
  int width = 0, height = 0;
  std::vector<RasterBandInfo> bands;
  std::optional<GeoTransform> geo_transform;
  std::string crs_wkt;
};

// Metadata only. Throws FileError naming the file and GDAL's reason.
RasterInfo ReadRasterInfo(const std::filesystem::path& path);
// Every band, in its native type. Throws FileError (e.g. on a truncated file) naming the file.
Raster ReadRaster(const std::filesystem::path& path);

// A world file (.wld, .jgw, .tfw, ...): six numbers A D B E C F, where (C, F) is the centre of the first
// pixel. Returned as a GDAL-style transform of pixel corners. Throws FileError when malformed.
GeoTransform ReadWorldFile(const std::filesystem::path& path);

struct GeoTiffWriteOptions {
  std::string compress = "DEFLATE";  // GDAL COMPRESS creation option: NONE, DEFLATE, LZW, ZSTD
  bool tiled = true;                 // 256 x 256 tiles, else strips
};
// Writes atomically. GeoTIFF has one nodata value for all bands: bands must not disagree, and a
// nodata set on any band applies to all. Band types: CV_8U, CV_16U, CV_16S, CV_32S, CV_32F, CV_64F.
void WriteGeoTiff(const std::filesystem::path& path, const Raster& raster, const GeoTiffWriteOptions& options = {});
// Writes a DTED file (GDAL DTED driver, level from the pixel spacing: 0, 1 or 2) from a geographic
// float/int16 elevation raster in EPSG:4326, via an in-memory copy.
void WriteDted(const std::filesystem::path& path, const Raster& elevation_geographic);

}  // namespace wami

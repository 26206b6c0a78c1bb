// LAS 1.0-1.4 point clouds, point data formats 0-3 and 6-8, with the CRS (WKT or GeoTIFF keys) and
// LAS 1.4 "extra bytes" (read into, and written from, PointCloud::scalars).
//
// Hand-written: Debian 12 packages no LAS library (no PDAL, LASzip or libLAS). LAZ is not read.
// Coordinates are returned in the file's CRS units with scale and offset applied.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "wami/scene/point_cloud.h"

namespace wami {

struct LasHeaderInfo {
  int version_major = 1, version_minor = 2;
  int point_format = 0;
  int record_length = 0;
  std::uint64_t point_count = 0;
  std::uint64_t points_by_return[15] = {};
  Eigen::Vector3d scale = Eigen::Vector3d::Constant(0.001);
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();  // as the header states
  std::string system_identifier, generating_software;
  int creation_day = 0, creation_year = 0;
  std::uint16_t global_encoding = 0;
  int vlr_count = 0, evlr_count = 0;
  std::string crs_wkt;     // from the WKT record, or converted from the GeoTIFF keys; empty if none
  std::string crs_source;  // "wkt", "geotiff-keys", or "" (none)
  std::vector<std::string> extra_bytes;  // names of the extra-bytes attributes
};

struct LasReadOptions {
  bool xyz_only = false;            // skip every attribute (fastest)
  bool prefer_geotiff_keys = false; // take the CRS from the GeoTIFF keys even when a WKT record exists
};

// Reads the header, VLRs and CRS only (no points). Throws FileError on anything malformed.
LasHeaderInfo ReadLasHeader(const std::filesystem::path& path, const LasReadOptions& options = {});
// Reads the whole file. Throws FileError naming the file and the problem.
PointCloud ReadLas(const std::filesystem::path& path, const LasReadOptions& options = {},
                   LasHeaderInfo* header = nullptr);

struct LasWriteOptions {
  int version_minor = 4;        // 2 or 4 (LAS 1.2 or 1.4)
  int point_format = -1;        // -1: smallest of 0-3 (1.2) / 6-8 (1.4) that holds the cloud's attributes
  Eigen::Vector3d scale = Eigen::Vector3d::Constant(0.001);  // resolution in CRS units
  std::optional<Eigen::Vector3d> offset;  // default: the minimum corner, rounded down to a multiple of 1000 scale
  std::string generating_software = "wami";
  int creation_day = 0;   // day of year 1-366 written in the header; 0: today (UTC)
  int creation_year = 0;  // with creation_day; set both for reproducible files
  void Check() const;  // throws InvalidOption naming the field and its bounds
};

// Reads into `cloud`, reusing the capacity of its vectors (no new memory when reading tile after tile).
void ReadLasInto(const std::filesystem::path& path, PointCloud* cloud, const LasReadOptions& options = {},
                 LasHeaderInfo* header = nullptr);

// Writes atomically (temporary name, then rename). Throws FileError / InvalidOption on failure, e.g.
// when a coordinate does not fit the 32-bit integer range at the requested scale.
void WriteLas(const std::filesystem::path& path, const PointCloud& cloud, const LasWriteOptions& options = {});

}  // namespace wami

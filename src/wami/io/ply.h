// PLY point clouds and triangle meshes, ascii and binary (little and big endian).
//
// Hand-written: Debian 12 packages no PLY library, and a reader here must check every count against the
// file (a header that lies must give an error, never an out-of-bounds read or a huge allocation).
// Conventions: vertex x, y, z (float or double); optional "comment crs_wkt <WKT>" (the CRS) and
// "comment offset <x> <y> <z>" (added to every vertex on reading, for float32 files in UTM).
// Point attributes: intensity, classification, return_number, number_of_returns, gps_time,
// red/green/blue (uchar in the file is scaled x257 to PointCloud's 16 bits; ushort is kept), point_source_id; any other vertex property
// becomes a ScalarField. Meshes: face "vertex_indices" (or "vertex_index") lists; polygons are
// triangulated as fans.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "wami/scene/point_cloud.h"

namespace wami {

struct PlyElementInfo {
  std::string name;
  std::uint64_t count = 0;
  std::vector<std::string> properties;  // "type name" or "list ctype itype name"
};
struct PlyHeaderInfo {
  std::string format;  // "ascii", "binary_little_endian", "binary_big_endian"
  std::vector<std::string> comments;
  std::vector<PlyElementInfo> elements;
  std::string crs_wkt;  // from a "comment crs_wkt" line; empty if none
  std::uint64_t VertexCount() const;
  std::uint64_t FaceCount() const;
};

PlyHeaderInfo ReadPlyHeader(const std::filesystem::path& path);
PointCloud ReadPlyPointCloud(const std::filesystem::path& path);
// Throws FileError when the file has no faces.
TriangleMesh ReadPlyMesh(const std::filesystem::path& path);

struct PlyWriteOptions {
  bool binary = true;  // binary_little_endian, else ascii
  bool float32 = false;  // vertices as float32 relative to `offset` (stated in a comment), else float64
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // used with float32; subtracted on writing
};
void WritePlyPointCloud(const std::filesystem::path& path, const PointCloud& cloud, const PlyWriteOptions& options = {});
void WritePlyMesh(const std::filesystem::path& path, const TriangleMesh& mesh, const PlyWriteOptions& options = {});

}  // namespace wami

// Plain-data scene types: point clouds and triangle meshes.
//
// Coordinates are doubles in the CRS given by `crs_wkt` (empty: unknown or local), in that CRS's own
// linear unit (metres for UTM; feet for US-feet systems, see sensor/geodesy.h metres_per_unit()).
// Optional attributes are empty vectors when absent, otherwise exactly one value per point/vertex.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace wami {

// A named per-point float attribute, e.g. "uncertainty" (1-sigma metres), "ce90", "le90".
struct ScalarField {
  std::string name;
  std::vector<float> values;
};

struct PointCloud {
  std::vector<Eigen::Vector3d> xyz;
  std::vector<std::uint16_t> intensity;
  std::vector<std::uint8_t> classification;  // ASPRS LAS classes (2 ground, 6 building, ...)
  std::vector<std::uint8_t> return_number;
  std::vector<std::uint8_t> number_of_returns;
  std::vector<double> gps_time;
  std::vector<std::array<std::uint16_t, 3>> rgb;  // 16-bit per channel, as in LAS
  std::vector<std::uint16_t> point_source_id;
  std::vector<ScalarField> scalars;
  std::string crs_wkt;

  std::size_t size() const { return xyz.size(); }
  bool empty() const { return xyz.empty(); }
  Eigen::AlignedBox3d Bounds() const;
  const ScalarField* FindScalar(const std::string& name) const;
  // Throws std::logic_error if an attribute's length is neither 0 nor size() (a programming error).
  void CheckConsistent() const;
  // Names of the attributes present ("intensity", "classification", ..., then the scalar names).
  std::vector<std::string> AttributeNames() const;
};

struct TriangleMesh {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<std::uint32_t, 3>> faces;      // counter-clockwise seen from outside
  std::vector<Eigen::Vector3f> vertex_normals;          // optional
  std::vector<std::array<std::uint8_t, 3>> vertex_colors;  // optional
  std::vector<ScalarField> vertex_scalars;               // optional, e.g. "uncertainty"
  std::string crs_wkt;

  Eigen::AlignedBox3d Bounds() const;
  double SurfaceArea() const;
  // Throws std::logic_error on inconsistent attribute sizes or a face index out of range.
  void CheckConsistent() const;
};

}  // namespace wami

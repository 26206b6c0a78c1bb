#include "wami/scene/point_cloud.h"

#include <stdexcept>

namespace wami {

namespace {
template <typename V>
void CheckSize(const V& v, std::size_t n, const char* name) {
  if (!v.empty() && v.size() != n)
    throw std::logic_error(std::string("attribute '") + name + "' has " + std::to_string(v.size()) +
                           " values for " + std::to_string(n) + " points");
}
}  // namespace

Eigen::AlignedBox3d PointCloud::Bounds() const {
  Eigen::AlignedBox3d box;
  for (const auto& p : xyz) box.extend(p);
  return box;
}

const ScalarField* PointCloud::FindScalar(const std::string& name) const {
  for (const auto& s : scalars)
    if (s.name == name) return &s;
  return nullptr;
}

void PointCloud::CheckConsistent() const {
  const std::size_t n = size();
  CheckSize(intensity, n, "intensity");
  CheckSize(classification, n, "classification");
  CheckSize(return_number, n, "return_number");
  CheckSize(number_of_returns, n, "number_of_returns");
  CheckSize(gps_time, n, "gps_time");
  CheckSize(rgb, n, "rgb");
  CheckSize(point_source_id, n, "point_source_id");
  for (const auto& s : scalars) CheckSize(s.values, n, s.name.c_str());
}

std::vector<std::string> PointCloud::AttributeNames() const {
  std::vector<std::string> names;
  if (!intensity.empty()) names.push_back("intensity");
  if (!classification.empty()) names.push_back("classification");
  if (!return_number.empty()) names.push_back("return_number");
  if (!number_of_returns.empty()) names.push_back("number_of_returns");
  if (!gps_time.empty()) names.push_back("gps_time");
  if (!rgb.empty()) names.push_back("rgb");
  if (!point_source_id.empty()) names.push_back("point_source_id");
  for (const auto& s : scalars) names.push_back(s.name);
  return names;
}

Eigen::AlignedBox3d TriangleMesh::Bounds() const {
  Eigen::AlignedBox3d box;
  for (const auto& p : vertices) box.extend(p);
  return box;
}

double TriangleMesh::SurfaceArea() const {
  double area = 0;
  for (const auto& f : faces)
    area += 0.5 * (vertices[f[1]] - vertices[f[0]]).cross(vertices[f[2]] - vertices[f[0]]).norm();
  return area;
}

void TriangleMesh::CheckConsistent() const {
  const std::size_t n = vertices.size();
  CheckSize(vertex_normals, n, "vertex_normals");
  CheckSize(vertex_colors, n, "vertex_colors");
  for (const auto& s : vertex_scalars) CheckSize(s.values, n, s.name.c_str());
  for (const auto& f : faces)
    for (auto i : f)
      if (i >= n) throw std::logic_error("face index " + std::to_string(i) + " >= vertex count " + std::to_string(n));
}

}  // namespace wami

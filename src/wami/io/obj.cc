#include "wami/io/obj.h"

#include <tiny_obj_loader.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <sstream>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/text.h"

namespace wami {

TriangleMesh ReadObjMesh(const std::filesystem::path& path) {
  const std::string where = path.string();
  const std::string text = ReadFileText(path);
  if (text.find('\0') != std::string::npos) throw FileError(where, "not an OBJ file (binary content)");
  // tinyobjloader reads an unparsable coordinate ("nan", "1e999", "abc") as 0 without a word: check first.
  {
    std::istringstream lines(text);
    std::string line;
    for (std::size_t line_no = 1; std::getline(lines, line); ++line_no) {
      if (line.rfind("v ", 0) != 0 && line.rfind("vn ", 0) != 0 && line.rfind("v\t", 0) != 0) continue;
      std::istringstream words(line);
      std::string word;
      words >> word;
      for (int k = 0; k < 3; ++k) {
        if (!(words >> word)) throw FileError(where, fmt::format("line {}: '{}' needs 3 coordinates", line_no, line.substr(0, 40)));
        double v = 0;
        const auto r = std::from_chars(word.data(), word.data() + word.size(), v);
        if (r.ec != std::errc() || r.ptr != word.data() + word.size() || !std::isfinite(v))
          throw FileError(where, fmt::format("line {}: coordinate '{}' is not a finite number", line_no, word.substr(0, 20)));
      }
    }
  }
  tinyobj::ObjReaderConfig config;
  config.triangulate = true;
  config.vertex_color = false;
  config.mtl_search_path = "";
  tinyobj::ObjReader reader;
  if (!reader.ParseFromString(text, "", config)) {
    std::string err = reader.Error();
    std::replace(err.begin(), err.end(), '\n', ' ');
    throw FileError(where, "malformed OBJ: " + err);
  }
  const auto& attrib = reader.GetAttrib();
  TriangleMesh mesh;
  const std::size_t nv = attrib.vertices.size() / 3;
  mesh.vertices.resize(nv);
  for (std::size_t i = 0; i < nv; ++i) {
    mesh.vertices[i] = Eigen::Vector3d(attrib.vertices[3 * i], attrib.vertices[3 * i + 1], attrib.vertices[3 * i + 2]);
    if (!mesh.vertices[i].allFinite()) throw FileError(where, fmt::format("vertex {} has a non-finite coordinate", i + 1));
  }
  const std::size_t nn = attrib.normals.size() / 3;
  std::vector<int> normal_of_vertex(nv, -1);
  for (const auto& shape : reader.GetShapes()) {
    const auto& m = shape.mesh;
    std::size_t at = 0;
    for (std::size_t f = 0; f < m.num_face_vertices.size(); ++f) {
      const int count = m.num_face_vertices[f];
      if (count != 3 || at + 3 > m.indices.size()) throw FileError(where, fmt::format("face {} could not be triangulated", f + 1));
      std::array<std::uint32_t, 3> tri{};
      for (int k = 0; k < 3; ++k) {
        const auto& idx = m.indices[at + k];
        if (idx.vertex_index < 0 || std::size_t(idx.vertex_index) >= nv)
          throw FileError(where, fmt::format("face {} references vertex {} but there are only {} vertices", f + 1,
                                             idx.vertex_index + 1, nv));
        if (idx.normal_index >= 0 && std::size_t(idx.normal_index) >= nn)
          throw FileError(where, fmt::format("face {} references normal {} but there are only {}", f + 1, idx.normal_index + 1, nn));
        tri[k] = std::uint32_t(idx.vertex_index);
        if (idx.normal_index >= 0) normal_of_vertex[idx.vertex_index] = idx.normal_index;
      }
      mesh.faces.push_back(tri);
      at += 3;
    }
  }
  if (mesh.faces.empty()) throw FileError(where, "OBJ file has no faces");
  if (nn > 0 && std::all_of(normal_of_vertex.begin(), normal_of_vertex.end(), [](int i) { return i >= 0; })) {
    mesh.vertex_normals.resize(nv);
    for (std::size_t i = 0; i < nv; ++i) {
      const int n = normal_of_vertex[i];
      mesh.vertex_normals[i] = Eigen::Vector3f(attrib.normals[3 * n], attrib.normals[3 * n + 1], attrib.normals[3 * n + 2]);
    }
  }
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    if (line.rfind("# crs_wkt ", 0) == 0) {
      mesh.crs_wkt = line.substr(10);
      break;
    }
    if (!line.empty() && line[0] != '#') break;
  }
  return mesh;
}

void WriteObjMesh(const std::filesystem::path& path, const TriangleMesh& mesh) {
  mesh.CheckConsistent();
  std::string out = "# written by wami\n";
  if (!mesh.crs_wkt.empty()) {
    out += "# crs_wkt " + OnOneLine(mesh.crs_wkt) + "\n";
  }
  for (const auto& v : mesh.vertices) out += fmt::format("v {:.17g} {:.17g} {:.17g}\n", v.x(), v.y(), v.z());
  for (const auto& n : mesh.vertex_normals) out += fmt::format("vn {} {} {}\n", n.x(), n.y(), n.z());
  const bool normals = !mesh.vertex_normals.empty();
  for (const auto& f : mesh.faces) {
    if (normals) out += fmt::format("f {0}//{0} {1}//{1} {2}//{2}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    else out += fmt::format("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
  }
  WriteFileAtomic(path, out);
}

}  // namespace wami

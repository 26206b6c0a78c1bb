// Wavefront OBJ triangle meshes. Reading goes through tinyobjloader (Debian libtinyobjloader-dev), then
// every index is validated; polygons are triangulated. Writing is plain text (v, vn, f).
// OBJ carries no CRS: a "# crs_wkt <WKT>" comment line is written and read back by wami.
#pragma once

#include <filesystem>

#include "wami/scene/point_cloud.h"

namespace wami {

TriangleMesh ReadObjMesh(const std::filesystem::path& path);
void WriteObjMesh(const std::filesystem::path& path, const TriangleMesh& mesh);

}  // namespace wami

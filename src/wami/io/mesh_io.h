// Triangle meshes by file extension: .ply (io/ply.h) or .obj (io/obj.h). Coordinates as the file holds
// them (CRS units), a PLY's stated offset applied.
#pragma once

#include <filesystem>

#include "wami/scene/point_cloud.h"

namespace wami {

// Throws FileError naming the file for another extension, or what the reader finds wrong.
TriangleMesh ReadMesh(const std::filesystem::path& path);

}  // namespace wami

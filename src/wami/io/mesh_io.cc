#include "wami/io/mesh_io.h"

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/io/obj.h"
#include "wami/io/ply.h"

namespace wami {

TriangleMesh ReadMesh(const std::filesystem::path& path) {
  const std::string ext = LowerExtension(path);
  if (ext == "ply") return ReadPlyMesh(path);
  if (ext == "obj") return ReadObjMesh(path);
  throw FileError(path.string(), "not a mesh file (expected .ply or .obj)");
}

}  // namespace wami

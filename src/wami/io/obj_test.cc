#include "wami/io/obj.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"
#include "wami/core/testing.h"

namespace wami {
namespace {

TEST(Obj, RoundTripsWithNormalsAndCrs) {
  testing::TempDir dir;
  TriangleMesh m;
  m.vertices = {{329000.5, 4429000.25, 250}, {329001.5, 4429000.25, 250}, {329001.5, 4429001.25, 251}};
  m.faces = {{0, 1, 2}};
  m.vertex_normals = {{0, 0, 1}, {0, 0, 1}, {0, 0, 1}};
  m.crs_wkt = "PROJCRS[\"WGS 84 / UTM zone 17N\",ID[\"EPSG\",32617]]";
  WriteObjMesh(dir / "m.obj", m);
  const TriangleMesh b = ReadObjMesh(dir / "m.obj");
  EXPECT_EQ(b.vertices, m.vertices);
  EXPECT_EQ(b.faces, m.faces);
  EXPECT_EQ(b.vertex_normals.size(), 3u);
  EXPECT_EQ(b.crs_wkt, m.crs_wkt);
}

TEST(Obj, TriangulatesPolygonsAndNegativeIndices) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "q.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n");
  const TriangleMesh m = ReadObjMesh(dir / "q.obj");
  EXPECT_EQ(m.faces.size(), 2u);
  EXPECT_NEAR(m.SurfaceArea(), 1.0, 1e-12);
}

TEST(Obj, MalformedFilesGiveOneLineErrors) {
  testing::TempDir dir;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"v 0 0 0\nv 1 0 0\nf 1 2 9\n", "vertex"},
      {"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"},
      {std::string("\x7f" "ELF\0\0\0", 7), "binary"},
      {"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "not a finite number"},
  };
  for (const auto& [text, needle] : cases) {
    testing::WriteBytes(dir / "bad.obj", text);
    try {
      ReadObjMesh(dir / "bad.obj");
      ADD_FAILURE() << "no error for: " << text;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.obj"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace wami
